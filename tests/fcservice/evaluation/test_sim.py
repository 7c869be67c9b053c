"""In-process runs: the loop, its log, and the `fcservice sim` command (short runs; the full
60 s campaign is in test_campaign.py)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fcservice.control.laws import law_id
from fcservice.evaluation.metrics import DIVERGED_HOLD_TIME, outside_envelope, tracking_errors
from fcservice.evaluation.sim import simulate


def test_free_flight_log_has_the_references_and_the_cascade_attitude():
    log = simulate("iv-hover", "bc", duration=1.0)
    assert len(log) == 250 and log.t[1] == pytest.approx(1 / 250)
    assert np.all(log.law == law_id("bc"))
    np.testing.assert_allclose(log.y_ref[:, 2], 2.5)
    assert log.y[0, 2] == pytest.approx(2.0)  # iv-hover starts at 2 m
    assert np.all(np.isfinite(log.y_ref)) and np.all(np.isfinite(log.u))
    assert log.meta["scenario"] == "iv-hover" and log.meta["diverged"] is False
    assert log.meta["output"] == "torque" and log.meta["rate_hz"] == 250.0
    # climbing towards 2.5 m: the z law asks for more than the weight at first
    assert log.u[0, 2] > 0.65 * 9.81


def test_rig_run_has_no_position_reference_and_no_position_command():
    log = simulate("iii-step", "sosmc", output="attitude", duration=0.5)
    assert np.all(np.isnan(log.y_ref[:, :3])) and np.all(np.isnan(log.u[:, :3]))
    np.testing.assert_allclose(log.y[:, :3], 0.0)  # the gimbal holds position
    np.testing.assert_allclose(log.y_ref[:, 3:], 1.0)  # unit steps on φ, θ, ψ
    assert log.meta["output"] == "torque"  # the rig always flies torque


def test_runs_are_deterministic():
    a = simulate("iv-circle", "nnfobc", duration=0.4)
    b = simulate("iv-circle", "nnfobc", duration=0.4)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.u, b.u)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fcservice", *args], capture_output=True,
                          text=True, timeout=120)


def test_sim_command_prints_the_metrics_json_it_writes(tmp_path):
    out = tmp_path / "run"
    result = _cli("sim", "--scenario", "iv-eight", "--law", "pid", "--duration", "1",
                  "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)
    assert printed == json.loads((out / "metrics.json").read_text())
    record = json.loads((out / "run.json").read_text())
    assert record["law"] == "pid" and record["seed"] is None and record["rate_hz"] == 250.0
    for name in ("flight.npz", "report.md", "responses.png", "controls.png", "trajectory.png"):
        assert (out / name).is_file(), name
    # the run folder is what `fcservice report` reads back, to the same numbers
    report = _cli("report", str(out), "--json")
    assert report.returncode == 0, report.stderr
    again = json.loads(report.stdout)[str(out)]
    assert again["rmse_position"] == pytest.approx(printed["rmse_position"])


def test_sim_command_with_an_unknown_scenario_says_so_in_one_line():
    result = _cli("sim", "--scenario", "iv-nowhere", "--law", "bc")
    assert result.returncode == 2
    assert "unknown scenario 'iv-nowhere'" in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_a_user_scenario_from_toml_runs(tmp_path):
    path = tmp_path / "my-hop.toml"
    path.write_text('title = "hop"\nchapter = 4\nrig = "free"\nduration = 1.0\n'
                    '[initial]\nposition = [0.0, 0.0, 1.0]\n'
                    '[reference]\nz = 1.5\n')
    log = simulate(str(path), "bc")
    assert len(log) == 250 and log.meta["scenario"] == "my-hop"
    assert math.isfinite(log.y[-1, 2]) and log.y[-1, 2] > 1.0


def test_a_run_that_stays_out_of_the_envelope_stops_early_and_is_flagged(tmp_path):
    # a reference 40 m above the start cannot be reached within the 1 s hold time
    path = tmp_path / "far.toml"
    path.write_text('chapter = 4\nrig = "free"\nduration = 5.0\n[initial]\nposition = [0.0, 0.0, 2.0]\n'
                    '[reference]\nz = 42.0\n')
    log = simulate(str(path), "bc")
    assert log.meta["diverged"] is True
    assert 1.0 <= log.t[-1] < 1.1
    # it stops at the very sample that completes the hold time outside the envelope
    outside = outside_envelope(tracking_errors(log))
    first = int(np.flatnonzero(outside)[0])
    assert outside[first:].all()
    assert log.t[-1] - log.t[first] >= DIVERGED_HOLD_TIME > log.t[-2] - log.t[first]
