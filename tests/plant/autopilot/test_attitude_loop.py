"""plant.autopilot.attitude_loop: the PX4-like attitude P and rate PID, against a trivial plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import frames
from plant.autopilot.attitude_loop import AttitudeLoopGains, RateLoopState, attitude_rate_setpoint, rate_loop_step

GAINS = AttitudeLoopGains()
LEVEL = (1.0, 0.0, 0.0, 0.0)


def quat(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> list[float]:
    return frames.euler_to_quat([roll, pitch, yaw]).tolist()


def test_no_error_gives_the_feed_forward() -> None:
    assert attitude_rate_setpoint(LEVEL, LEVEL, (0.1, -0.2, 0.3), GAINS) == pytest.approx((0.1, -0.2, 0.3))


@pytest.mark.parametrize("axis", [0, 1])
def test_a_small_tilt_error_is_p_times_the_angle(axis: int) -> None:
    angles = [0.0, 0.0, 0.0]
    angles[axis] = 0.02
    rates = attitude_rate_setpoint(LEVEL, quat(*angles), (0.0, 0.0, 0.0), GAINS)
    expected = np.zeros(3)
    expected[axis] = GAINS.attitude_p[axis] * 0.02
    assert np.allclose(rates, expected, rtol=1e-3, atol=1e-6)


def test_yaw_is_weighted_down_like_px4() -> None:
    rates = attitude_rate_setpoint(LEVEL, quat(yaw=0.02), (0.0, 0.0, 0.0), GAINS)
    weight = GAINS.attitude_p[2] / GAINS.attitude_p[0]
    assert rates[2] == pytest.approx(GAINS.attitude_p[2] * weight * 0.02, rel=1e-3)
    assert abs(rates[0]) < 1e-9 and abs(rates[1]) < 1e-9


def test_rates_are_limited() -> None:
    rates = attitude_rate_setpoint(LEVEL, quat(roll=1.5), (0.0, 0.0, 9.0), GAINS)
    assert all(abs(r) <= m + 1e-12 for r, m in zip(rates, GAINS.rate_max))
    assert rates[0] == pytest.approx(GAINS.rate_max[0]) and rates[2] == pytest.approx(GAINS.rate_max[2])


def test_upside_down_target_is_finite_and_turns() -> None:
    rates = attitude_rate_setpoint(LEVEL, quat(roll=math.pi), (0.0, 0.0, 0.0), GAINS)
    assert all(math.isfinite(r) for r in rates) and max(abs(r) for r in rates) > 1.0


def test_rate_pid_integrates_and_scales_by_inertia() -> None:
    inertia = (0.01, 0.02, 0.03)
    state, torque = rate_loop_step(RateLoopState(), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), inertia, GAINS, 0.001)
    assert torque[1] == pytest.approx(inertia[1] * (GAINS.rate_p[1] + GAINS.rate_i[1] * 0.001))
    assert state.integral[0] == pytest.approx(GAINS.rate_i[0] * 0.001)
    for _ in range(100000):
        state, _ = rate_loop_step(state, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), inertia, GAINS, 0.001)
    assert state.integral == pytest.approx(GAINS.integrator_limit)  # anti-windup bound


def test_closed_loop_on_a_rigid_body_converges_to_the_target() -> None:
    """GIVEN a torque-free rigid body (J, no gravity), WHEN the cascade runs at 1 kHz for 2 s,
    THEN the attitude reaches a 30° tilt with yaw, and the rates settle."""
    inertia = np.array([7.5e-3, 7.5e-3, 1.3e-2])
    q = np.array(LEVEL)
    omega = np.zeros(3)
    target = quat(roll=0.4, pitch=-0.3, yaw=0.5)
    state = RateLoopState()
    dt = 1e-3
    for _ in range(4000):
        rate_sp = attitude_rate_setpoint(q.tolist(), target, (0.0, 0.0, 0.0), GAINS)
        state, torque = rate_loop_step(state, omega.tolist(), rate_sp, inertia, GAINS, dt)
        omega = omega + dt * (np.asarray(torque) - np.cross(omega, inertia * omega)) / inertia
        q = frames.quat_normalize(q + dt * 0.5 * frames.quat_multiply(q, np.concatenate(([0.0], omega))))
    error = frames.quat_multiply(frames.quat_conjugate(q), target)
    assert 2.0 * math.acos(min(abs(error[0]), 1.0)) < math.radians(1.0)
    assert np.linalg.norm(omega) < 0.02
