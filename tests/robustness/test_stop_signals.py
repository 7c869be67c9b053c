"""SIGTERM/SIGINT for the whole life of ``fcservice run``: a stop is always clean, whenever it comes.

Before the service runs the signal is kept and the service stops at once; while it runs it
lands (or leaves the vehicle safe); after it has flown the signal is ignored, so the run folder
and the metrics are written and the exit code is the flight's, never −15. A stop before
anything was flown exits non-zero and leaves no run folder when the vehicle was never heard.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from fcservice.service.app import FlightService
from fcservice.service.cli import StopSignals, fly
from fcservice.service.options import ServiceOptions


async def test_a_signal_before_the_service_runs_stops_it_at_once_and_cleanly(tmp_path) -> None:
    with StopSignals() as signals:
        os.kill(os.getpid(), signal.SIGTERM)  # would end the test run without the handler
        assert signals.received == [signal.SIGTERM]
        code = await fly(ServiceOptions(vehicle_url="udpin:127.0.0.1:0", hold=True), tmp_path / "run",
                         signals=signals)
    tmp_path = tmp_path / "run"
    # nothing was flown and the vehicle never heard: non-zero, and no run folder left behind
    assert code == 1 and not tmp_path.exists()


async def test_a_signal_after_the_flight_is_ignored_and_the_handlers_are_given_back(tmp_path) -> None:
    before = signal.getsignal(signal.SIGTERM)
    with StopSignals() as signals:
        service = FlightService(ServiceOptions(hold=True), tmp_path)
        signals.attach(service)
        signals.detach()
        os.kill(os.getpid(), signal.SIGTERM)
        assert signals.received == [signal.SIGTERM] and not service._stop.is_set()
    assert signal.getsignal(signal.SIGTERM) is before


def test_sigterm_while_waiting_for_a_vehicle_says_so_and_exits_non_zero_without_a_run_folder(tmp_path) -> None:
    service = subprocess.Popen([sys.executable, "-m", "fcservice", "run", "--vehicle", "udpin:127.0.0.1:0",
                                "--hold", "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        assert "preparing the control laws" in service.stdout.readline()
        assert "listening on" in service.stdout.readline()
        assert "waiting for the vehicle's heartbeat on udpin:127.0.0.1:0 (1 s)" in service.stdout.readline()
        service.send_signal(signal.SIGTERM)
        out, err = service.communicate(timeout=60)
    finally:
        if service.poll() is None:
            service.kill()
            service.communicate()
    assert service.returncode == 1 and "Traceback" not in err, err
    assert "nothing was flown" in err and not any(tmp_path.iterdir())
