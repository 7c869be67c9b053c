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

Everything is in the body frame FLU; state is explicit. Both loops are scalar kernels for one
vehicle: they run at the physics rate (1 kHz) inside `plant.autopilot.core`'s fused control
period; the public functions here wrap them. The quaternion products are those of
`plant.frames.quat_multiply` written out.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numba import njit

__all__ = ["AttitudeLoopGains", "BandwidthCapped", "RateLoopState", "attitude_rate_setpoint", "rate_loop_step"]

Vector3 = tuple[float, float, float]

_RATE_LOOP_DAMPING = 0.7  # ζ of the rate loop's pole pair in `AttitudeLoopGains.with_bandwidth`


class BandwidthCapped(UserWarning):
    """`AttitudeLoopGains.with_bandwidth` placed the loop lower than asked: at the motors' 1/τ_m."""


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

    def with_bandwidth(self, bandwidth: float, motor_time_constant: float) -> AttitudeLoopGains:
        """These gains with the roll/pitch attitude loop placed at `bandwidth` [rad/s] on a vehicle
        whose motors lag by `motor_time_constant` τ_m [s] (first order); yaw untouched.

        Pole placement on the roll (pitch) axis with the motor in the loop: the angle θ under
        attitude P k_a → rate PID (k_p, k_i, D on the measured rate k_d) → motor 1/(τ_m s + 1) →
        1/s² has, without the slow integral, the characteristic polynomial
        τ_m s³ + (1 + k_d) s² + k_p s + k_p k_a. It is matched to
        τ_m (s + bandwidth)(s² + 2ζ ω_r s + ω_r²): the attitude response a real pole at
        `bandwidth`, the rate loop a pair at ω_r ≥ 3·bandwidth, damping ζ = 0.7. The s² term
        fixes the sum of the poles at (1 + k_d)/τ_m: on slow motors the rate D supplies the
        damping the lag takes away (PX4's MC_ROLLRATE_D does this on real airframes); on fast
        ones, where the sum already exceeds 3·bandwidth with this D, the rate pair is placed
        faster instead. rate I = 0.8·k_p, the default's ratio (a zero near 0.8 rad/s). The
        closed loop's −3 dB bandwidth is then 0.99·`bandwidth` (1/t₆₃ of a step 0.66·`bandwidth`:
        the rate pair's delay).

        A bandwidth above the motors' own, 1/τ_m, is placed at 1/τ_m with a `BandwidthCapped`
        warning: the design holds in the linear model, but the rate loop's gain (∝ τ_m ω_r²)
        then asks for more torque than the rotors give — sih-1kg (τ_m 50 ms) at 30 rad/s
        saturated its rotors 15 % of a windy circle and NNFOBC tracked it 4.4× worse than at 20.
        """
        if not (math.isfinite(bandwidth) and bandwidth > 0.0):
            raise ValueError(f"attitude bandwidth must be a positive number of rad/s, got {bandwidth!r}")
        if not (math.isfinite(motor_time_constant) and motor_time_constant > 0.0):
            raise ValueError(f"motor time constant must be a positive number of seconds, got {motor_time_constant!r}")
        tau, damping = motor_time_constant, _RATE_LOOP_DAMPING
        if bandwidth > 1.0 / tau:
            warnings.warn(
                BandwidthCapped(
                    f"attitude bandwidth {bandwidth:g} rad/s is above the motors' 1/tau_m = {1.0 / tau:g} rad/s "
                    f"(tau_m {tau:g} s): placed at {1.0 / tau:g} rad/s"
                ),
                stacklevel=2,
            )
            bandwidth = 1.0 / tau
        rate_pair = max(3.0 * bandwidth, ((1.0 + self.rate_d[0]) / tau - bandwidth) / (2.0 * damping))
        rate_d = tau * (bandwidth + 2.0 * damping * rate_pair) - 1.0
        rate_p = tau * (2.0 * damping * rate_pair * bandwidth + rate_pair**2)
        attitude_p = tau * bandwidth * rate_pair**2 / rate_p
        return replace(
            self,
            attitude_p=(attitude_p, attitude_p, self.attitude_p[2]),
            rate_p=(rate_p, rate_p, self.rate_p[2]),
            rate_i=(0.8 * rate_p, 0.8 * rate_p, self.rate_i[2]),
            rate_d=(rate_d, rate_d, self.rate_d[2]),
        )

    @cached_property  # read every physics step; the gains are frozen
    def yaw_weight(self) -> float:
        """How much of the yaw error the attitude loop corrects relative to tilt (PX4)."""
        return min(max(self.attitude_p[2] / self.attitude_p[0], 0.0), 1.0) if self.attitude_p[0] > 0 else 1.0


@dataclass(frozen=True)
class RateLoopState:
    """The rate PID's memory: its integral [rad/s²] and the last measured body rates [rad/s]."""

    integral: Vector3 = (0.0, 0.0, 0.0)
    previous_rates: Vector3 | None = None


def gain_vector(gains: AttitudeLoopGains) -> np.ndarray:
    """The gains as the kernels take them: P, rate max, rate P, I, D, integrator limit (3 each),
    then the yaw weight."""
    return np.array(
        [
            *gains.attitude_p,
            *gains.rate_max,
            *gains.rate_p,
            *gains.rate_i,
            *gains.rate_d,
            *gains.integrator_limit,
            gains.yaw_weight,
        ],
        dtype=float,
    )


