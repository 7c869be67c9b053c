"""Smoke of `fcservice bench --quick --json` as a real subprocess: the figures are there and are
finite numbers (or None with a reason). Never a timed assert: the machine is shared and noisy."""

import json
import math
import subprocess
import sys

import pytest

from fcservice.bench import TARGETS, _target_for, format_markdown
from fcservice.control.laws import LAWS

FIGURES = ("control_step_us", "batch_ns_per_run_step", "fractional_us", "physics_step_us",
           "sim_realtime_factor", "sim_realtime_factor_cpu", "sim_time_share",
           "lockstep_realtime_factor", "lockstep_round_trip_ms", "loop_jitter_ms", "latency_ms",
           "cpu_percent", "mavlink_scenario_attempts", "rss_growth_mb", "peers")


def _leaves(value, path):
    if isinstance(value, dict):
        for key, sub in value.items():
            yield from _leaves(sub, f"{path}.{key}")
    else:
        yield path, value


@pytest.fixture(scope="module")
def quick_result():
    done = subprocess.run([sys.executable, "-m", "fcservice", "bench", "--quick", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "bench:" in done.stderr  # progress goes to stderr, stdout is only the JSON
    return json.loads(done.stdout)


@pytest.mark.timeout(150)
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


@pytest.mark.timeout(150)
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
    result = {"meta": {"machine": "m", "python": "3", "numpy": "2", "load_average": [0], "utc": "now",
                       "quick": True},
              "control_step_us": {"bc": {"median": 25.0, "p99": 80.0}, "fobc": {"median": 100.0, "p99": 1.0}},
              "lockstep_realtime_factor": None,
              "unavailable": {"lockstep_realtime_factor": "not flown"}}
    table = format_markdown(result)
    assert "| control_step_us.bc.median | 25 | <= 50 | yes (2x) |" in table
    assert "| control_step_us.fobc.median | 100 | <= 50 | no (0.5x) |" in table
    assert "| lockstep_realtime_factor | n/a | >= 20 | not flown |" in table
