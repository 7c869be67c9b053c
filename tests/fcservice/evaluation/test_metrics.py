"""Metrics on hand-made flights equal their closed forms."""

import math

import numpy as np
import pytest

from fcservice.control.laws import law_id
from fcservice.evaluation.metrics import AXES, compute_metrics, jsonable, segment_metrics
from fcservice.flightlog import FlightLog


def _log(t, y, y_ref, u=None, clipped=None, **meta):
    n = len(t)
    return FlightLog(t=t, y=y, y_ref=y_ref, u=np.zeros((n, 6)) if u is None else u,
                     law=np.ones(n, dtype=int),
                     clipped=np.zeros(n, dtype=bool) if clipped is None else clipped,
                     compute_time=np.full(n, 1e-4), meta=meta)


def test_rmse_of_a_sine_error_is_amplitude_over_sqrt2():
    # GIVEN an error a·sin(ωt) on x over whole periods, and zero elsewhere
    t = np.arange(0.0, 20.0, 0.004)
    a = 0.3
    y_ref = np.zeros((t.size, 6))
    y = np.zeros_like(y_ref)
    y[:, 0] = a * np.sin(2 * np.pi * 0.5 * t)
    # WHEN the metrics are computed
    m = compute_metrics(_log(t, y, y_ref))
    # THEN J_x = a/√2, MaxAE_x = a, and the sums only carry x
    assert m["rmse_x"] == pytest.approx(a / math.sqrt(2), rel=1e-6)
    assert m["maxae_x"] == pytest.approx(a, rel=1e-4)
    assert m["rmse_position"] == pytest.approx(a / math.sqrt(2), rel=1e-6)
    assert m["rmse_rotation"] == 0.0 and m["maxae_rotation"] == 0.0
    assert m["rmse_position_euclidean"] == pytest.approx(a / math.sqrt(2), rel=1e-6)
    assert m["diverged"] == 0.0


def test_maxae_and_rmse_of_a_step_response():
    # GIVEN a unit step on roll that the vehicle follows with an exponential e^{-t/τ}
    t = np.arange(0.0, 60.0, 0.004)
    tau = 0.5
    y_ref = np.zeros((t.size, 6))
    y_ref[:, 3] = 1.0
    y = np.zeros_like(y_ref)
    y[:, 3] = 1.0 - np.exp(-t / tau)
    m = compute_metrics(_log(t, y, y_ref))
    # THEN MaxAE is the full step and J² = (1/T)∫e^{-2t/τ} dt = τ/(2T) (1 − e^{−2T/τ})
    T = t.size * 0.004
    assert m["maxae_roll"] == pytest.approx(1.0)
    assert m["rmse_roll"] == pytest.approx(math.sqrt(tau / (2 * T)), rel=0.01)
    assert m["maxae_rotation"] == pytest.approx(1.0)


def test_position_sum_and_euclidean_differ_as_they_should():
    # constant errors 0.3, 0.4 on x, y: J sum 0.7, Euclidean 0.5
    t = np.arange(0.0, 1.0, 0.01)
    y_ref = np.zeros((t.size, 6))
    y = np.zeros_like(y_ref)
    y[:, 0], y[:, 1] = 0.3, 0.4
    m = compute_metrics(_log(t, y, y_ref))
    assert m["rmse_position"] == pytest.approx(0.7)
    assert m["rmse_position_euclidean"] == pytest.approx(0.5)


def test_yaw_error_is_wrapped_across_pi():
    t = np.arange(0.0, 1.0, 0.01)
    y_ref = np.zeros((t.size, 6))
    y = np.zeros_like(y_ref)
    y_ref[:, 5], y[:, 5] = math.pi - 0.01, -math.pi + 0.01
    assert compute_metrics(_log(t, y, y_ref))["rmse_yaw"] == pytest.approx(0.02)


