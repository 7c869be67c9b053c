"""PID — the conventional baseline, PX4's multicopter cascade per subsystem.

The same structure for every subsystem i, outer loop on x1, inner loop on x2:

    r   = clip(k_outer e1 + ẏ_d, ±inner_limit)               setpoint of x2 (velocity / rate)
    ε   = r − x2
    a_d = clip(k_p ε + I − k_d ẋ2_f + ÿ_d, ±output_limit)     desired ẋ2 (acceleration; or
                                                              within the caller's u_lower, u_upper)
    İ   = k_i ε, |I| ≤ integral_limit, frozen while a_d is clipped in the direction of ε
    U   = (a_d − F)/G                                         with the nominal F, G

For x, y, z this is PX4's position P (MPC_XY_P, MPC_Z_P) → velocity PID (MPC_*_VEL_{P,I,D}_ACC,
outputs in m/s²) with the reference velocity and acceleration fed forward; for φ, θ, ψ the
attitude P (MC_*_P) → body-rate PID (MC_*RATE_{P,I,D}, MC_R*_INT_LIM). The D term acts on the
measurement, as PX4's does (−k_d times the rate of x2, here a first-order low-passed backward
difference with cutoff ``d_cutoff_hz``, MC_DTERM_CUTOFF). PX4's rate gains are in normalised
torque per rad/s; ours are in rad/s² per rad/s, i.e. PX4's times τ_max/I of this vehicle, so
the same numbers mean the same loop on any airframe.

Attitude error: this is the Euler-angle (per-axis) form. PX4 uses the quaternion error; a
cascade that wants it passes, for the three attitude subsystems, x1 = 0 and
y_d = 2 sgn(q_e,w) q_e,xyz with q_e = q⁻¹ ⊗ q_d (the body-frame attitude error), x2 = the body
rates, and ẏ_d, ÿ_d in the body frame; the law is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control.kernel_arrays import flats, gain_layout, gain_stack, gains_for, input_bounds, input_flats, output
from fcservice.control.laws import AxisGains, gain_array
from fcservice.control.subsystems import SubsystemInputs
from fcservice.control.types import LawDiagnostics, _readable_repr, trusted_record
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Gains", "State", "PidDiagnostics", "initial_state", "step", "px4_rate_scale", "torque_limit"]


def px4_rate_scale(vehicle: NominalVehicle) -> np.ndarray:
    """τ_max/I [rad/s²] per attitude axis: PX4's normalised-torque gains times this are ours."""
    scale: np.ndarray = vehicle.torque_max / vehicle.inertia
    return scale


#: The per-subsystem gains the kernels read, by name (``kernel_arrays.gain_layout``): the one list.
_GAINS = gain_layout("k_outer", "inner_limit", "k_p", "k_i", "k_d", "integral_limit", "output_limit", "d_time_constant")


