"""`fcservice run` against a real PX4 SITL (PX4's own firmware and SIH physics), when there is one.

Set ``FCS_PX4_SITL`` to a ``run`` script like ``../shared/px4-sitl/run`` (``run WORKDIR
[INSTANCE]``); ``FCS_PX4_INSTANCE`` picks the instance (default 0: the API link on UDP 14540+n).
One PX4 for the session (started by the package's `fcservice.launchers.PX4Sitl`), three
flights: the PX4 profile's whole sequence (offboard confirmed by the heartbeat, landing to
PX4's land detector, disarm) on iv-hover, torque output refused before arming with one line,
and the baseline: PX4's own position controller flying iv-hover (``--baseline autopilot``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from fcservice.launchers import LaunchError, PX4Sitl
from support.sitl_script import sitl_run_script

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="session")
def px4_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A booted PX4 SITL; the service's --vehicle URL for it."""
    instance = int(os.environ.get("FCS_PX4_INSTANCE", "0"))
    px4 = PX4Sitl(sitl_run_script("FCS_PX4_SITL"), tmp_path_factory.mktemp("px4"), instance)
    try:
        url = px4.start()
    except LaunchError as exc:
        pytest.fail(str(exc))
    try:
        yield url
    finally:
        px4.stop()


def _fly(vehicle: str, out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fcservice", "run", "--vehicle", vehicle, "--out", str(out),
                           "--connect-timeout", "60", *args], capture_output=True, text=True, timeout=600)


def test_px4_flies_iv_hover_and_the_service_lands_and_disarms_it(px4_sitl: str, tmp_path: Path) -> None:
    done = _fly(px4_sitl, tmp_path, "--scenario", "iv-hover", "--law", "nnfobc", "--duration", "10")
    assert done.returncode == 0, done.stdout + done.stderr
    (run_file,) = tmp_path.glob("*/run.json")
    run = json.loads(run_file.read_text())
    events = [e["event"] for e in run["events"]]
    assert run["result"] == "landed" and run["autopilot"] == "px4"
    # offboard counted only once PX4's heartbeat showed it; PX4's land detector, then our disarm
    assert "offboard (confirmed by the heartbeat)" in events and events.index("armed") > events.index(
        "offboard (confirmed by the heartbeat)")
    assert events[-1] == "disarmed" and not any("NAV_LAND" in e for e in events)
    # PX4 answers MAV_CMD_USER_1 UNSUPPORTED: said once, in run.json and the report too
    assert sum("cannot apply the scenario's disturbances" in e for e in events) == 1
    assert "cannot apply the scenario's disturbances" in run["disturbances"]
    assert "cannot apply the scenario's disturbances" in (run_file.parent / "report.md").read_text()
    assert run["state_rate_hz"] > 0


def test_torque_output_is_refused_before_arming_with_one_line(px4_sitl: str, tmp_path: Path) -> None:
    done = _fly(px4_sitl, tmp_path, "--scenario", "iv-hover", "--law", "pid", "--output", "torque")
    assert done.returncode == 2, done.stdout + done.stderr
    refused = [line for line in done.stdout.splitlines() if line.startswith("flight refused: torque output")]
    assert len(refused) == 1 and "SET_ACTUATOR_CONTROL_TARGET" in refused[0], done.stdout
    (run_file,) = tmp_path.glob("*/run.json")
    events = [e["event"] for e in json.loads(run_file.read_text())["events"]]
    assert "armed" not in events


def test_the_baseline_is_px4s_own_position_controller_flying_the_same_reference(px4_sitl: str,
                                                                                tmp_path: Path) -> None:
    done = _fly(px4_sitl, tmp_path, "--scenario", "iv-hover", "--baseline", "autopilot", "--duration", "10")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "baseline autopilot (its own position controller)" in done.stdout
    (run_file,) = tmp_path.glob("*-iv-hover-autopilot/run.json")
    run = json.loads(run_file.read_text())
    events = [e["event"] for e in run["events"]]
    # the same flow as a law's: offboard, armed, take-off, the scenario, PX4's land detector, our disarm
    assert run["result"] == "landed" and run["law"] == run["baseline"] == "autopilot"
    assert events[-1] == "disarmed" and not any("NAV_LAND" in e for e in events)
    # labelled as the baseline and judged by the same metrics on the same samples
    metrics = json.loads((run_file.parent / "metrics.json").read_text())
    assert metrics["laws"] == ["autopilot"] and metrics["rmse_position"] > 0
    # a sample per state (PX4 sends ~125 Hz; a loaded machine reads fewer, never none for a second)
    assert metrics["samples"] > 10 * 25
    assert metrics["rmse_roll"] is None and metrics["rmse_yaw"] is not None  # PX4 computed the tilt
    assert "autopilot" in (run_file.parent / "report.md").read_text()
