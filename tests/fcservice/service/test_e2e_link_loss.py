"""Killing and restarting the plant mid-flight: the service reports the loss, stops its
output, reconnects and flies again from a fresh setpoint stream."""

from __future__ import annotations

import threading
import time

import pytest

from plant.link import read_tlog

from .conftest import run_folder_of, run_summary, start_service

pytestmark = pytest.mark.e2e


def _reader(stream, lines: list[str]) -> threading.Thread:
    thread = threading.Thread(target=lambda: lines.extend(iter(stream.readline, "")), daemon=True)
    thread.start()
    return thread


def _wait_for(lines: list[str], text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not any(text in line for line in lines):
        assert time.monotonic() < deadline, f"no {text!r} in:\n{''.join(lines)}"
        time.sleep(0.05)


def test_plant_killed_and_restarted_mid_flight(plant_factory, tmp_path):
    plant = plant_factory("iv-hover")
    out = tmp_path / "runs"
    service = start_service(plant, out, "--scenario", "iv-hover", "--law", "nnfobc", "--duration", "3")
    lines: list[str] = []
    reader = _reader(service.stdout, lines)
    try:
        # GIVEN the service flying the scenario
        _wait_for(lines, "t = 0", 180.0)
        # WHEN the vehicle disappears
        plant.kill()
        # THEN the loss is reported
        _wait_for(lines, "vehicle link lost", 30.0)
        # WHEN it comes back (a new process, on the ground, same ports)
        plant.start()
        _wait_for(lines, "vehicle link back", 30.0)
        # THEN the service flies the scenario again and lands
        code = service.wait(240)
    finally:
        if service.poll() is None:
            service.kill()
    reader.join(5)
    assert code == 0, "".join(lines)
    folder = run_folder_of(out)
    summary = run_summary(folder)
    assert summary["result"] == "landed"
    events = {e["event"]: e["wall_time"] for e in summary["events"]}
    lost = next(t for e, t in events.items() if e.startswith("vehicle link lost"))
    back = next(t for e, t in events.items() if e.startswith("vehicle link back"))
    offboard_requests = [e for e in summary["events"] if e["event"] == "offboard (confirmed by the heartbeat)"]
    assert len(offboard_requests) == 2 and offboard_requests[1]["wall_time"] > back
    # AND no setpoint went out while the vehicle was gone
    sent_while_lost = [
        stamp for stamp, msg in read_tlog(folder / "flight.tlog")
        if msg.get_type() in ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET") and lost + 0.1 < stamp < back
    ]
    assert sent_while_lost == []
    # AND before offboard was entered again, at least a second of fresh setpoints went out
    fresh = [stamp for stamp, msg in read_tlog(folder / "flight.tlog")
             if msg.get_type() == "SET_ATTITUDE_TARGET" and back < stamp < offboard_requests[1]["wall_time"]]
    assert len(fresh) >= 250
