"""The estimator model: PX4's estimator cycle, seeded errors of the sizes asked, a delay, a batch axis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import frames
from plant.estimator import EstimatorParams, estimator_start, estimator_step, true_attitude

LEVEL_ROW = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(("predict", "cycle"), [(0.010, 0.008), (0.004, 0.004), (0.012, 0.012), (0.001, 0.004)])
def test_the_cycle_is_whole_imu_samples_as_px4_takes_them(predict: float, cycle: float) -> None:
    assert EstimatorParams(predict_period_s=predict).output_period_s == pytest.approx(cycle)


def _run(params: EstimatorParams, seed: int, batch: int, cycles: int, truth: np.ndarray = LEVEL_ROW) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    state = estimator_start(params, batch, rng)
    out = []
    for _ in range(cycles):
        state, estimate = estimator_step(params, state, np.tile(truth, (batch, 1)), rng)
        out.append(estimate)
    return out


def test_a_seed_gives_the_same_estimate_and_another_seed_another() -> None:
    params = EstimatorParams()
    a, b, c = (_run(params, seed, 2, 20) for seed in (3, 3, 4))
    assert np.array_equal(a[-1], b[-1])
    assert not np.allclose(a[-1], c[-1])


def test_the_drift_has_the_stationary_size_asked_and_each_vehicle_its_own() -> None:
    params = EstimatorParams(position_noise_m=0.0)
    estimates = _run(params, 1, 4000, 200)[-1]   # 1.6 s: each drifts, but its size stays
    spread = estimates[:, 0:3].std(axis=0)
    assert spread == pytest.approx([*params.xy_drift_sigma_m, params.z_drift_sigma_m], rel=0.1)
    heading = np.array([frames.quat_to_euler(q)[2] for q in estimates[:, 6:10]])
    assert heading.std() == pytest.approx(params.yaw_drift_sigma_rad, rel=0.1)


def test_the_drift_is_slow_and_the_noise_is_not() -> None:
    params = EstimatorParams()
    estimates = np.stack(_run(params, 2, 1, 1250))[:, 0]   # 10 s of one vehicle
    z = estimates[:, 2]
    step = np.diff(z)
    assert step.std() < 0.02                       # 8 ms apart: noise size, not the drift's
    assert np.ptp(z) > 3 * step.std()              # over 10 s it wanders well beyond the noise


def test_the_estimate_is_of_the_truth_delay_cycles_ago() -> None:
    params = EstimatorParams(delay_cycles=2, position_noise_m=0.0, xy_drift_sigma_m=(0.0, 0.0), z_drift_sigma_m=0.0)
    rng = np.random.default_rng(0)
    state = estimator_start(params, 1, rng)
    xs = []
    for k in range(6):
        truth = LEVEL_ROW.copy()
        truth[0] = float(k)
        state, estimate = estimator_step(params, state, truth[None, :], rng)
        xs.append(estimate[0, 0])
    assert xs == pytest.approx([0.0, 0.0, 0.0, 1.0, 2.0, 3.0])


def test_the_true_attitude_for_a_setpoint_is_estimated_as_the_setpoint() -> None:
    params = EstimatorParams(attitude_noise_rad=0.0, delay_cycles=0)
    rng = np.random.default_rng(5)
    state = estimator_start(params, 3, rng)
    wanted = frames.euler_to_quat(np.array([[0.1, -0.2, 1.0], [0.0, 0.0, 0.0], [0.3, 0.0, -2.0]]))
    state, _ = estimator_step(params, state, np.tile(LEVEL_ROW, (3, 1)), rng)
    truth = np.tile(LEVEL_ROW, (3, 1))
    truth[:, 6:10] = true_attitude(state, wanted)
    estimated = estimator_step(params, state, truth, rng)[1][:, 6:10]
    # the next cycle's drift moved a little: equal to far under a degree
    angle = [2 * math.degrees(math.acos(min(1.0, abs(float(np.dot(a, b)))))) for a, b in zip(estimated, wanted)]
    assert max(angle) < 0.5
