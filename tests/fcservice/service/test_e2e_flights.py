"""End to end in lockstep: `fcplant` (PX4-faithful, the default, with the exact state) and
`fcservice run` as processes, over real UDP.

Each flight takes off from the ground, flies a few seconds of scenario time, lands and
disarms; the position RMSE comes from the .tlog the service wrote (FCTICK records), so it is
what the service actually flew. Bounds (sum of the three per-axis RMSEs, scenarios.md): the
hover's includes its 0.5 m step at t = 0; iv-eight's includes the climb from 2 m to 4 m at
t = 0 and the first seconds of the figure eight.
"""

from __future__ import annotations

import subprocess

import pytest

from fcservice.control.laws import law_id
from fcservice.evaluation.metrics import compute_metrics
from fcservice.flightlog import read_flight_log

from .conftest import TORQUE, TRUE_STATE, assert_steady_ticks, run_folder_of, run_summary, service_command

pytestmark = pytest.mark.e2e

FLIGHTS = [
    # scenario, law, output, scenario seconds, bound on RMSE_position [m]
    ("iv-hover", "nnfobc", "attitude", 3.0, 0.25),
    ("iv-hover", "pid", "torque", 3.0, 0.25),
    ("iv-eight", "nnfobc", "torque", 12.0, 0.6),
    ("iv-eight", "pid", "attitude", 12.0, 0.6),
]


@pytest.mark.parametrize("scenario, law, output, duration, bound", FLIGHTS)
def test_flight_over_mavlink_tracks_within_bound(plant_factory, tmp_path, scenario, law, output,
                                                 duration, bound):
    # The bounds are on the laws' tracking: the state is the exact one (the estimator model's
    # drifting errors, decimetres, would be what is tracked: iv-hover with NNFOBC 0.37 m against
    # 0.15 m measured), the rest of the vehicle PX4's (125 Hz states, land detector, acks).
    # Torque output is not PX4's: the plant's torque extension takes it.
    plant = plant_factory(scenario, TRUE_STATE + (TORQUE if output == "torque" else ()))
    out = tmp_path / "runs"
    done = subprocess.run(
        service_command(plant, out, "--scenario", scenario, "--law", law, "--output", output,
                        "--duration", str(duration), "--quiet"),
        capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    folder = run_folder_of(out)
    summary = run_summary(folder)
    assert summary["result"] == "landed"
    log = read_flight_log(folder / "flight.tlog")
    assert log.meta["scenario"] == scenario and log.meta["output"] == output
    assert set(log.law.tolist()) == {law_id(law)}
    assert log.t[-1] == pytest.approx(duration, abs=0.25)
    assert_steady_ticks(log.t)
    metrics = compute_metrics(log)
    assert metrics["rmse_position"] < bound, metrics
    assert metrics["diverged"] == 0.0