# The kernels below run at the physics rate inside the autopilot core's fused period; their
# operations keep the order of the scalar maths they replaced (no fastmath).


@njit(cache=True)
def clip_symmetric(value: float, bound: float) -> float:
    low = -bound if -bound > value else value  # Python's max/min
    return bound if bound < low else low


@njit(cache=True)
def _multiply(
    aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float
) -> tuple[float, float, float, float]:
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True)
def _unit(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    sign = 1.0 if w >= 0.0 else -1.0  # canonical: w ≥ 0, the shorter way round
    return (sign * w / norm, sign * x / norm, sign * y / norm, sign * z / norm)


@njit(cache=True)
def _thrust_axis(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Third column of R(q): the body z axis in the world (as `plant.frames.quat_to_rotation`)."""
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


@njit(cache=True)
def rate_setpoint_kernel(
    q: np.ndarray, q_desired: np.ndarray, ff: np.ndarray, gains: np.ndarray, out: np.ndarray
) -> None:
    """`attitude_rate_setpoint` into `out` (3,); `gains` is a `gain_vector`."""
    qw, qx, qy, qz = _unit(q[0], q[1], q[2], q[3])
    dw, dx, dy, dz = _unit(q_desired[0], q_desired[1], q_desired[2], q_desired[3])
    ex, ey, ez = _thrust_axis(qw, qx, qy, qz)
    tx, ty, tz = _thrust_axis(dw, dx, dy, dz)
    dot = ex * tx + ey * ty + ez * tz
    if dot < -1.0 + 1e-6:
        # Thrust axes opposite: "tilt only" is undefined, chase the full attitude.
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        # Shortest arc from z_B to z_B,d in the world frame, applied on top of q.
        aw, ax, ay, az = _unit(1.0 + dot, ey * tz - ez * ty, ez * tx - ex * tz, ex * ty - ey * tx)
        rw, rx, ry, rz = _multiply(aw, ax, ay, az, qw, qx, qy, qz)
    yw, yx, yy, yz = _multiply(rw, -rx, -ry, -rz, dw, dx, dy, dz)
    yw, yx, yy, yz = _unit(yw, yx, yy, yz)
    weight = gains[18]
    w = -1.0 if -1.0 > yw else yw
    w = 1.0 if 1.0 < w else w
    z = -1.0 if -1.0 > yz else yz
    z = 1.0 if 1.0 < z else z
    gw, gx, gy, gz = _multiply(
        rw, rx, ry, rz, math.cos(weight * math.acos(w)), 0.0, 0.0, math.sin(weight * math.asin(z))
    )
    ew, ex, ey, ez = _multiply(qw, -qx, -qy, -qz, gw, gx, gy, gz)
    ew, ex, ey, ez = _unit(ew, ex, ey, ez)
    out[0] = clip_symmetric(2.0 * ex * gains[0] + ff[0], gains[3])
    out[1] = clip_symmetric(2.0 * ey * gains[1] + ff[1], gains[4])
    out[2] = clip_symmetric(2.0 * ez * gains[2] + ff[2], gains[5])


@njit(cache=True)
def rate_loop_kernel(
    memory: np.ndarray,
    rates: np.ndarray,
    rate_setpoint: np.ndarray,
    inertia: np.ndarray,
    gains: np.ndarray,
    dt: float,
    torque: np.ndarray,
) -> None:
    """`rate_loop_step` on `memory` (7,) in place — integral (3), last rates (3), whether there
    are last rates (0/1) — with the torque into `torque` (3,)."""
    have_previous = memory[6] != 0.0
    for axis in range(3):
        rate = rates[axis]
        previous = memory[3 + axis] if have_previous else rate
        error = rate_setpoint[axis] - rate
        accumulated = clip_symmetric(memory[axis] + gains[9 + axis] * error * dt, gains[15 + axis])
        derivative = (rate - previous) / dt
        acceleration = gains[6 + axis] * error + accumulated - gains[12 + axis] * derivative
        memory[axis] = accumulated
        memory[3 + axis] = rate
        torque[axis] = inertia[axis] * acceleration
    memory[6] = 1.0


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
    out = np.empty(3)
    rate_setpoint_kernel(
        np.asarray(q_nwu_flu, dtype=float),
        np.asarray(q_desired_nwu_flu, dtype=float),
        np.asarray(body_rates_ff, dtype=float),
        gain_vector(gains),
        out,
    )
    a, b, c = out.tolist()
    return (a, b, c)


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
    memory = np.array(
        [*state.integral, *(state.previous_rates or (0.0, 0.0, 0.0)), 0.0 if state.previous_rates is None else 1.0],
        dtype=float,
    )
    torque = np.empty(3)
    rate_loop_kernel(
        memory,
        np.asarray(body_rates, dtype=float),
        np.asarray(rate_setpoint, dtype=float),
        np.asarray(inertia, dtype=float),
        gain_vector(gains),
        float(dt),
        torque,
    )
    i0, i1, i2, r0, r1, r2, _ = memory.tolist()
    t0, t1, t2 = torque.tolist()
    return RateLoopState(integral=(i0, i1, i2), previous_rates=(r0, r1, r2)), (t0, t1, t2)