@dataclass(frozen=True, eq=False, repr=False)
class Gains(AxisGains):
    """Per-subsystem arrays (n,) in AXES order.

    k_outer [1/s] (position / attitude P), inner_limit (max |velocity| [m/s] or |rate| [rad/s]
    setpoint), k_p [1/s], k_i [1/s²], k_d [1] (inner PID, outputs in m/s² or rad/s²),
    integral_limit, output_limit (max |I| and |a_d|, m/s² or rad/s²), d_cutoff_hz (D-term
    low-pass).
    """

    k_outer: np.ndarray
    inner_limit: np.ndarray
    k_p: np.ndarray
    k_i: np.ndarray
    k_d: np.ndarray
    integral_limit: np.ndarray
    output_limit: np.ndarray
    d_cutoff_hz: np.ndarray

    def __post_init__(self) -> None:
        for name in ("k_outer", "inner_limit", "k_p", "integral_limit", "output_limit", "d_cutoff_hz"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name)))
        for name in ("k_i", "k_d"):
            object.__setattr__(self, name, gain_array(name, getattr(self, name), positive=False))

    @cached_property
    def d_time_constant(self) -> np.ndarray:
        """1/(2π f_c) [s] of the D-term low-pass (derived once per gains: the fields are frozen)."""
        return 1.0 / (2.0 * np.pi * self.d_cutoff_hz)

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """The kernel's gain stack (``kernel_arrays.gain_stack`` in ``_GAINS``'s layout), built once per gains."""
        return gain_stack(
            _GAINS,
            k_outer=self.k_outer,
            inner_limit=self.inner_limit,
            k_p=self.k_p,
            k_i=self.k_i,
            k_d=self.k_d,
            integral_limit=self.integral_limit,
            output_limit=self.output_limit,
            d_time_constant=self.d_time_constant,
        )

    @classmethod
    def thesis(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """The thesis has no PID: this is PX4's defaults, scaled to `vehicle` as PX4 scales
        them (its rate gains are in normalised torque: ours are times `vehicle`'s τ_max/I, which
        is what PX4 with default parameters would command on that airframe).

        x, y: MPC_XY_P 0.95, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2, MPC_XY_VEL_MAX 12 m/s;
        z: MPC_Z_P 1, MPC_Z_VEL_P/I/D_ACC 4/2/0, MPC_Z_VEL_MAX_UP 3 m/s;
        φ, θ: MC_ROLL_P 6.5, MC_ROLLRATE_P/I/D 0.15/0.2/0.003, MC_RR_INT_LIM 0.3,
        MC_ROLLRATE_MAX 220°/s; ψ: MC_YAW_P 2.8, MC_YAWRATE_P/I/D 0.2/0.1/0, MC_YR_INT_LIM 0.3,
        MC_YAWRATE_MAX 200°/s; the rate gains and limits times τ_max/I (``px4_rate_scale``).
        Acceleration limits: g tan(35°) on x, y (the tilt limit), 6 m/s² on z (MPC_THR_MIN 0.12
        of this vehicle's thrust), τ_max/I on φ, θ, ψ; the position integrators at the same
        limits. D-term cutoff 30 Hz.
        """
        return cls._scaled(
            k_outer=[0.95, 0.95, 1.0, 6.5, 6.5, 2.8],
            inner_limit=[12.0, 12.0, 3.0, np.radians(220.0), np.radians(220.0), np.radians(200.0)],
            k_p=[1.8, 1.8, 4.0, 0.15, 0.15, 0.2],
            k_i=[0.4, 0.4, 2.0, 0.2, 0.2, 0.1],
            k_d=[0.2, 0.2, 0.0, 0.003, 0.003, 0.0],
            attitude_integral_limit=0.3,
            vehicle=vehicle,
            rate_vehicle=vehicle,
        )

    @classmethod
    def tuned(cls, vehicle: NominalVehicle | None = None) -> Gains:
        """Ours, for this plant at 250 Hz: PX4's structure with the rate loop raised to the
        bandwidth this small airframe affords (the numbers: ``docs/tuning.md``, PID). On any
        `vehicle` the rate gains are these times the thesis vehicle's τ_max/I, so the loops keep
        their bandwidths [1/s]; the limits (acceleration, integrators) are `vehicle`'s."""
        return cls._scaled(
            k_outer=[1.2, 1.2, 1.5, 8.0, 8.0, 3.5],
            inner_limit=[12.0, 12.0, 3.0, np.radians(220.0), np.radians(220.0), np.radians(200.0)],
            k_p=[2.5, 2.5, 5.0, 0.2, 0.2, 0.35],
            k_i=[0.6, 0.6, 2.0, 0.3, 0.3, 0.2],
            k_d=[0.1, 0.1, 0.0, 0.003, 0.003, 0.0],
            attitude_integral_limit=0.3,
            vehicle=vehicle,
            rate_vehicle=None,
        )

    @classmethod
    def _scaled(
        cls,
        k_outer: list[float],
        inner_limit: list[float],
        k_p: list[float],
        k_i: list[float],
        k_d: list[float],
        attitude_integral_limit: float,
        vehicle: NominalVehicle | None,
        rate_vehicle: NominalVehicle | None,
    ) -> Gains:
        """Gains from PX4-unit values: position ones as they are (m/s² already), attitude rate
        ones times τ_max/I of `rate_vehicle`; the limits from `vehicle`'s tilt and τ_max/I (None:
        the thesis vehicle)."""
        vehicle = vehicle if vehicle is not None else NominalVehicle()
        rate_vehicle = rate_vehicle if rate_vehicle is not None else NominalVehicle()
        scale = np.concatenate([np.ones(3), px4_rate_scale(rate_vehicle)])
        position_accel = np.array([vehicle.gravity * np.tan(vehicle.tilt_max)] * 2 + [6.0])
        output_limit = np.concatenate([position_accel, px4_rate_scale(vehicle)])
        integral_limit = np.concatenate([position_accel, attitude_integral_limit * px4_rate_scale(vehicle)])
        return cls(
            k_outer=np.array(k_outer),
            inner_limit=np.array(inner_limit),
            k_p=np.asarray(k_p) * scale,
            k_i=np.asarray(k_i) * scale,
            k_d=np.asarray(k_d) * scale,
            integral_limit=integral_limit,
            output_limit=output_limit,
            d_cutoff_hz=np.array(30.0),
        )


@dataclass(frozen=True, eq=False, repr=False)
class State:
    """integral I (…, n) [m/s² or rad/s²], previous_x2 (…, n), x2_rate (…, n): the filtered ẋ2."""

    integral: np.ndarray
    previous_x2: np.ndarray
    x2_rate: np.ndarray

    __repr__ = _readable_repr


@dataclass(frozen=True, eq=False, repr=False)
class PidDiagnostics(LawDiagnostics):
    """LawDiagnostics plus integral (…, n), inner_clipped and output_clipped (…, n, bool)."""

    integral: np.ndarray
    inner_clipped: np.ndarray
    output_clipped: np.ndarray

    __repr__ = _readable_repr


def torque_limit(gains: Gains, vehicle: NominalVehicle) -> np.ndarray | None:
    """The body-torque box [N m] the φ, θ, ψ output limits stand for, I·output_limit (the
    cascade enforces it on the torque, where the Euler-angle acceleration limit would bind the
    wrong axes at large angles; see ``fcservice.control.torque``)."""
    limit = np.asarray(gains.output_limit, dtype=float) * vehicle.inertia
    return np.minimum(limit, vehicle.torque_max) if np.any(np.isfinite(limit)) else None


def _inner_error(gains: Gains, inputs: SubsystemInputs) -> np.ndarray:
    """ε = r − x2 for the start (``_step_kernel`` has it per element)."""
    setpoint = np.clip(gains.k_outer * inputs.e1 + inputs.yd_dot, -gains.inner_limit, gains.inner_limit)
    error: np.ndarray = setpoint - inputs.x2
    return error


def initial_state(gains: Gains, inputs: SubsystemInputs, previous_u: np.ndarray) -> State:
    """Bumpless start: the integrator takes the part of a = F + G u_prev that P and the
    feed-forward do not give (within its limit); the D filter starts at rest on x2."""
    previous_u = np.broadcast_to(np.asarray(previous_u, dtype=float), inputs.shape)
    error = _inner_error(gains, inputs)
    held = inputs.f_nominal + inputs.g_nominal * previous_u
    integral = np.clip(held - gains.k_p * error - inputs.yd_ddot, -gains.integral_limit, gains.integral_limit)
    return State(integral=integral, previous_x2=inputs.x2.copy(), x2_rate=np.zeros(inputs.shape))


@njit(cache=True, inline="always")
def filtered_rate(rate: float, x2: float, previous_x2: float, time_constant: float, dt: float) -> float:
    """ẋ2_f: the backward difference of x2 through a first-order low-pass of time constant T
    (the D term's input, on the measurement as PX4's)."""
    return rate + dt / (dt + time_constant) * ((x2 - previous_x2) / dt - rate)


@njit(cache=True, inline="always")
def integrated(integral: float, k_i: float, error: float, saturated: bool, limit: float, dt: float) -> float:
    """I + k_i ε dt, held while the output is saturated in the direction of ε (anti-windup),
    within ±limit."""
    if not saturated:
        integral = integral + k_i * error * dt
    return min(max(integral, -limit), limit)


@njit(cache=True)
def _step_kernel(
    gains: np.ndarray,
    x1: np.ndarray,
    x2: np.ndarray,
    yd: np.ndarray,
    yd_dot: np.ndarray,
    yd_ddot: np.ndarray,
    f: np.ndarray,
    g: np.ndarray,
    bounds_on_u: bool,
    u_lower: np.ndarray,
    u_upper: np.ndarray,
    integral: np.ndarray,
    previous_x2: np.ndarray,
    x2_rate: np.ndarray,
    dt: float,
    out: np.ndarray,
    flags: np.ndarray,
) -> None:
    """The bounds (size,) are on U when `bounds_on_u` (the caller's), else a_d is within
    ±output_limit. Writes out (4, size): I, x2, ẋ2_f, U; and flags (2, size) bool:
    inner_clipped, output_clipped."""
    for k in range(x1.shape[0]):
        p = gains[k % gains.shape[0]]
        raw_setpoint = p[_GAINS.k_outer] * (yd[k] - x1[k]) + yd_dot[k]
        setpoint = min(max(raw_setpoint, -p[_GAINS.inner_limit]), p[_GAINS.inner_limit])  # r
        error = setpoint - x2[k]  # ε
        rate = filtered_rate(x2_rate[k], x2[k], previous_x2[k], p[_GAINS.d_time_constant], dt)
        raw = p[_GAINS.k_p] * error + integral[k] - p[_GAINS.k_d] * rate + yd_ddot[k]
        if bounds_on_u:  # the caller's bounds on U (G > 0) replace ±output_limit
            lower, upper = f[k] + g[k] * u_lower[k], f[k] + g[k] * u_upper[k]
        else:
            lower, upper = -p[_GAINS.output_limit], p[_GAINS.output_limit]
        accel = min(max(raw, lower), upper)  # a_d
        output_clipped = accel != raw
        saturated = output_clipped and np.sign(error) == np.sign(raw - accel)
        out[0, k] = integrated(integral[k], p[_GAINS.k_i], error, saturated, p[_GAINS.integral_limit], dt)
        out[1, k] = x2[k]
        out[2, k] = rate
        out[3, k] = (accel - f[k]) / g[k]
        flags[0, k] = setpoint != raw_setpoint
        flags[1, k] = output_clipped


def step(gains: Gains, state: State, inputs: SubsystemInputs, dt: float) -> tuple[State, np.ndarray, PidDiagnostics]:
    """One sample of the cascade; see the module doc for the equations (one kernel call)."""
    shape = inputs.shape
    bounds_on_u, lower, upper = input_bounds(inputs)
    integral, previous_x2, x2_rate = flats(shape, state.integral, state.previous_x2, state.x2_rate)
    out, out_flat = output(4, shape)
    flags = np.empty((2,) + shape, dtype=bool)
    _step_kernel(
        gains_for(gains.kernel_gains, shape),
        *input_flats(inputs),
        bounds_on_u,
        lower,
        upper,
        integral,
        previous_x2,
        x2_rate,
        float(dt),
        out_flat,
        flags if len(shape) == 1 else flags.reshape(2, -1),
    )
    integral, previous_x2, x2_rate, u = out
    inner_clipped, output_clipped = flags
    new_state = trusted_record(State, integral=integral, previous_x2=previous_x2, x2_rate=x2_rate)
    diagnostics = trusted_record(
        PidDiagnostics,
        adaptive_norm=np.zeros(shape),
        integral=integral,
        inner_clipped=inner_clipped,
        output_clipped=output_clipped,
    )
    return new_state, u, diagnostics
