"""The cascade and the public API of the controller library: `FlightController`.

One control step (``controllers.md``, ``model.md`` II.28–II.29):

    x, y, z laws → U_x, U_y, U_z → II.29 → φ_d, θ_d (+ ψ_d) → command filter (φ_d, θ_d and their
    first two derivatives) → either an attitude target (quaternion, body-rate feed-forward,
    thrust U_z) — ``output="attitude"`` — or the φ, θ, ψ laws → torques [l U_φ, l U_θ, U_ψ] —
    ``output="torque"``.

On the attitude-only test rig (chapter III) the `Reference` carries the attitude and only the
three attitude laws run (torque output, thrust held at the nominal weight).

The numeric core is the pure `cascade_step(config, state, t, vehicle_state, reference)`;
`FlightController` is the thin stateful shell around it. Switching law in flight is bumpless:
the new law's state is built from the current signals and the previous command
(``initial_state(gains, inputs, previous_u)``: its operators start on the current signal, the
networks from the previous command), and for ``transfer_time`` the old law keeps running beside
it while the command cross-fades from the old law's output to the new one's (smoothstep weight).
A decaying offset alone would not do: several laws have a fast transient of their own in their
first steps after a start (FOBC's D^q ė1 onset, a sliding-mode law reaching its surface), which the fade
hides while it settles. Thrust, attitude and torque therefore continue without a jump.

Speed: the numbers between the laws are numba kernels over the runs (any leading batch axes,
flattened inside), built from the per-vehicle row functions of ``plant.frames``, `subsystems`,
`attitude`, `command_filter` and `torque` — the same ones their public vectorised functions
run: `_measured_kernel` (Euler angles and rates, nominal F and G) before the position laws,
`_attitude_command_kernel` (thrust clip, II.29, command filter, yaw wrap, torque map or
attitude target) between the groups, `_torque_kernel` and `_commands_kernel` after them.
They write into arrays allocated here (returning arrays from a kernel costs more than making
them). Call `warm_up` at start so the first real tick does not compile or load them.

Sample time: every step integrates over the actual interval since the previous state, from the
timestamps ``t`` it is given (`step_interval`), not over the nominal 1/rate_hz: the laws'
integrators and adaptation, FOBC's and NNFOBC's Oustaloup sections (re-discretised at that
interval, ``fractional.FractionalOperator.at``) and the command filter (its exact
discretisation at that interval, `CascadeConfig.attitude_filter_at`). So a state stream slower
than the nominal rate, or jittery, is still controlled as designed; the controller reports the
achieved rate (`FlightController.achieved_rate_hz`, `FlightController.rate_below_nominal`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numba import njit

from fcservice.control import command_filter
from fcservice.control.attitude import attitude_row, clip_thrust_scalar
from fcservice.control.command_filter import CommandFilterState, element_coefficients, step_element
from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_module, preset_gains
from fcservice.control.subsystems import ATTITUDE, AXES, POSITION, SubsystemInputs, model_parameters, nominal_row
from fcservice.control.torque import feasible_row, rotor_parameters, solve3, torque_map_row
from fcservice.control.types import (
    Command,
    ControlInputError,
    Diagnostics,
    Reference,
    VehicleState,
    trusted_record,
)
from fcservice.control.vehicle import NominalVehicle
from plant.frames import (
    body_rates_to_euler_rates_row,
    euler_rates_to_body_rates_row,
    euler_to_quat_row,
    quat_to_euler_row,
    wrap_angle_scalar,
)

__all__ = [
    "OUTPUTS",
    "CascadeConfig",
    "CascadeState",
    "ControllerConfigError",
    "FlightController",
    "ThesisVehicleAssumed",
    "Transfer",
    "cascade_step",
    "initial_cascade_state",
    "step_interval",
    "switched",
    "transfer_weight",
    "warm_up",
    "INTERVAL_BOUNDS",
    "INTERVAL_RESOLUTION",
    "RATE_AVERAGING",
    "RATE_MARGIN",
]

#: Output modes in ``FC_OUTPUT`` order.
OUTPUTS: tuple[str, ...] = ("attitude", "torque")

#: The interval a step integrates over, as multiples of the nominal period: the time since the
#: previous state within these bounds. Below 0.2: two states in a burst (a receive queue drained at
#: once) would make a backward difference (PID's D term) 5 times noisier than designed and carry
#: no new information. Above 5: samples were lost; one forward-Euler step over the whole gap
#: would apply the present error for that long, and the laws' discrete margins (AFNN-DBC's
#: G dt k < 2, the adaptation rates) were sized for the nominal step (5 times it keeps them for
#: the tuned presets). The first step, without a previous state, takes the nominal period.
INTERVAL_BOUNDS: tuple[float, float] = (0.2, 5.0)
#: Intervals are rounded to this fraction of the nominal period, so a constant rate is exactly
#: the nominal (timestamps differ from k/rate by rounding) and a stream's few repeating intervals
#: (µs clocks, 125 Hz against 250) reuse the coefficients computed for them; 1 % of a period is
#: below any effect on the integrators.
INTERVAL_RESOLUTION = 0.01
#: The achieved rate is the inverse of an exponential mean of the intervals over about this many.
RATE_AVERAGING = 50
#: `FlightController.rate_below_nominal` once the achieved rate is below this share of the
#: nominal (after `RATE_AVERAGING` intervals): jitter alone does not raise it.
RATE_MARGIN = 0.9


class ControllerConfigError(ValueError):
    """A FlightController option that does not make sense (output mode, rate, time constant)."""


@dataclass(frozen=True, eq=False)
class CascadeConfig:
    """Everything fixed between two switches.

    law, preset: names (``laws.LAWS``, ``laws.PRESETS``; preset is ``"custom"`` when gains were
    given). gains: the law's ``Gains`` over the six AXES. output: ``"attitude"`` or
    ``"torque"``. dt [s]: the nominal control period (each step integrates over the actual
    interval, `step_interval`). vehicle: what the laws may assume.
    attitude_filter: the command filter giving φ_d, θ_d their derivatives.
    transfer_time [s]: how long the command takes to cross-fade from the old law to the new one
    after a switch.
    tilt_compensation_floor: lower bound on cos φ cos θ in the nominal G_z = cos φ cos θ / m,
    so the z laws never divide by ~0 when the vehicle is tilted far (PX4 limits its tilt
    compensation the same way).
    """

    law: str
    preset: str
    gains: Any
    output: str
    dt: float
    vehicle: NominalVehicle
    attitude_filter: command_filter.CommandFilter
    transfer_time: float = 0.5
    tilt_compensation_floor: float = 0.5
    module: Any = field(init=False, repr=False)
    position_gains: Any = field(init=False, repr=False)
    attitude_gains: Any = field(init=False, repr=False)
    torque_limit: np.ndarray = field(init=False, repr=False)
    limits_torque: bool = field(init=False, repr=False)
    # the vehicle's numbers the kernels read, in arrays, made once
    model: np.ndarray = field(init=False, repr=False)  # subsystems.model_parameters
    rotors: np.ndarray = field(init=False, repr=False)  # torque.rotor_parameters
    inertia: np.ndarray = field(init=False, repr=False)
    limits: np.ndarray = field(init=False, repr=False)  # [thrust_min, thrust_max, sin(tilt_max)]
    # the command filter's kernel rows for (φ_d, θ_d) of any batch (None: they depend on it)
    filter_rows: np.ndarray | None = field(init=False, repr=False)
    # (−∞, +∞) bounds per batch shape: a torque-limited law's first step each tick (`_run_law`)
    _no_bounds: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = field(
        init=False, repr=False, default_factory=dict)
    # the command filter at the intervals other than dt that occurred (`attitude_filter_at`)
    _filters: dict[float, tuple[command_filter.CommandFilter, np.ndarray | None]] = field(
        init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        # The law module and the gains of each subsystem group, resolved once, not per step.
        object.__setattr__(self, "module", law_module(self.law))
        selected = (None, None) if self.gains is None else (self.gains.select(POSITION), self.gains.select(ATTITUDE))
        object.__setattr__(self, "position_gains", selected[0])
        object.__setattr__(self, "attitude_gains", selected[1])
        # A law whose φ, θ, ψ command is limited (its module's `torque_limit`: SOSMC's and
        # AFCN-CSOSMC's u_max, PID's output limit) means a body-torque box; the cascade enforces
        # it on the torque and tells the law's anti-windup the U that torque delivers (`_run_law`).
        box_of = getattr(self.module, "torque_limit", None)
        box = box_of(selected[1], self.vehicle) if box_of is not None and selected[1] is not None else None
        limit = self.vehicle.torque_max if box is None else box
        object.__setattr__(self, "torque_limit", np.array(np.broadcast_to(limit, (3,)), dtype=float))
        object.__setattr__(self, "limits_torque", box is not None)
        vehicle = self.vehicle
        object.__setattr__(self, "model", model_parameters(vehicle))
        object.__setattr__(self, "rotors", rotor_parameters(vehicle))
        object.__setattr__(self, "inertia", vehicle.inertia)
        object.__setattr__(self, "limits", np.array([vehicle.thrust_min, vehicle.thrust_max,
                                                     math.sin(vehicle.tilt_max)]))
        trailing = self.attitude_filter.kernel_coefficients.shape[:-1] in ((), (1,), (2,))
        object.__setattr__(self, "filter_rows", element_coefficients(self.attitude_filter, (2,)) if trailing else None)

    def attitude_filter_at(self, dt: float) -> tuple[command_filter.CommandFilter, np.ndarray | None]:
        """The command filter discretised (exactly) at the interval dt, and its kernel rows for
        (φ_d, θ_d) of any batch (None: they depend on it): itself at the nominal period; the
        others made on first use (a stream has few distinct intervals, `INTERVAL_RESOLUTION`)."""
        if dt == self.dt:
            return self.attitude_filter, self.filter_rows
        found = self._filters.get(dt)
        if found is None:
            if len(self._filters) >= 64:
                self._filters.clear()
            discretised = replace(self.attitude_filter, dt=dt)
            rows = element_coefficients(discretised, (2,)) if self.filter_rows is not None else None
            found = self._filters[dt] = (discretised, rows)
        return found

    def no_bounds(self, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """U bounds (−∞, +∞) shaped `shape`, made once per shape (the laws only read them)."""
        bounds = self._no_bounds.get(shape)
        if bounds is None:
            bounds = self._no_bounds[shape] = (np.full(shape, -np.inf), np.full(shape, np.inf))
        return bounds


@dataclass(frozen=True, eq=False)
class Transfer:
    """A bumpless transfer in progress: the old law keeps running beside the new one and the
    command cross-fades from it to the new law over ``CascadeConfig.transfer_time``.

    config: the old law's configuration; position_law / attitude_law: its states (None for a
    group that was not running). t_start: when the fade began (None until the first step
    after the switch).
    """

    config: CascadeConfig
    position_law: Any
    attitude_law: Any
    t_start: float | None = None


@dataclass(frozen=True, eq=False)
class CascadeState:
    """The cascade's memory between steps (``None`` before the first step of each part).

    t: time of the last step [s]. batch_shape: fixed by the first step. position_law /
    attitude_law: the active law's State for (x, y, z) and (φ, θ, ψ), None until that group
    first runs (or right after a switch: the new law's state is then built at the next step
    from the signals and the previous command). attitude_filter: the command filter's state
    for (φ_d, θ_d). u: the last six U commanded (before limits), AXES order. transfer: the
    cross-fade after a switch, None when none is in progress. t_before: the time of the step
    before the last (an immediate switch retakes the last step from there). mean_interval [s]:
    the exponential mean of the intervals between states (None before the second state), over
    `intervals` of them.
    """

    t: float | None = None
    batch_shape: tuple[int, ...] | None = None
    position_law: Any = None
    attitude_law: Any = None
    attitude_filter: Any = None
    u: np.ndarray | None = None
    transfer: Transfer | None = None
    t_before: float | None = None
    mean_interval: float | None = None
    intervals: int = 0


def initial_cascade_state() -> CascadeState:
    """The state before the first step."""
    return CascadeState()


def switched(config: CascadeConfig, state: CascadeState, immediate: bool = False,
             previous_u: np.ndarray | None = None) -> CascadeState:
    """The state right after a switch away from ``config`` (the law in command until now):
    the old law moves into a `Transfer`, the new one starts at the next step.

    ``immediate``: a take-over from a law that is not to be trusted any more — no transfer,
    the new law starts from ``previous_u`` (six U, AXES order; None: the command the
    reference's acceleration asks for, hover at rest) and the command filter starts again on
    the measured attitude; the last step may be taken again at its own time (its t is
    forgotten: the step before it is the previous one)."""
    if immediate:
        u = None if previous_u is None else np.array(previous_u, dtype=float)
        return replace(state, position_law=None, attitude_law=None, attitude_filter=None, u=u, transfer=None,
                       t=state.t_before, t_before=None)
    if state.u is None:
        return replace(state, position_law=None, attitude_law=None, transfer=None)
    old = Transfer(config, state.position_law, state.attitude_law)
    return replace(state, position_law=None, attitude_law=None, transfer=old)


def transfer_weight(elapsed: float, transfer_time: float) -> float:
    """The new law's share of the command, elapsed [s] after the switch: the smoothstep
    3x² − 2x³ of x = elapsed/transfer_time, so the command and its rate are continuous."""
    x = min(max(elapsed / transfer_time, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def step_interval(nominal: float, t_previous: float | None, t: float) -> float:
    """The interval [s] a step at t integrates over: t − t_previous rounded to
    `INTERVAL_RESOLUTION` of the nominal period and bounded to `INTERVAL_BOUNDS` of it; the
    nominal for the first step. t must be later than t_previous (`ControlInputError`)."""
    if t_previous is None:
        return nominal
    if not t > t_previous:
        how = "the same time twice" if t == t_previous else "time went backwards"
        raise ControlInputError(f"state time must increase: t = {t!r} s after {t_previous!r} s ({how})")
    low, high = INTERVAL_BOUNDS
    periods = min(max(round((t - t_previous) / nominal / INTERVAL_RESOLUTION) * INTERVAL_RESOLUTION, low), high)
    return nominal if periods == 1.0 else nominal * periods


def _batch(vectors: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`vectors` broadcast to `shape` (itself when it has that shape already: the common case)."""
    return vectors if vectors.shape == shape else np.broadcast_to(vectors, shape)


def _rows(a: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """`a` (..., k) C-contiguous over the batch `lead` (itself in the common case; a copy when
    it has to be broadcast). The kernels take any batch axes and flatten them themselves."""
    if a.shape[:-1] != lead:
        a = np.broadcast_to(a, lead + a.shape[-1:]).copy()
    return np.ascontiguousarray(a)


def _per_run(a: np.ndarray, lead: tuple[int, ...]) -> np.ndarray:
    """A per-run scalar: one value for all runs (shape ()) or one per run (`lead`)."""
    if a.shape != lead and a.shape != ():
        a = np.broadcast_to(a, lead).copy()
    return np.ascontiguousarray(a, dtype=float)


_NO_RIG_REFERENCES = np.empty((3, 0, 3))
# Stand-ins for the arrays an output mode does not have, one per number of axes, so the
# kernels see the same array types (one compiled version) in every mode for a given batch.
_PLACEHOLDERS = tuple(np.zeros((0,) * ndim) if ndim else np.zeros(()) for ndim in range(8))


@njit(cache=True)
def _measured_kernel(quaternion: np.ndarray, body_rates: np.ndarray, position: np.ndarray,
                     velocity: np.ndarray, model: np.ndarray, tilt_floor: float, signals: np.ndarray) -> None:
    """What the laws read of the measured state, into `signals` (8, ..., 3): x1, x2, F, G of
    (x, y, z), then x1 (Euler angles), x2 (Euler rates), F, G of (φ, θ, ψ) (II.25–II.27)."""
    quaternion, body_rates = quaternion.reshape(-1, 4), body_rates.reshape(-1, 3)
    position, velocity = position.reshape(-1, 3), velocity.reshape(-1, 3)
    out = signals.reshape(8, -1, 3)
    mass = model[0]
    for r in range(quaternion.shape[0]):
        roll, pitch, yaw = quat_to_euler_row(quaternion[r, 0], quaternion[r, 1], quaternion[r, 2], quaternion[r, 3])
        droll, dpitch, dyaw = body_rates_to_euler_rates_row(roll, pitch, body_rates[r, 0], body_rates[r, 1],
                                                            body_rates[r, 2])
        f0, f1, f2, f3, f4, f5, g0, g1, g2, g3, g4, g5 = nominal_row(model, roll, pitch, droll, dpitch, dyaw, 0.0)
        # G_z's cos φ cos θ bounded below: the z laws never divide by ~0 when far tilted
        g2 = max(g2 * mass, tilt_floor) / mass
        for i in range(3):
            out[0, r, i] = position[r, i]
            out[1, r, i] = velocity[r, i]
        out[2, r, 0], out[2, r, 1], out[2, r, 2] = f0, f1, f2
        out[3, r, 0], out[3, r, 1], out[3, r, 2] = g0, g1, g2
        out[4, r, 0], out[4, r, 1], out[4, r, 2] = roll, pitch, yaw
        out[5, r, 0], out[5, r, 1], out[5, r, 2] = droll, dpitch, dyaw
        out[6, r, 0], out[6, r, 1], out[6, r, 2] = f3, f4, f5
        out[7, r, 0], out[7, r, 1], out[7, r, 2] = g3, g4, g5


@njit(cache=True)
def _attitude_command_kernel(
    u_position: np.ndarray, signals: np.ndarray, free_flight: bool, torque_output: bool,
    yaw: np.ndarray, yaw_rate: np.ndarray, yaw_acceleration: np.ndarray, rig_references: np.ndarray,
    filter_value: np.ndarray, filter_rate: np.ndarray, filter_coefficients: np.ndarray, dt: float,
    limits: np.ndarray, inertia: np.ndarray,
    thrust: np.ndarray, clips: np.ndarray, filter_out: np.ndarray, references: np.ndarray,
    a: np.ndarray, c: np.ndarray, quaternion: np.ndarray, body_rates: np.ndarray,
) -> None:
    """From U_x, U_y, U_z to the attitude laws' references: the thrust clip, II.29 with the tilt
    clip, the command filter on (φ_d, θ_d), ψ_d next to the measured yaw; then either the
    torque map (A, c) or the attitude target (quaternion, body-rate feed-forward).

    Writes thrust, clips (2, ...) = (thrust clipped, tilt clipped), filter_out (2, ..., 2) =
    the filter's new value and rate, references (4, ..., 3) = the laws' y_d, ẏ_d, ÿ_d and the
    attitude reference, and A, c (torque output) or quaternion, body rates (attitude output)."""
    u_position, yaw, yaw_rate, yaw_acceleration = (u_position.reshape(-1, 3), yaw.reshape(-1),
                                                   yaw_rate.reshape(-1), yaw_acceleration.reshape(-1))
    filter_value, filter_rate = filter_value.reshape(-1, 2), filter_rate.reshape(-1, 2)
    euler, euler_rates, f, g = signals.reshape(8, -1, 3)[4], signals.reshape(8, -1, 3)[5], \
        signals.reshape(8, -1, 3)[6], signals.reshape(8, -1, 3)[7]
    thrust, clips, filter_out = thrust.reshape(-1), clips.reshape(2, -1), filter_out.reshape(2, -1, 2)
    references = references.reshape(4, -1, 3)
    a, c = a.reshape(-1, 3, 3), c.reshape(-1, 3)
    quaternion, body_rates = quaternion.reshape(-1, 4), body_rates.reshape(-1, 3)
    period = filter_coefficients.shape[0]  # the filter's parameters repeat over the runs
    for r in range(u_position.shape[0]):
        thrust[r], clips[0, r] = clip_thrust_scalar(u_position[r, 2], limits[0], limits[1])
        clips[1, r] = False
        if free_flight:
            roll_d, pitch_d, clips[1, r] = attitude_row(u_position[r, 0], u_position[r, 1], thrust[r],
                                                        yaw[r % yaw.shape[0]], limits[2])  # II.29
            for j, command in enumerate((roll_d, pitch_d)):
                value, rate, acceleration, _ = step_element(
                    filter_coefficients[(2 * r + j) % period], filter_value[r, j], filter_rate[r, j], command, dt)
                filter_out[0, r, j], filter_out[1, r, j] = value, rate
                references[0, r, j], references[1, r, j], references[2, r, j] = value, rate, acceleration
            references[0, r, 2] = yaw[r % yaw.shape[0]]
            references[1, r, 2] = yaw_rate[r % yaw_rate.shape[0]]
            references[2, r, 2] = yaw_acceleration[r % yaw_acceleration.shape[0]]
        else:
            for i in range(3):
                for j in range(3):
                    references[i, r, j] = rig_references[i, r, j]
        for j in range(3):
            references[3, r, j] = references[0, r, j]
        if torque_output:
            # e1 = ψ_d − ψ wrapped to (−π, π]: the law sees a reference next to the measured yaw
            references[0, r, 2] = euler[r, 2] + wrap_angle_scalar(references[0, r, 2] - euler[r, 2])
            torque_map_row(inertia[0], inertia[1], inertia[2], euler[r, 0], euler[r, 1], euler_rates[r, 0],
                           euler_rates[r, 1], euler_rates[r, 2], f[r, 0], f[r, 1], f[r, 2], g[r, 0], g[r, 1],
                           g[r, 2], a[r], c[r])
        else:
            roll_d, pitch_d = references[3, r, 0], references[3, r, 1]
            yaw_d = wrap_angle_scalar(references[3, r, 2])
            references[3, r, 2] = yaw_d
            quaternion[r, 0], quaternion[r, 1], quaternion[r, 2], quaternion[r, 3] = euler_to_quat_row(
                roll_d, pitch_d, yaw_d)
            body_rates[r, 0], body_rates[r, 1], body_rates[r, 2] = euler_rates_to_body_rates_row(
                roll_d, pitch_d, references[1, r, 0], references[1, r, 1], references[1, r, 2])


@njit(cache=True)
def _torque_wanted(a: np.ndarray, c: np.ndarray, u: np.ndarray, r: int) -> tuple[float, float, float]:
    """A U + c of run r."""
    return (a[r, 0, 0] * u[r, 0] + a[r, 0, 1] * u[r, 1] + a[r, 0, 2] * u[r, 2] + c[r, 0],
            a[r, 1, 0] * u[r, 0] + a[r, 1, 1] * u[r, 1] + a[r, 1, 2] * u[r, 2] + c[r, 1],
            a[r, 2, 0] * u[r, 0] + a[r, 2, 1] * u[r, 1] + a[r, 2, 2] * u[r, 2] + c[r, 2])


@njit(cache=True)
def _torque_bounds_kernel(a: np.ndarray, c: np.ndarray, u: np.ndarray, thrust: np.ndarray,
                          rotors: np.ndarray, box: np.ndarray, bound: np.ndarray, lower: np.ndarray,
                          upper: np.ndarray) -> bool:
    """Whether the torque A U + c is infeasible anywhere (`torque.feasible_torque`); if so,
    writes where the U the feasible torque delivers binds U (`bound`) and the bounds on U
    there (`lower`, `upper`; ∓inf elsewhere)."""
    a, c, u, thrust = a.reshape(-1, 3, 3), c.reshape(-1, 3), u.reshape(-1, 3), thrust.reshape(-1)
    bound, lower, upper = bound.reshape(-1, 3), lower.reshape(-1, 3), upper.reshape(-1, 3)
    runs = u.shape[0]
    limited = np.empty((runs, 3))
    infeasible = False
    for r in range(runs):
        t0, t1, t2 = _torque_wanted(a, c, u, r)
        limited[r, 0], limited[r, 1], limited[r, 2] = feasible_row(rotors, box, thrust[r], t0, t1, t2)
        infeasible = infeasible or limited[r, 0] != t0 or limited[r, 1] != t1 or limited[r, 2] != t2
    for r in range(runs):
        applied = solve3(a[r], limited[r, 0] - c[r, 0], limited[r, 1] - c[r, 1], limited[r, 2] - c[r, 2]) \
            if infeasible else (u[r, 0], u[r, 1], u[r, 2])
        for i in range(3):
            bound[r, i] = abs(applied[i] - u[r, i]) > 1e-9 * (1.0 + abs(u[r, i]))
            lower[r, i] = applied[i] if bound[r, i] and applied[i] > u[r, i] else -np.inf
            upper[r, i] = applied[i] if bound[r, i] and applied[i] < u[r, i] else np.inf
    return infeasible


@njit(cache=True)
def _torque_kernel(a: np.ndarray, c: np.ndarray, u: np.ndarray, thrust: np.ndarray, limits_torque: bool,
                   rotors: np.ndarray, box: np.ndarray, torque: np.ndarray, clipped: np.ndarray) -> None:
    """The body torque commanded, A U + c limited (`torque.feasible_torque` for a law with a
    command limit, else ±torque_max), and where a limit engaged: `clipped` comes in holding
    where the law's U was bound by the limit already."""
    a, c, u, thrust = a.reshape(-1, 3, 3), c.reshape(-1, 3), u.reshape(-1, 3), thrust.reshape(-1)
    torque, clipped = torque.reshape(-1, 3), clipped.reshape(-1, 3)
    for r in range(u.shape[0]):
        wanted = _torque_wanted(a, c, u, r)
        if limits_torque:
            torque[r, 0], torque[r, 1], torque[r, 2] = feasible_row(rotors, box, thrust[r], *wanted)
        else:
            for i in range(3):
                torque[r, i] = min(max(wanted[i], -box[i]), box[i])
        # the law's second step lands on the limit up to rounding: that is its bound, not a new clip
        for i in range(3):
            clipped[r, i] = clipped[r, i] or abs(torque[r, i] - wanted[i]) > 1e-9 * box[i]


@njit(cache=True)
def _commands_kernel(u_position: np.ndarray, active_position: np.ndarray, norm_position: np.ndarray,
                     u_attitude: np.ndarray, active_attitude: np.ndarray, norm_attitude: np.ndarray,
                     out: np.ndarray) -> None:
    """The six U (AXES order) of both groups into `out` (3, ..., 6): commanded, adaptive norm,
    and the command minus the active law's own U (the switch offset)."""
    groups = ((u_position.reshape(-1, 3), active_position.reshape(-1, 3), norm_position.reshape(-1, 3)),
              (u_attitude.reshape(-1, 3), active_attitude.reshape(-1, 3), norm_attitude.reshape(-1, 3)))
    out = out.reshape(3, -1, 6)
    for g in range(2):
        u, active, norm = groups[g]
        for r in range(out.shape[1]):
            for i in range(3):
                out[0, r, 3 * g + i] = u[r, i]
                out[1, r, 3 * g + i] = norm[r, i]
                out[2, r, 3 * g + i] = u[r, i] - active[r, i]


def _with_bounds(inputs: SubsystemInputs, lower: np.ndarray, upper: np.ndarray) -> SubsystemInputs:
    return SubsystemInputs.trusted(inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot,
                                   inputs.f_nominal, inputs.g_nominal, lower, upper)


def _run_law(
    config: CascadeConfig, law_state: Any, inputs: SubsystemInputs, axes: slice, previous_u: np.ndarray,
    dt: float, torque_map: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray | None]:
    """One law step over the interval dt on a group of subsystems; builds the law state first
    when there is none.
    Returns (law state, U, adaptive norm, where the torque limit bound U (None: nowhere)).

    With the attitude group's `torque_map` (A, c, thrust as rows) and a law that limits its
    command, a step whose torque A U + c is not feasible is taken again from the same state
    with bounds on U at the command the feasible torque delivers, so the law's anti-windup holds
    what the rotors give (the law's step is pure: the second call sees the same state)."""
    gains = config.position_gains if axes == POSITION else config.attitude_gains
    if law_state is None:
        law_state = config.module.initial_state(gains, inputs, previous_u[..., axes])
    limited_by_torque = torque_map is not None and config.limits_torque
    if limited_by_torque:  # the limit is on the torque, not a box in U
        inputs = _with_bounds(inputs, *config.no_bounds(inputs.shape))
    new_state, u, diagnostics = config.module.step(gains, law_state, inputs, dt)
    bound = None
    if limited_by_torque:
        a, c, thrust = torque_map
        bound, lower, upper = np.empty(u.shape, dtype=bool), np.empty(u.shape), np.empty(u.shape)
        if _torque_bounds_kernel(a, c, np.ascontiguousarray(u, dtype=float), thrust, config.rotors,
                                 config.torque_limit, bound, lower, upper):
            bounded = _with_bounds(inputs, lower, upper)
            new_state, u, diagnostics = config.module.step(gains, law_state, bounded, dt)
    return new_state, u, np.asarray(diagnostics.adaptive_norm), bound


def _run_group(
    config: CascadeConfig,
    state: CascadeState,
    transfer: Transfer | None,
    weight: float,
    inputs: SubsystemInputs,
    axes: slice,
    previous_u: np.ndarray,
    dt: float,
    torque_map: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[Any, Transfer | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The active law on one group, cross-faded with the old one during a transfer.

    Returns (law state, transfer, U commanded, U of the active law, adaptive norm, where the
    active law's U was bound by the torque limit (None: nowhere))."""
    name = "position_law" if axes == POSITION else "attitude_law"
    law_state, u_new, norm, bound = _run_law(config, getattr(state, name), inputs, axes, previous_u, dt, torque_map)
    old_state = getattr(transfer, name) if transfer is not None else None
    if old_state is None:
        return law_state, transfer, u_new, u_new, norm, bound
    old_state, u_old, _, _ = _run_law(transfer.config, old_state, inputs, axes, previous_u, dt, torque_map)
    transfer = replace(transfer, **{name: old_state})
    return law_state, transfer, weight * u_new + (1.0 - weight) * u_old, u_new, norm, bound


def cascade_step(
    config: CascadeConfig,
    state: CascadeState,
    t: float,
    vehicle_state: VehicleState,
    reference: Reference,
) -> tuple[CascadeState, Command]:
    """One control step: validated inputs in, the new cascade state and the `Command` out."""
    batch_shape = vehicle_state.batch_shape
    if reference.batch_shape != batch_shape:
        batch_shape = np.broadcast_shapes(batch_shape, reference.batch_shape)
    if state.batch_shape is not None and batch_shape != state.batch_shape:
        raise ControlInputError(
            f"batch shape changed from {state.batch_shape} to {batch_shape}; call reset() first"
        )
    dt = step_interval(config.dt, state.t, t)
    vehicle = config.vehicle
    vectors = (*batch_shape, 3)
    signals = np.empty((8, *vectors))
    _measured_kernel(
        _rows(vehicle_state.quaternion, batch_shape), _rows(vehicle_state.body_rates, batch_shape),
        _rows(vehicle_state.position, batch_shape), _rows(vehicle_state.velocity, batch_shape),
        config.model, config.tilt_compensation_floor, signals,
    )
    position, velocity, f_position, g_position, euler, euler_rates, f_attitude, g_attitude = signals

    previous_u = state.u
    if previous_u is None:
        previous_u = np.zeros((*batch_shape, len(AXES)))
        previous_u[..., 2] = vehicle.hover_thrust
    transfer = state.transfer
    if transfer is not None and transfer.t_start is None:
        transfer = replace(transfer, t_start=float(t))
    weight = 1.0 if transfer is None else transfer_weight(t - transfer.t_start, config.transfer_time)
    position_law, attitude_law, filter_state = state.position_law, state.attitude_law, state.attitude_filter

    free_flight = not reference.is_attitude_only
    if free_flight:
        inputs = SubsystemInputs.trusted(
            position, velocity, _batch(reference.position, vectors), _batch(reference.velocity, vectors),
            _batch(reference.acceleration, vectors), f_position, g_position,
        )
        position_law, transfer, u_position, active_position, norm_position, _ = (
            _run_group(config, state, transfer, weight, inputs, POSITION, previous_u, dt, None)
        )
        if filter_state is None:
            filter_state = command_filter.initial_state(config.attitude_filter, np.ascontiguousarray(euler[..., :2]))
        output = config.output
        yaw = (reference.yaw, reference.yaw_rate, reference.yaw_acceleration)
        if reference.yaw.shape or reference.yaw_rate.shape or reference.yaw_acceleration.shape:
            yaw = tuple(_per_run(a, batch_shape) for a in yaw)
        filter_in = (filter_state.value, filter_state.rate)  # the cascade's own: contiguous, this batch
        rig_references = _NO_RIG_REFERENCES
    else:
        u_position = np.zeros(vectors)
        u_position[..., 2] = vehicle.hover_thrust
        active_position, norm_position = u_position, np.zeros(vectors)
        output = "torque"
        yaw = (_PLACEHOLDERS[len(batch_shape)],) * 3
        filter_in = (_PLACEHOLDERS[len(batch_shape) + 1],) * 2
        rig_references = np.stack([_rows(a, batch_shape).reshape(-1, 3) for a in (
            reference.attitude, reference.attitude_rate, reference.attitude_acceleration)])
    torque_output = output == "torque"
    u_position = np.ascontiguousarray(u_position, dtype=float)
    thrust, clips = np.empty(batch_shape), np.empty((2, *batch_shape), dtype=bool)
    filter_out, references = np.empty((2, *batch_shape, 2)), np.empty((4, *vectors))
    # (A, c) of the torque map for torque output, the attitude target for attitude output
    vector, matrix = _PLACEHOLDERS[len(vectors)], _PLACEHOLDERS[len(vectors) + 1]
    if torque_output:
        a, c, attitude, body_rates = np.empty((*vectors, 3)), np.empty(vectors), vector, vector
    else:
        a, c, attitude, body_rates = matrix, vector, np.empty((*batch_shape, 4)), np.empty(vectors)
    attitude_filter, filter_rows = config.attitude_filter_at(dt)
    _attitude_command_kernel(
        u_position, signals, free_flight, torque_output, *yaw, rig_references,
        *filter_in,
        element_coefficients(attitude_filter, (*batch_shape, 2)) if filter_rows is None else filter_rows, dt,
        config.limits, config.inertia, thrust, clips, filter_out, references, a, c, attitude, body_rates,
    )
    if free_flight:
        filter_state = trusted_record(CommandFilterState, value=filter_out[0], rate=filter_out[1])
    yd, yd_dot, yd_ddot, attitude_reference = references

    if torque_output:
        inputs = SubsystemInputs.trusted(euler, euler_rates, yd, yd_dot, yd_ddot, f_attitude, g_attitude)
        attitude_law, transfer, u_attitude, active_attitude, norm_attitude, bound = (
            _run_group(config, state, transfer, weight, inputs, ATTITUDE, previous_u, dt, (a, c, thrust))
        )
        u_attitude = np.ascontiguousarray(u_attitude, dtype=float)
        torque, torque_clipped = np.empty(vectors), np.zeros(vectors, dtype=bool) if bound is None else bound
        _torque_kernel(a, c, u_attitude, thrust, config.limits_torque, config.rotors, config.torque_limit,
                       torque, torque_clipped)
        attitude = body_rates = None
    else:
        u_attitude = active_attitude = norm_attitude = np.zeros(vectors)
        torque, torque_clipped = None, np.zeros(vectors, dtype=bool)
    commands = np.empty((3, *batch_shape, len(AXES)))
    _commands_kernel(u_position, np.ascontiguousarray(active_position, dtype=float),
                     np.ascontiguousarray(norm_position, dtype=float), u_attitude,
                     np.ascontiguousarray(active_attitude, dtype=float),
                     np.ascontiguousarray(norm_attitude, dtype=float), commands)
    u_cmd, adaptive_norm, switch_offset = commands

    mean_interval, intervals = state.mean_interval, state.intervals
    if state.t is not None:  # the measured interval, before rounding and bounds
        interval = t - state.t
        mean_interval = interval if mean_interval is None else mean_interval + (interval - mean_interval) / min(
            intervals + 1, RATE_AVERAGING)
        intervals += 1
    new_state = trusted_record(
        CascadeState,
        t=float(t),
        batch_shape=batch_shape,
        position_law=position_law,
        attitude_law=attitude_law,
        attitude_filter=filter_state,
        u=u_cmd,
        transfer=transfer if weight < 1.0 else None,
        t_before=state.t,
        mean_interval=mean_interval,
        intervals=intervals,
    )
    diagnostics = trusted_record(
        Diagnostics,
        law=config.law,
        preset=config.preset,
        tilt_clipped=clips[1],
        thrust_clipped=clips[0],
        torque_clipped=torque_clipped,
        adaptive_norm=adaptive_norm,
        switch_offset=switch_offset,
        dt=dt,
    )
    command = trusted_record(
        Command,
        thrust=thrust,
        torque=torque,
        attitude=attitude,
        body_rates=body_rates,
        u=u_cmd,
        attitude_reference=attitude_reference,
        diagnostics=diagnostics,
    )
    return new_state, command


class ThesisVehicleAssumed(UserWarning):
    """A `FlightController` built without ``vehicle=``: it assumes the thesis's 0.65 kg quad."""


def _thesis_vehicle_assumed() -> NominalVehicle:
    # A warning rather than a required argument: every existing caller keeps working, and the
    # assumption, silent before (issue 16: BC 0.23 -> 0.37 m on a vehicle it was not told of),
    # is now said once per calling line.
    warnings.warn(
        "FlightController without vehicle=: assuming the thesis vehicle (0.65 kg, arm 0.23 m); "
        "pass vehicle=NominalVehicle(...) of the airframe you fly",
        ThesisVehicleAssumed,
        stacklevel=3,
    )
    return NominalVehicle()


class FlightController:
    """The controller library's public entry point::

        fc = FlightController(law="nnfobc", output="torque", preset="tuned", rate_hz=250,
                              vehicle=NominalVehicle())
        cmd = fc.update(t, VehicleState(position=p, velocity=v, quaternion=q, body_rates=w),
                        Reference(position=pd, velocity=vd, acceleration=ad, yaw=psi_d))

    Parameters
    ----------
    law : one of ``laws.LAWS`` (``pid bc fobc nnbc nnfobc afnn_dbc sosmc afcn_csosmc``).
    output : ``"attitude"`` (attitude target quaternion + body-rate feed-forward + thrust) or
        ``"torque"`` (the attitude laws run here too; body torques + thrust).
    preset : ``"tuned"`` (ours, for this vehicle at 250 Hz) or ``"thesis"`` (Table IV.1 and the
        chapter III values verbatim).
    rate_hz : the nominal rate of the states `update` is given [Hz]. Each step integrates over
        the actual interval since the previous state (from the timestamps ``t``, bounded to
        `INTERVAL_BOUNDS` of 1/rate_hz; the first step takes 1/rate_hz), so a slower or jittery
        stream is still controlled as designed; `achieved_rate_hz` and `rate_below_nominal`
        say what the stream delivers. The tuned presets were tuned at 250 Hz.
    vehicle : the nominal parameters the laws may assume; the presets derive their
        vehicle-bound numbers from it (``docs/tuning.md``, presets from the vehicle). Left out,
        the thesis vehicle (0.65 kg) is assumed and a `ThesisVehicleAssumed` warning says so:
        the laws fly another airframe badly on its numbers.
    gains : the law's ``Gains`` (over the six AXES) instead of a preset.
    transfer_time : [s] how long the command cross-fades from the old law to the new after
        `switch` (the old law keeps running meanwhile).
    filter_frequency, filter_damping : ω_n [rad/s] and ζ of the command filter that gives
        II.29's φ_d, θ_d their first two derivatives (critically damped by default).

    `update` accepts arrays with leading batch axes (e.g. positions (B, 3)): that is the batch
    entry point for evaluating B independent runs at once. The batch shape is fixed by the first
    `update` after construction or `reset`.
    """

    def __init__(
        self,
        law: str = "nnfobc",
        output: str = "attitude",
        preset: str = "tuned",
        rate_hz: float = 250.0,
        vehicle: NominalVehicle | None = None,
        gains: Any = None,
        transfer_time: float = 0.5,
        filter_frequency: float = 25.0,
        filter_damping: float = 1.0,
    ) -> None:
        if output not in OUTPUTS:
            raise ControllerConfigError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ControllerConfigError(f"rate_hz must be a positive number, got {rate_hz!r}")
        if not (np.isfinite(transfer_time) and transfer_time > 0):
            raise ControllerConfigError(
                f"transfer_time must be > 0 s, got {transfer_time!r}"
            )
        self._config = CascadeConfig(
            law=law,
            preset=preset,
            gains=None,
            output=output,
            dt=1.0 / float(rate_hz),
            vehicle=vehicle if vehicle is not None else _thesis_vehicle_assumed(),
            attitude_filter=command_filter.CommandFilter(filter_frequency, filter_damping, 1.0 / float(rate_hz)),
            transfer_time=float(transfer_time),
        )
        self._config = self._configured(law, preset, gains)
        self._state = initial_cascade_state()

    def _configured(self, law: str, preset: str | None, gains: Any) -> CascadeConfig:
        if law not in LAWS:
            raise UnknownLawError(f"unknown law {law!r}; choose one of {', '.join(LAWS)}")
        if gains is not None:
            if not isinstance(gains, law_module(law).Gains):
                raise UnknownLawError(f"gains must be fcservice.control.{law}.Gains, got {type(gains).__name__}")
            return replace(self._config, law=law, preset="custom", gains=gains)
        preset = preset if preset is not None else self._config.preset
        if preset not in PRESETS:
            raise UnknownLawError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
        return replace(self._config, law=law, preset=preset, gains=preset_gains(law, preset, self._config.vehicle))

    @property
    def law(self) -> str:
        """The active law's name."""
        return self._config.law

    @property
    def preset(self) -> str:
        """The active preset (``"custom"`` when gains were given)."""
        return self._config.preset

    @property
    def output(self) -> str:
        """``"attitude"`` or ``"torque"``."""
        return self._config.output

    @property
    def gains(self) -> Any:
        """The active law's gains."""
        return self._config.gains

    @property
    def config(self) -> CascadeConfig:
        """The configuration of the pure core."""
        return self._config

    @property
    def state(self) -> CascadeState:
        """The cascade's current memory (for inspection and replay)."""
        return self._state

    @property
    def achieved_rate_hz(self) -> float | None:
        """The rate the states arrive at [Hz]: 1 / the exponential mean of the intervals between
        their timestamps over the last ~`RATE_AVERAGING` (None before the second update)."""
        mean = self._state.mean_interval
        return None if mean is None else 1.0 / mean

    @property
    def rate_below_nominal(self) -> bool:
        """Whether the states arrive slower than `RATE_MARGIN` of rate_hz (judged once
        `RATE_AVERAGING` intervals have been seen): the laws then run on the longer interval,
        correctly, but with less bandwidth than tuned for; a service should say so."""
        state = self._state
        return (state.intervals >= RATE_AVERAGING and state.mean_interval is not None
                and state.mean_interval * RATE_MARGIN > self._config.dt)

    def update(self, t: float, state: VehicleState, reference: Reference) -> Command:
        """One control step for the vehicle state measured at time t [s] and the reference: the
        command. t must increase from one update to the next (`ControlInputError`, a
        ValueError, otherwise); the step integrates over the interval since the previous t."""
        if not isinstance(state, VehicleState):
            raise ControlInputError(f"state must be a VehicleState, got {type(state).__name__}")
        if not isinstance(reference, Reference):
            raise ControlInputError(f"reference must be a Reference, got {type(reference).__name__}")
        if not np.isfinite(t):
            raise ControlInputError(f"t must be a finite time in seconds, got {t!r}")
        self._state, command = cascade_step(self._config, self._state, float(t), state, reference)
        return command

    def switch(self, law: str, preset: str | None = None, gains: Any = None, immediate: bool = False,
               previous_u: Any = None) -> None:
        """Change law in flight, bumplessly: at the next `update` the new law starts from the
        current signals and the previous command, and the command cross-fades to it from the
        old law (which keeps running) over ``transfer_time``. ``preset`` defaults to the
        current one; ``gains`` overrides it. A switch during a fade starts a new fade from the
        law then in command (the older one is dropped).

        ``immediate=True`` is the take-over from a diverging law: the old law stops at once (no
        fade) and the new one starts from ``previous_u`` — the last command known to be good,
        six U in AXES order; None: the command the reference's acceleration asks for, hover at
        rest (see `switched`)."""
        if previous_u is not None:
            previous_u = np.asarray(previous_u, dtype=float)
            if previous_u.shape[-1:] != (len(AXES),) or not np.all(np.isfinite(previous_u)):
                raise ControllerConfigError(f"previous_u must be six finite U (AXES order), got {previous_u!r}")
        old = self._config
        self._config = self._configured(law, preset, gains)
        self._state = switched(old, self._state, immediate, previous_u)

    def reset(self) -> None:
        """Forget everything: the next `update` starts as the first one did."""
        self._state = initial_cascade_state()

    def __repr__(self) -> str:
        return (
            f"FlightController(law={self.law!r}, preset={self.preset!r}, output={self.output!r}, "
            f"rate_hz={1.0 / self._config.dt:g})"
        )


def warm_up(laws: tuple[str, ...] = LAWS, outputs: tuple[str, ...] = OUTPUTS) -> None:
    """Compile (or load from numba's cache) every kernel a flight uses, before the first real
    control tick: a few updates of every law × output on a hovering vehicle (one vehicle; the
    attitude-only rig as well for the torque output)."""
    hover = VehicleState(position=np.zeros(3), velocity=np.zeros(3), quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                         body_rates=np.zeros(3))
    free_flight, rig = Reference(position=np.zeros(3)), Reference(attitude=np.zeros(3))
    for law in laws:
        for output in outputs:
            for reference in (free_flight, rig) if output == "torque" else (free_flight,):
                controller = FlightController(law=law, output=output, vehicle=NominalVehicle())
                for k in range(3):  # a law's first step starts its state; the later ones run on it
                    controller.update(k * controller.config.dt, hover, reference)