def test_effort_chattering_and_saturation():
    # U_z a square wave ±1 N around 6 N switching every sample; a 1 Hz sine on U_phi
    dt = 0.01
    t = np.arange(0.0, 10.0, dt)  # an even number of samples, duration T = 9.99 s
    T = t[-1]
    u = np.zeros((t.size, 6))
    u[:, 2] = 6.0 + np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    u[:, 3] = np.sin(2 * np.pi * t)
    clipped = np.zeros(t.size, dtype=bool)
    clipped[: t.size // 4] = True
    m = compute_metrics(_log(t, np.zeros((t.size, 6)), np.zeros((t.size, 6)), u=u, clipped=clipped))
    assert m["effort_rms_z"] == pytest.approx(math.sqrt(37.0))
    # 2 N per step, t.size − 1 steps over T
    assert m["chattering_z"] == pytest.approx(2.0 * (t.size - 1) / T)
    # total variation of a unit sine is 4 per period: 4 /s at 1 Hz
    assert m["chattering_roll"] == pytest.approx(4.0, rel=2e-3)
    assert m["saturation_pct"] == pytest.approx(100.0 * (t.size // 4) / t.size)


def test_divergence_is_a_departure_that_lasts_not_an_overshoot():
    t = np.arange(0.0, 5.0, 0.01)
    y_ref = np.zeros((t.size, 6))
    y = np.zeros_like(y_ref)
    y[(t >= 1.0) & (t < 1.5), 3] = 2.0  # a 2 rad excursion for 0.5 s that recovers
    assert compute_metrics(_log(t, y, y_ref))["diverged"] == 0.0
    y[t >= 3.0, 2] = -50.0  # 50 m off for the last 2 s
    assert compute_metrics(_log(t, y, y_ref))["diverged"] == 1.0
    y[-1, 2] = np.nan
    assert compute_metrics(_log(t, y, y_ref))["diverged"] == 1.0
    assert compute_metrics(_log(t, np.zeros_like(y_ref), y_ref, diverged=True))["diverged"] == 1.0


def test_rig_position_axes_are_nan_and_left_out_of_sums():
    t = np.arange(0.0, 1.0, 0.01)
    y_ref = np.zeros((t.size, 6))
    y_ref[:, :3] = np.nan
    y = np.zeros_like(y_ref)
    y[:, 3] = 0.1
    u = np.full((t.size, 6), np.nan)
    u[:, 3:] = 1.0
    m = compute_metrics(_log(t, y, y_ref, u=u))
    assert math.isnan(m["rmse_x"]) and math.isnan(m["rmse_position"])
    assert m["rmse_rotation"] == pytest.approx(0.1)
    assert math.isnan(m["effort_rms_x"]) and m["effort_rms_roll"] == 1.0
    assert m["diverged"] == 0.0
    assert jsonable(m)["rmse_x"] is None
    assert set(f"rmse_{a}" for a in AXES) <= set(m)


def test_metrics_are_over_scenario_time_zero_to_T_so_a_tick_at_T_changes_nothing():
    # GIVEN iv-eight flown perfectly but for a last tick at t = T = 60 s, where x_d has ended
    # (its window is [10, 60)) and jumped: the MAVLink flight's extra tick
    rate, duration = 250, 60.0
    t_in = np.arange(int(duration * rate)) / rate
    t_mav = np.append(t_in, duration)
    y_ref = np.zeros((t_mav.size, 6))
    y = np.zeros_like(y_ref)
    y_ref[-1, 0], y[-1, 0] = 0.0, 1.0  # the jump at t = 60 s
    in_process = compute_metrics(_log(t_in, y[:-1], y_ref[:-1], scenario="iv-eight"))
    over_mavlink = compute_metrics(_log(t_mav, y, y_ref, scenario="iv-eight"))
    # THEN both are over the same samples and see no jump
    assert over_mavlink == in_process
    assert over_mavlink["maxae_x"] == 0.0 and over_mavlink["samples"] == t_in.size
    # AND without a scenario (a hold) every sample counts
    assert compute_metrics(_log(t_mav, y, y_ref))["maxae_x"] == 1.0


def test_segments_cut_the_flight_where_the_law_changed_with_their_own_metrics():
    t = np.arange(0.0, 4.0, 0.004)
    y_ref = np.zeros((t.size, 6))
    y = np.zeros_like(y_ref)
    y[t >= 1.0, 0] = 0.2  # the second law tracks worse
    log = _log(t, y, y_ref)
    law = np.where(t < 1.0, law_id("nnfobc"), law_id("fobc"))
    log = FlightLog(t=t, y=y, y_ref=y_ref, u=log.u, law=law, clipped=log.clipped,
                    compute_time=log.compute_time, meta={})
    (first, m1), (second, m2) = segment_metrics(log)
    assert (first.law, second.law) == ("nnfobc", "fobc")
    assert first.t_to == second.t_from == pytest.approx(1.0)
    assert m1["samples"] + m2["samples"] == t.size
    assert m1["maxae_x"] == 0.0 and m2["maxae_x"] == pytest.approx(0.2)


def test_diverged_is_a_bool_and_samples_an_int():
    t = np.arange(0.0, 1.0, 0.01)
    m = compute_metrics(_log(t, np.zeros((t.size, 6)), np.zeros((t.size, 6))))
    assert m["diverged"] is False and isinstance(m["samples"], int)
