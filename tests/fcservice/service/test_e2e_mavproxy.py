"""Real MAVProxy, unmodified, on the plant's GCS port: fetch, show and set the service's parameters.

MAVProxy runs in a pseudo-terminal, typed at as a user types (its `--cmd` runs before the
service's component is known). It fetches component 191's parameters (MAVLink FTP first, which
the service refuses at once, then PARAM_REQUEST_LIST), shows FC_CTRL as the integer flown, and
`param set FC_CTRL 2` — a REAL32 PARAM_SET holding 2.0 — switches the law to FOBC mid-flight.
The transcript is written to the test's folder (mavproxy.txt).
"""

from __future__ import annotations

import os
import pty
import re
import select
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.laws import law_id
from fcservice.flightlog import read_flight_log
from fcservice.service.params import PARAMETERS
from plant.link import read_tlog

from .conftest import TORQUE, run_folder_of, run_summary, start_service

pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy is not installed")]
_ANSI = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]")
_FTP_OPEN_READ, _FTP_NAK = 4, 129  # MAVLink FTP opcodes: OpenFileRO, NAK
_SHOWN = r"{}\s+(-?\d[\d.eE+-]*)"  # a line of `param show`: name, then the value


class Terminal:
    """A program in a pseudo-terminal: type lines at it, wait for what it prints."""

    def __init__(self, command: list[str], cwd: Path, transcript: Path) -> None:
        master, slave = pty.openpty()
        self.process = subprocess.Popen(command, stdin=slave, stdout=slave, stderr=slave, cwd=cwd,
                                        env={**os.environ, "PYTHONUNBUFFERED": "1"})
        os.close(slave)
        self.master = master
        self.text = ""
        self.seen = 0  # where the next `expect` starts looking
        self.transcript = transcript.open("w")
        self.started = time.monotonic()

    def _read(self, timeout: float) -> None:
        ready, _, _ = select.select([self.master], [], [], timeout)
        if ready:
            try:
                data = os.read(self.master, 65536)
            except OSError:  # the program ended
                data = b""
            chunk = _ANSI.sub(b"", data).decode(errors="replace").replace("\r", "")
            self.text += chunk
            self.transcript.write(chunk)
            self.transcript.flush()

    def expect(self, pattern: str, timeout: float) -> re.Match:
        deadline = time.monotonic() + timeout
        while True:
            found = re.compile(pattern).search(self.text, self.seen)
            if found:
                self.seen = found.end()
                return found
            if time.monotonic() > deadline or self.process.poll() is not None:
                raise AssertionError(f"MAVProxy never printed {pattern!r}; it printed:\n{self.text[-3000:]}")
            self._read(0.2)

    def type(self, line: str) -> float:
        """Type one line; the time it was typed, in seconds since the start."""
        self.transcript.write(f"\n[{time.monotonic() - self.started:6.1f} s] >>> {line}\n")
        self.seen = len(self.text)
        os.write(self.master, (line + "\n").encode())
        return time.monotonic()

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(10)
        os.close(self.master)
        self.transcript.close()


def test_mavproxy_fetches_shows_and_switches_the_law_mid_flight(plant_factory, tmp_path):
    plant = plant_factory("iv-eight", TORQUE)  # the scenario start (MAV_CMD_USER_1) is the torque extension's
    mavproxy = Terminal(["mavproxy.py", f"--master=udpin:127.0.0.1:{plant.gcs_port}", "--state-basedir",
                         str(tmp_path)], tmp_path, tmp_path / "mavproxy.txt")
    service = None
    try:
        # GIVEN MAVProxy connected to the vehicle, done with the autopilot's own parameters
        mavproxy.expect(r"Detected vehicle 1:1", 180.0)
        mavproxy.expect(r"Received \d+ parameters", 120.0)
        # AND the service flying the eight with NNFOBC
        service = start_service(plant, tmp_path / "runs", "--scenario", "iv-eight", "--law", "nnfobc",
                                "--duration", "40", "--quiet")
        mavproxy.expect(r"Detected vehicle 1:191", 180.0)
        mavproxy.expect(r"Scenario iv-eight: time 0", 180.0)
        mavproxy.type("set target_component 191")
        mavproxy.expect(r"change target_component 191", 10.0)

        # WHEN the user fetches the service's parameters
        typed = mavproxy.type("param fetch")
        mavproxy.expect(rf"Received {len(PARAMETERS)} parameters", 60.0)
        fetch_time = time.monotonic() - typed
        # THEN none of MAVProxy's FTP requests timed out (the service refused FTP at once)
        assert "FTP: request timed out" not in mavproxy.text[mavproxy.text.index("change target_component"):]

        # AND FC_CTRL shows the law flown, as an integer
        mavproxy.type("param show FC_CTRL")
        shown = mavproxy.expect(_SHOWN.format("FC_CTRL"), 10.0)
        assert float(shown.group(1)) == law_id("nnfobc")

        # WHEN the user sets FC_CTRL to FOBC
        mavproxy.type("param set FC_CTRL 2")
        mavproxy.expect(r"law switched to FOBC", 20.0)
        time.sleep(3.0)  # MAVProxy re-sends a set it saw no matching answer to: let it settle
        assert "Failed to set FC_CTRL" not in mavproxy.text
        mavproxy.type("param show FC_CTRL")
        shown = mavproxy.expect(_SHOWN.format("FC_CTRL"), 10.0)
        assert float(shown.group(1)) == law_id("fobc")
        # AND every INT32 parameter shows as the integer it is, not a denormal
        mavproxy.type("param show FC_*")
        shown_from = mavproxy.seen
        mavproxy.expect(_SHOWN.format("FC_TILT_MAX"), 10.0)
        for name, value in re.findall(_SHOWN.format(r"(FC_\w+)"), mavproxy.text[shown_from:]):
            assert float(value) == 0.0 or abs(float(value)) > 1e-6, (name, value)

        code = service.wait(300)
    finally:
        mavproxy.close()
        if service is not None and service.poll() is None:
            service.kill()
    transcript = (tmp_path / "mavproxy.txt").read_text()
    print(f"param fetch took {fetch_time:.1f} s\n{transcript}")
    assert code == 0, service.stdout.read()

    # THEN the flight was NNFOBC, then FOBC from the set on, and landed
    folder = run_folder_of(tmp_path / "runs")
    assert run_summary(folder)["result"] == "landed"
    assert read_flight_log(folder / "flight.tlog").meta["laws"] == ["nnfobc", "fobc"]
    # AND the tlog shows why: MAVProxy's FTP open answered by a NAK, its REAL32 write accepted
    traffic = [m for _, m in read_tlog(folder / "flight.tlog")]
    ftp = [(m.get_srcComponent(), bytes(m.payload)[3]) for m in traffic if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    assert (230, _FTP_OPEN_READ) in ftp and (191, _FTP_NAK) in ftp
    assert any(m.get_type() == "PARAM_SET" and m.param_id == "FC_CTRL" and m.param_value == 2.0
               and m.param_type == mavlink.MAV_PARAM_TYPE_REAL32 for m in traffic)
