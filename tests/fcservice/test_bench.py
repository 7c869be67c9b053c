"""Smoke of `fcservice bench --quick --json` as a real subprocess: the figures are there and are
finite numbers (or None with a reason). Never a timed assert: the machine is shared and noisy."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.bench import TARGETS, format_markdown
from fcservice.bench.mavlink import _cpu_per_period, _period_split
from fcservice.bench.report import _target_for
from fcservice.control.laws import LAWS
from plant.link import TlogWriter

FIGURES = (
    "control_step_us",
    "batch_ns_per_run_step",
    "fractional_us",
    "physics_step_us",
    "sim_realtime_factor",
    "sim_realtime_factor_cpu",
    "sim_time_share",
    "lockstep_realtime_factor",
    "lockstep_round_trip_ms",
    "loop_jitter_ms",
    "latency_ms",
    "lockstep_period_split_ms",
    "cpu_percent",
    "cpu_us_per_period",
    "latency_split_ms",
    "mavlink_scenario_attempts",
    "rss_growth_mb",
    "peers",
    "startup_s",
    "mavlink_ping_pong_us",
    "lockstep_floor_realtime_factor",
)


def _leaves(value, path):
    if isinstance(value, dict):
        for key, sub in value.items():
            yield from _leaves(sub, f"{path}.{key}")
    else:
        yield path, value


@pytest.fixture(scope="module")
def quick_result():
    done = subprocess.run(
        [sys.executable, "-m", "fcservice", "bench", "--quick", "--json"], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert "bench:" in done.stderr  # progress goes to stderr, stdout is only the JSON
    return json.loads(done.stdout)


@pytest.mark.timeout(330)
def test_quick_json_has_every_figure_as_a_finite_number_or_a_reasoned_null(quick_result):
    assert set(FIGURES) <= set(quick_result)
    unavailable = quick_result["unavailable"]
    for figure in FIGURES:
        for path, value in _leaves(quick_result[figure], figure):
            if value is None:
                assert any(path == key or path.startswith(key + ".") for key in unavailable), path
            else:
                assert isinstance(value, (int, float)) and not isinstance(value, bool), path
                assert math.isfinite(value), path
    assert all(isinstance(reason, str) and reason for reason in unavailable.values())


@pytest.mark.timeout(330)
def test_quick_json_covers_every_law_and_size(quick_result):
    assert set(quick_result["control_step_us"]) == set(LAWS)
    assert all(set(v) == {"median", "p99", "cpu_median"} for v in quick_result["control_step_us"].values())
    assert all(set(v) == {"1", "100", "10000"} for v in quick_result["batch_ns_per_run_step"].values())
    assert set(quick_result["fractional_us"]) == {"oustaloup", "grunwald_letnikov"}
    assert set(quick_result["sim_realtime_factor"]) == set(LAWS)
    # --quick flies nothing over MAVLink, and says so
    assert quick_result["lockstep_realtime_factor"] is None
    assert "quick" in quick_result["unavailable"]["lockstep_realtime_factor"]


def test_targets_match_the_figures_they_name():
    assert _target_for("control_step_us.nnfobc.median") == TARGETS["control_step_us.*.median"]
    assert _target_for("control_step_us.nnfobc.p99") is None
    assert _target_for("batch_ns_per_run_step.bc.10000") == ("<=", 1000.0)
    assert _target_for("batch_ns_per_run_step.bc.100") is None


def test_markdown_table_says_met_or_missed_and_why_not_measured():
    result = {
        "meta": {"machine": "m", "python": "3", "numpy": "2", "load_average": [0], "utc": "now", "quick": True},
        "control_step_us": {"bc": {"median": 25.0, "p99": 80.0}, "fobc": {"median": 100.0, "p99": 1.0}},
        "lockstep_realtime_factor": None,
        "unavailable": {"lockstep_realtime_factor": "not flown"},
    }
    table = format_markdown(result)
    assert "| control_step_us.bc.median | 25 | <= 50 | yes (2x) |" in table
    assert "| control_step_us.fobc.median | 100 | <= 50 | no (0.5x) |" in table
    assert "| lockstep_realtime_factor | n/a | >= 20 | not flown |" in table


def _odometry(mav, t_us):
    nan_covariance = [math.nan] + [0.0] * 20
    return mav.odometry_encode(
        t_us,
        1,
        12,
        0.0,
        0.0,
        -1.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        nan_covariance,
        nan_covariance,
        0,
        3,
        100,
    ).pack(mav)


def _attitude_target(mav, t_ms):
    return mav.set_attitude_target_encode(t_ms, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5).pack(mav)


def test_period_split_pairs_each_state_with_its_answer_across_the_two_tlogs(tmp_path):
    plant_mav, service_mav = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 191)
    with TlogWriter(tmp_path / "plant.tlog") as plant, TlogWriter(tmp_path / "service.tlog") as service:
        for k, t0 in enumerate((100.0, 100.002)):
            state_us = 4000 * (k + 1)
            plant.write(_odometry(plant_mav, state_us), t0)  # API link
            service.write(_odometry(plant_mav, state_us), t0 + 0.0002)  # 0.2 ms there
            service.write(_attitude_target(service_mav, state_us // 1000), t0 + 0.0013)  # 1.1 ms of service
            if k == 1:
                plant.write(_odometry(plant_mav, state_us), t0 + 0.0001)  # the GCS link's copy
            plant.write(_attitude_target(service_mav, state_us // 1000), t0 + 0.0015)  # 0.2 ms back
        plant.write(_odometry(plant_mav, 12000), 100.0040)  # 0.5 ms of plant
    split = _period_split(tmp_path / "plant.tlog", tmp_path / "service.tlog", 99.0, 101.0)
    assert split["service"] == pytest.approx(1.1, abs=0.01)
    assert split["transport"] == pytest.approx(0.4, abs=0.01)
    assert split["plant"] == pytest.approx(0.5, abs=0.01)
    with pytest.raises(RuntimeError):
        _period_split(tmp_path / "plant.tlog", tmp_path / "service.tlog", 0.0, 1.0)


def test_cpu_per_period_is_the_slope_inside_the_flown_ticks():
    wall = 10.0 + np.arange(1001) * 0.004  # 1000 periods over 4 s
    samples = [(9.0, 0.0, 0.0), (10.5, 1.0, 2.0), (13.5, 1.3, 2.6), (20.0, 9.0, 9.0)]
    per_period = _cpu_per_period(samples, wall)
    assert per_period["service"] == pytest.approx(0.3 / 750 * 1e6)
    assert per_period["plant"] == pytest.approx(0.6 / 750 * 1e6)
    assert _cpu_per_period(samples[:2], wall) is None
