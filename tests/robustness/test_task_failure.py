"""An unexpected exception in one of the service's tasks ends the run with one clear line, exit 1,
and the traceback in the run folder's service.log — never a run.json saying "not flown" alone."""

from __future__ import annotations

import json

from fcservice.service.app import FlightService
from fcservice.service.options import ServiceOptions


class Defect(RuntimeError):
    pass


async def test_a_task_that_raises_ends_the_run_with_its_reason_exit_1_and_the_traceback_kept(tmp_path) -> None:
    said: list[str] = []
    service = FlightService(ServiceOptions(vehicle_url="udpin:127.0.0.1:0", hold=True), tmp_path / "run", said.append)

    async def heartbeat_with_a_defect() -> None:
        raise Defect("a heartbeat defect")

    service._heartbeat = heartbeat_with_a_defect  # type: ignore[method-assign]  # one task made to fail
    code = await service.run()

    assert code == 1
    assert service.result == "failed: internal error Defect: a heartbeat defect"
    assert [line for line in said if line.startswith("failed:")] == [
        f"{service.result} (traceback in {tmp_path / 'run' / 'service.log'}); the setpoint stream has stopped, "
        "the autopilot's offboard-loss failsafe has the vehicle"
    ]
    # kept although no vehicle was ever heard: the folder is the defect's evidence
    log = (tmp_path / "run" / "service.log").read_text()
    assert "Traceback" in log and "heartbeat_with_a_defect" in log and "Defect: a heartbeat defect" in log
    assert json.loads((tmp_path / "run" / "run.json").read_text())["result"] == service.result
