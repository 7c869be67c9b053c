"""`fcservice run` against the real ArduCopter SITL (ArduPilot's firmware and physics), when there is one.

Set ``FCS_ARDUPILOT_SITL`` to a ``run`` script like ``../shared/ardupilot-sitl/run``;
``FCS_ARDUPILOT_INSTANCE`` picks the instance (default 6, clear of the ones people start by
hand). One SITL for the session, booted from ArduPilot's defaults with its arming checks skipped
(``ARMING_SKIPCHK -1``: arming then waits ~9 s after boot, not ~23–45 s for the EKF's checks) and
its GUID_OPTIONS left at 0 (thrust as a climb rate), so the two flights, in this order, are:

1. thrust semantics wrong: refused before arming with one line, exit 2;
2. with ``--set-raw-thrust`` (the user's consent) GUID_OPTIONS bit 3 set, iv-hover flown in
   GUIDED_NOGPS, a ground station switching FC_CTRL on component 191 mid-flight (C-cast, as
   QGroundControl writes to an ArduPilot vehicle's components), LAND and ArduCopter's own
   auto-disarm; exit 0.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.laws import law_id
from support.ardupilot_sitl import ArduPilotSitl
from support.ground_station import Sender, signer
from support.sitl_script import sitl_run_script

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="session")
def ardupilot_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    """A started ArduCopter SITL; the UDP port the service listens on for it."""
    sitl = ArduPilotSitl(
        sitl_run_script("FCS_ARDUPILOT_SITL"),
        tmp_path_factory.mktemp("ardupilot"),
        int(os.environ.get("FCS_ARDUPILOT_INSTANCE", "6")),
        {"ARMING_SKIPCHK": -1},
    )
    url = sitl.start()
    yield int(url.rsplit(":", 1)[1])
    sitl.stop()


def _service(port: int, out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fcservice",
            "run",
            "--vehicle",
            f"udpin:127.0.0.1:{port}",
            "--out",
            str(out),
            "--connect-timeout",
            "60",
            "--rate",
            "100",
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _events(out: Path) -> tuple[dict, list[str]]:
    (run_file,) = out.glob("*/run.json")
    run = json.loads(run_file.read_text())
    return run, [e["event"] for e in run["events"]]


def test_climb_rate_thrust_is_refused_before_arming_with_one_line(ardupilot_sitl: int, tmp_path: Path) -> None:
    service = _service(ardupilot_sitl, tmp_path, "--scenario", "iv-hover", "--law", "pid")
    stdout, _ = service.communicate(timeout=300)
    assert service.returncode == 2, stdout
    refused = [line for line in stdout.splitlines() if line.startswith("flight refused: thrust semantics")]
    assert len(refused) == 1 and "GUID_OPTIONS = 0" in refused[0] and "--set-raw-thrust" in refused[0], stdout
    run, events = _events(tmp_path)
    assert run["autopilot"] == "ardupilot" and "armed" not in events


def test_ardupilot_flies_iv_hover_switches_law_from_a_ground_station_and_lands_by_itself(
    ardupilot_sitl: int, tmp_path: Path
) -> None:
    service = _service(
        ardupilot_sitl, tmp_path, "--scenario", "iv-hover", "--law", "pid", "--duration", "12", "--set-raw-thrust"
    )
    assert service.stdout is not None
    lines: list[str] = []
    gcs, codec = Sender(("127.0.0.1", ardupilot_sitl)), signer(None, 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    try:
        for line in service.stdout:
            lines.append(line)
            if line.startswith("  t =   5.0"):  # mid-scenario: the ground station switches the law
                gcs.send(
                    codec.param_set_encode(
                        1, 191, b"FC_CTRL", float(law_id("nnfobc")), mavlink.MAV_PARAM_TYPE_INT32
                    ).pack(codec)
                )
        service.wait(60)
    finally:
        gcs.close()
    stdout = "".join(lines)
    assert service.returncode == 0, stdout
    run, events = _events(tmp_path)
    assert run["result"] == "landed" and run["autopilot"] == "ardupilot"
    assert any(e.startswith("GUID_OPTIONS set from 0 to 8") for e in events), events
    assert events.index("offboard (confirmed by the heartbeat)") < events.index("armed")
    assert "law switched to NNFOBC" in events, events
    # landing is ArduCopter's LAND mode: its land detector disarms, the service never does
    assert any(e.startswith("disarmed by the autopilot") for e in events) and "disarmed" not in events
    assert run["state_rate_hz"] > 0
