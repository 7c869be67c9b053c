"""plant.autopilot.attitude_loop: the PX4-like attitude P and rate PID, against a trivial plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import frames
from plant.autopilot.attitude_loop import (
    AttitudeLoopGains,
    BandwidthCapped,
    RateLoopState,
    attitude_rate_setpoint,
    rate_loop_step,
)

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


def _roll_step(vehicle: str, gains: AttitudeLoopGains, step: float = 0.05) -> tuple[float, float, float]:
    """A `step` [rad] roll step of a hovering vehicle through the plant's inner loop alone (1.5 s):
    overshoot / step, 1/t₆₃ [rad/s], and the largest error after 1 s / step."""
    from plant.autopilot.core import AutopilotCore
    from plant.autopilot.setpoints import AttitudeSetpoint
    from plant.params import load_vehicle
    from plant.scenario import InitialState
    from plant.simulator import Simulator

    simulator = Simulator(load_vehicle(vehicle), disturbances=False)
    simulator.reset(InitialState(position=(0.0, 0.0, 10.0)))
    core = AutopilotCore(simulator, control_period=1e-3, gains=gains)
    core.set_armed(True)
    setpoint = AttitudeSetpoint(tuple(quat(roll=step)), core.hover_thrust_norm)  # type: ignore[arg-type]
    roll = np.array([frames.quat_to_euler(core.step(setpoint).quaternion)[0] for _ in range(1500)])
    t = np.arange(1, roll.size + 1) * 1e-3
    late_error = np.abs(roll[t > 1.0] - step).max() / step
    return (roll.max() - step) / step, 1.0 / t[np.argmax(roll >= 0.632 * step)], late_error


@pytest.mark.parametrize("vehicle", ["thesis", "crazyflie", "sih-1kg", "quad-2kg"])
def test_a_loop_placed_at_a_bandwidth_is_damped_on_every_vehicle_motor(vehicle: str) -> None:
    """GIVEN the roll loop placed at 8, 15 and 30 rad/s for the vehicle's motor lag (5–50 ms),
    WHEN it takes a 0.05 rad roll step, THEN it overshoots little (without the motor in the design
    sih-1kg at 30 rad/s overshot 870 %, unstable), settles, and is faster the higher the bandwidth;
    above the motors' 1/τ_m it is placed there, with a warning."""
    from plant.params import load_vehicle

    tau = load_vehicle(vehicle).motor_time_constant
    speeds = []
    for bandwidth in (8.0, 15.0, 30.0):
        if bandwidth > 1.0 / tau:   # sih-1kg, quad-2kg at 30: at their motors' 1/τ_m instead
            with pytest.warns(BandwidthCapped, match="placed at"):
                gains = GAINS.with_bandwidth(bandwidth, tau)
            assert gains == GAINS.with_bandwidth(1.0 / tau, tau)
        else:
            gains = GAINS.with_bandwidth(bandwidth, tau)
        overshoot, speed, late_error = _roll_step(vehicle, gains)
        assert overshoot < 0.15 and late_error < 0.02, (bandwidth, overshoot, late_error)
        speeds.append(speed)
    assert speeds == sorted(speeds) and speeds[0] < speeds[-1] / 2


def test_with_bandwidth_refuses_what_cannot_be_a_bandwidth_or_a_motor_lag() -> None:
    for bandwidth, tau in ((0.0, 0.02), (math.nan, 0.02), (10.0, 0.0), (10.0, math.inf)):
        with pytest.raises(ValueError):
            GAINS.with_bandwidth(bandwidth, tau)
