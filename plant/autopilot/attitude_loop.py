"""The autopilot's inner loops, PX4-like: attitude P → body-rate setpoint, rate PID → torque.

This is the structure of PX4's `mc_att_control` / `mc_rate_control`, re-derived here:

- **Attitude** (Brescianini, Hehn, D'Andrea, "Nonlinear quadrocopter attitude control",
  ETH Zürich 2013, the paper PX4's AttitudeControl cites): the error is split into a reduced
  attitude (tilt: align the thrust axis) and a yaw part, and the yaw part is weighted by
  ``yaw_weight = P_ψ / P_φ`` so that a large heading error does not steal tilt authority.
  Rate setpoint ω_sp = P ∘ 2·vec(q⁻¹ ⊗ q_d) + ω_ff, clipped to the rate limits.
- **Rate**: α = K_p (ω_sp − ω) + ∫ K_i (ω_sp − ω) dt − K_d ω̇ as an angular acceleration
  [rad/s²], torque τ = J α. The gains are in physical units (PX4's normalised MC_*RATE_* gains
  fold the vehicle's torque authority in; here J does that), so they do not change when the
  vehicle's inertia parameters do.

Everything is in the body frame FLU; state is explicit. Both loops are written in scalar
maths for one vehicle: they run at the physics rate (1 kHz), where numpy's per-call overhead
(~1 µs × some 40 calls) would cost more than the physics step itself; the quaternion products
are those of `plant.frames.quat_multiply` written out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

__all__ = ["AttitudeLoopGains", "RateLoopState", "attitude_rate_setpoint", "rate_loop_step"]

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class AttitudeLoopGains:
    """Gains of the inner loops, per body axis (roll, pitch, yaw); PX4 parameter names in comments."""

    attitude_p: Vector3 = (6.5, 6.5, 2.8)
    # MC_ROLL_P, MC_PITCH_P, MC_YAW_P [1/s] (PX4 defaults)
    rate_max: Vector3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [rad/s] (PX4 defaults)
    rate_p: Vector3 = (25.0, 25.0, 12.0)
    # [1/s]: rate error → angular acceleration; the roll/pitch rate loop crosses over near
    # 20 rad/s, well below the 50 rad/s of the motors' 20 ms lag
    rate_i: Vector3 = (20.0, 20.0, 8.0)
    # [1/s²]
    rate_d: Vector3 = (0.05, 0.05, 0.0)
    # [-]: angular acceleration per rad/s² of measured ω̇ (derivative on measurement)
    integrator_limit: Vector3 = (30.0, 30.0, 10.0)
    # [rad/s²]: bound of the integral term

    @cached_property   # read every physics step; the gains are frozen
    def yaw_weight(self) -> float:
        """How much of the yaw error the attitude loop corrects relative to tilt (PX4)."""
        return min(max(self.attitude_p[2] / self.attitude_p[0], 0.0), 1.0) if self.attitude_p[0] > 0 else 1.0


@dataclass(frozen=True)
class RateLoopState:
    """The rate PID's memory: its integral [rad/s²] and the last measured body rates [rad/s]."""

    integral: Vector3 = (0.0, 0.0, 0.0)
    previous_rates: Vector3 | None = None


def _clip(value: float, bound: float) -> float:
    return min(max(value, -bound), bound)


def _multiply(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _conjugate(q: Sequence[float]) -> tuple[float, float, float, float]:
    return (q[0], -q[1], -q[2], -q[3])


def _unit(q: Sequence[float]) -> tuple[float, float, float, float]:
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = 1.0 if q[0] >= 0.0 else -1.0  # canonical: w ≥ 0, the shorter way round
    return (sign * q[0] / norm, sign * q[1] / norm, sign * q[2] / norm, sign * q[3] / norm)


def _thrust_axis(q: Sequence[float]) -> tuple[float, float, float]:
    """Third column of R(q): the body z axis in the world (as `plant.frames.quat_to_rotation`)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def attitude_rate_setpoint(
    q_nwu_flu: Sequence[float],
    q_desired_nwu_flu: Sequence[float],
    body_rates_ff: Sequence[float],
    gains: AttitudeLoopGains,
) -> Vector3:
    """Body-rate setpoint FLU [rad/s] that turns attitude ``q`` toward ``q_desired``.

    The desired attitude is first reduced to the tilt that aligns the thrust axis (z_B), then
    the remaining yaw rotation is added back scaled by ``gains.yaw_weight``; the error
    quaternion q⁻¹ ⊗ q_d, times the P gains, plus ``body_rates_ff``, is the setpoint, clipped
    to ``gains.rate_max``.
    """
    q = _unit(q_nwu_flu)
    q_d = _unit(q_desired_nwu_flu)
    ex, ey, ez = _thrust_axis(q)
    dx, dy, dz = _thrust_axis(q_d)
    dot = ex * dx + ey * dy + ez * dz
    if dot < -1.0 + 1e-6:
        # Thrust axes opposite: "tilt only" is undefined, chase the full attitude.
        q_reduced = q_d
    else:
        # Shortest arc from z_B to z_B,d in the world frame, applied on top of q.
        tilt = _unit((1.0 + dot, ey * dz - ez * dy, ez * dx - ex * dz, ex * dy - ey * dx))
        q_reduced = _multiply(tilt, q)
    q_yaw = _unit(_multiply(_conjugate(q_reduced), q_d))
    weight = gains.yaw_weight
    w = min(max(q_yaw[0], -1.0), 1.0)
    z = min(max(q_yaw[3], -1.0), 1.0)
    q_target = _multiply(q_reduced, (math.cos(weight * math.acos(w)), 0.0, 0.0, math.sin(weight * math.asin(z))))
    q_error = _unit(_multiply(_conjugate(q), q_target))
    p, m, ff = gains.attitude_p, gains.rate_max, body_rates_ff
    return (_clip(2.0 * q_error[1] * p[0] + ff[0], m[0]),
            _clip(2.0 * q_error[2] * p[1] + ff[1], m[1]),
            _clip(2.0 * q_error[3] * p[2] + ff[2], m[2]))


def rate_loop_step(
    state: RateLoopState,
    body_rates: Sequence[float],
    rate_setpoint: Sequence[float],
    inertia: Sequence[float],
    gains: AttitudeLoopGains,
    dt: float,
) -> tuple[RateLoopState, Vector3]:
    """One step of the rate PID: the new state and the body torque FLU [N m].

    ``inertia`` is the diagonal of J the autopilot assumes (the nominal vehicle's).
    """
    rates = (float(body_rates[0]), float(body_rates[1]), float(body_rates[2]))
    previous = rates if state.previous_rates is None else state.previous_rates
    integral = []
    torque = []
    for axis in range(3):
        error = rate_setpoint[axis] - rates[axis]
        accumulated = _clip(state.integral[axis] + gains.rate_i[axis] * error * dt, gains.integrator_limit[axis])
        derivative = (rates[axis] - previous[axis]) / dt
        acceleration = gains.rate_p[axis] * error + accumulated - gains.rate_d[axis] * derivative
        integral.append(accumulated)
        torque.append(float(inertia[axis]) * acceleration)
    return (RateLoopState(integral=(integral[0], integral[1], integral[2]), previous_rates=rates),
            (torque[0], torque[1], torque[2]))
