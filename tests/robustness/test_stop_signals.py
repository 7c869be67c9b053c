"""SIGTERM/SIGINT for the whole life of ``fcservice run``: a stop is always clean, whenever it comes.

Before the service runs the signal is kept and the service stops at once; while it runs it
lands (or leaves the vehicle safe); after it has flown the signal is ignored, so the run folder
and the metrics are written and the exit code is the flight's, never −15.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

from fcservice.service.app import FlightService, ServiceOptions, StopSignals, fly


async def test_a_signal_before_the_service_runs_stops_it_at_once_and_cleanly(tmp_path) -> None:
    with StopSignals() as signals:
        os.kill(os.getpid(), signal.SIGTERM)  # would end the test run without the handler
        assert signals.received == [signal.SIGTERM]
        code = await fly(ServiceOptions(vehicle_url="udpin:127.0.0.1:0", hold=True), tmp_path, signals=signals)
    run = json.loads((tmp_path / "run.json").read_text())
    assert code == 0 and run["result"] == "stopped"


async def test_a_signal_after_the_flight_is_ignored_and_the_handlers_are_given_back(tmp_path) -> None:
    before = signal.getsignal(signal.SIGTERM)
    with StopSignals() as signals:
        service = FlightService(ServiceOptions(hold=True), tmp_path)
        signals.attach(service)
        signals.detach()
        os.kill(os.getpid(), signal.SIGTERM)
        assert signals.received == [signal.SIGTERM] and not service._stop.is_set()
    assert signal.getsignal(signal.SIGTERM) is before


def test_sigterm_while_waiting_for_a_vehicle_exits_0_with_its_run_folder(tmp_path) -> None:
    service = subprocess.Popen([sys.executable, "-m", "fcservice", "run", "--vehicle", "udpin:127.0.0.1:0",
                                "--hold", "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        assert "preparing the control laws" in service.stdout.readline()
        assert "listening on" in service.stdout.readline()
        service.send_signal(signal.SIGTERM)
        out, err = service.communicate(timeout=60)
    finally:
        if service.poll() is None:
            service.kill()
            service.communicate()
    assert service.returncode == 0 and "Traceback" not in err, err
    (run,) = [json.loads(path.read_text()) for path in tmp_path.glob("*/run.json")]
    assert run["result"] == "stopped" and "stopped; run folder" in out
