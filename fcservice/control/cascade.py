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
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fcservice.control import command_filter, torque as torque_limits
from fcservice.control.attitude import clip_thrust, virtual_inputs_to_attitude
from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_module, preset_gains
from fcservice.control.subsystems import ATTITUDE, AXES, POSITION, SubsystemInputs, nominal_model
from fcservice.control.types import (
    Command,
    ControlInputError,
    Diagnostics,
    Reference,
    VehicleState,
)
from fcservice.control.vehicle import NominalVehicle
from plant.frames import (
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    euler_to_quat,
    quat_to_euler,
    wrap_angle,
)

__all__ = [
    "OUTPUTS",
    "CascadeConfig",
    "CascadeState",
    "ControllerConfigError",
    "FlightController",
    "Transfer",
    "cascade_step",
    "initial_cascade_state",
    "switched",
    "transfer_weight",
]

#: Output modes in ``FC_OUTPUT`` order.
OUTPUTS: tuple[str, ...] = ("attitude", "torque")


class ControllerConfigError(ValueError):
    """A FlightController option that does not make sense (output mode, rate, time constant)."""


@dataclass(frozen=True, eq=False)
class CascadeConfig:
    """Everything fixed between two switches.

    law, preset: names (``laws.LAWS``, ``laws.PRESETS``; preset is ``"custom"`` when gains were
    given). gains: the law's ``Gains`` over the six AXES. output: ``"attitude"`` or
    ``"torque"``. dt [s]: the control period. vehicle: what the laws may assume.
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
        object.__setattr__(self, "torque_limit", self.vehicle.torque_max if box is None else box)
        object.__setattr__(self, "limits_torque", box is not None)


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
    cross-fade after a switch, None when none is in progress.
    """

    t: float | None = None
    batch_shape: tuple[int, ...] | None = None
    position_law: Any = None
    attitude_law: Any = None
    attitude_filter: Any = None
    u: np.ndarray | None = None
    transfer: Transfer | None = None


def initial_cascade_state() -> CascadeState:
    """The state before the first step."""
    return CascadeState()


def switched(config: CascadeConfig, state: CascadeState, immediate: bool = False,
             previous_u: np.ndarray | None = None) -> CascadeState:
    """The state right after a switch away from ``config`` (the law in command until now):
    the old law moves into a `Transfer`, the new one starts at the next step.

    ``immediate``: a take-over from a law that is not to be trusted any more — no transfer,
    the new law starts from ``previous_u`` (six U, AXES order; None: the hover command) and the
    command filter starts again on the measured attitude."""
    if immediate:
        u = None if previous_u is None else np.array(previous_u, dtype=float)
        return replace(state, position_law=None, attitude_law=None, attitude_filter=None, u=u, transfer=None)
    if state.u is None:
        return replace(state, position_law=None, attitude_law=None, transfer=None)
    old = Transfer(config, state.position_law, state.attitude_law)
    return replace(state, position_law=None, attitude_law=None, transfer=old)


def transfer_weight(elapsed: float, transfer_time: float) -> float:
    """The new law's share of the command, elapsed [s] after the switch: the smoothstep
    3x² − 2x³ of x = elapsed/transfer_time, so the command and its rate are continuous."""
    x = min(max(elapsed / transfer_time, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _batch(vectors: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`vectors` broadcast to `shape` (itself when it has that shape already: the common case)."""
    return vectors if vectors.shape == shape else np.broadcast_to(vectors, shape)


def _hover_u(vehicle: NominalVehicle, batch_shape: tuple[int, ...]) -> np.ndarray:
    """The command a hovering vehicle had: U_z = m g, everything else 0."""
    u = np.zeros((*batch_shape, len(AXES)))
    u[..., 2] = vehicle.hover_thrust
    return u


def _run_law(
    config: CascadeConfig, law_state: Any, inputs: SubsystemInputs, axes: slice, previous_u: np.ndarray,
    torque_map: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    """One law step on a group of subsystems; builds the law state first when there is none.
    Returns (law state, U, adaptive norm, where the torque limit bound U).

    With the attitude group's `torque_map` (A, c, thrust) and a law that limits its command, a
    step whose torque A U + c is not feasible (`_feasible`) is taken again from the same state
    with bounds on U at the command the feasible torque delivers, so the law's anti-windup holds
    what the rotors give (the law's step is pure: the second call sees the same state)."""
    gains = config.position_gains if axes == POSITION else config.attitude_gains
    if law_state is None:
        law_state = config.module.initial_state(gains, inputs, previous_u[..., axes])
    limited_by_torque = torque_map is not None and config.limits_torque
    if limited_by_torque:  # the limit is on the torque, not a box in U
        inputs = replace(inputs, u_lower=np.full(inputs.shape, -np.inf), u_upper=np.full(inputs.shape, np.inf))
    new_state, u, diagnostics = config.module.step(gains, law_state, inputs, config.dt)
    bound = np.zeros(u.shape, dtype=bool)
    if limited_by_torque:
        a, c, thrust = torque_map
        torque = np.einsum("...ij,...j->...i", a, u) + c
        limited = _feasible(config, thrust, torque)
        if np.any(limited != torque):
            u_applied = torque_limits.applied_command(a, c, limited)
            tolerance = 1e-9 * (1.0 + np.abs(u))
            bound = np.abs(u_applied - u) > tolerance
            bounded = replace(
                inputs,
                u_lower=np.where(bound & (u_applied > u), u_applied, -np.inf),
                u_upper=np.where(bound & (u_applied < u), u_applied, np.inf),
            )
            new_state, u, diagnostics = config.module.step(gains, law_state, bounded, config.dt)
    return new_state, u, np.asarray(diagnostics.adaptive_norm), bound


def _feasible(config: CascadeConfig, thrust: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """The body torque the cascade commands: for a law with a command limit, what the rotors give
    within it at this thrust (`torque.feasible_torque`); for the others, ±torque_max."""
    if config.limits_torque:
        return torque_limits.feasible_torque(config.vehicle, thrust, torque, config.torque_limit)
    return np.clip(torque, -config.torque_limit, config.torque_limit)


def _run_group(
    config: CascadeConfig,
    state: CascadeState,
    transfer: Transfer | None,
    weight: float,
    inputs: SubsystemInputs,
    axes: slice,
    previous_u: np.ndarray,
    torque_map: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[Any, Transfer | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The active law on one group, cross-faded with the old one during a transfer.

    Returns (law state, transfer, U commanded, U of the active law, adaptive norm, where the
    active law's U was bound by the torque limit)."""
    name = "position_law" if axes == POSITION else "attitude_law"
    law_state, u_new, norm, bound = _run_law(config, getattr(state, name), inputs, axes, previous_u, torque_map)
    old_state = getattr(transfer, name) if transfer is not None else None
    if old_state is None:
        return law_state, transfer, u_new, u_new, norm, bound
    old_state, u_old, _, _ = _run_law(transfer.config, old_state, inputs, axes, previous_u, torque_map)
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
    batch_shape = np.broadcast_shapes(vehicle_state.batch_shape, reference.batch_shape)
    if state.batch_shape is not None and batch_shape != state.batch_shape:
        raise ControlInputError(
            f"batch shape changed from {state.batch_shape} to {batch_shape}; call reset() first"
        )
    if state.t is not None and t < state.t:
        raise ControlInputError(f"time went backwards: {t} after {state.t}")
    vehicle = config.vehicle
    vectors = (*batch_shape, 3)
    euler = quat_to_euler(vehicle_state.quaternion)
    euler_rates = _batch(body_rates_to_euler_rates(euler, vehicle_state.body_rates), vectors)
    euler = _batch(euler, vectors)
    position, velocity = _batch(vehicle_state.position, vectors), _batch(vehicle_state.velocity, vectors)
    x1 = np.concatenate((position, euler), axis=-1)
    x2 = np.concatenate((velocity, euler_rates), axis=-1)
    f_nominal, g_nominal = nominal_model(vehicle, x1, x2)
    cos_tilt = np.maximum(g_nominal[..., 2] * vehicle.mass, config.tilt_compensation_floor)
    g_nominal[..., 2] = cos_tilt / vehicle.mass

    u_cmd = _hover_u(vehicle, batch_shape)
    previous_u = state.u if state.u is not None else u_cmd.copy()
    u_active = u_cmd.copy()
    adaptive_norm = np.zeros((*batch_shape, len(AXES)))
    transfer = state.transfer
    if transfer is not None and transfer.t_start is None:
        transfer = replace(transfer, t_start=float(t))
    weight = 1.0 if transfer is None else transfer_weight(t - transfer.t_start, config.transfer_time)
    position_law, attitude_law, filter_state = state.position_law, state.attitude_law, state.attitude_filter

    # the attitude references (φ_d, θ_d, ψ_d), their rates and accelerations: (..., 3, 3)
    attitude_refs = np.zeros((*batch_shape, 3, 3))
    if reference.is_attitude_only:
        attitude_refs[..., 0, :] = reference.attitude
        attitude_refs[..., 1, :] = reference.attitude_rate
        attitude_refs[..., 2, :] = reference.attitude_acceleration
        tilt_clipped = np.zeros(batch_shape, dtype=bool)
        output = "torque"
    else:
        inputs = SubsystemInputs(
            x1=position,
            x2=velocity,
            yd=_batch(reference.position, vectors),
            yd_dot=_batch(reference.velocity, vectors),
            yd_ddot=_batch(reference.acceleration, vectors),
            f_nominal=f_nominal[..., POSITION],
            g_nominal=g_nominal[..., POSITION],
        )
        position_law, transfer, u_cmd[..., POSITION], u_active[..., POSITION], adaptive_norm[..., POSITION], _ = (
            _run_group(config, state, transfer, weight, inputs, POSITION, previous_u, None)
        )
        attitude_refs[..., 0, :2] = euler[..., :2]
        attitude_refs[..., 0, 2] = reference.yaw
        attitude_refs[..., 1, 2] = reference.yaw_rate
        attitude_refs[..., 2, 2] = reference.yaw_acceleration
        output = config.output
    yd, yd_dot, yd_ddot = attitude_refs[..., 0, :], attitude_refs[..., 1, :], attitude_refs[..., 2, :]

    thrust, thrust_clipped = clip_thrust(u_cmd[..., 2], vehicle)
    if not reference.is_attitude_only:
        roll_d, pitch_d, tilt_clipped = virtual_inputs_to_attitude(
            u_cmd[..., 0], u_cmd[..., 1], thrust, yd[..., 2], vehicle.tilt_max
        )
        if filter_state is None:
            filter_state = command_filter.initial_state(config.attitude_filter, euler[..., :2])
        filter_state, tilt = command_filter.step(
            config.attitude_filter, filter_state, np.stack((roll_d, pitch_d), axis=-1)
        )
        yd[..., :2] = tilt.value
        yd_dot[..., :2] = tilt.rate
        yd_ddot[..., :2] = tilt.acceleration
    attitude_reference = yd.copy()

    torque = attitude = body_rates = None
    torque_clipped = np.zeros((*batch_shape, 3), dtype=bool)
    if output == "torque":
        # e1 = ψ_d − ψ wrapped to (−π, π]: the law sees a reference next to the measured yaw.
        yd[..., 2] = euler[..., 2] + wrap_angle(yd[..., 2] - euler[..., 2])
        inputs = SubsystemInputs(
            x1=euler, x2=euler_rates, yd=yd, yd_dot=yd_dot, yd_ddot=yd_ddot,
            f_nominal=f_nominal[..., ATTITUDE], g_nominal=g_nominal[..., ATTITUDE],
        )
        a, c = torque_limits.torque_map(vehicle.inertia, euler, euler_rates,
                                        f_nominal[..., ATTITUDE], g_nominal[..., ATTITUDE])
        attitude_law, transfer, u_cmd[..., ATTITUDE], u_active[..., ATTITUDE], adaptive_norm[..., ATTITUDE], bound = (
            _run_group(config, state, transfer, weight, inputs, ATTITUDE, previous_u, (a, c, thrust))
        )
        torque_wanted = np.einsum("...ij,...j->...i", a, u_cmd[..., ATTITUDE]) + c
        torque = _feasible(config, thrust, torque_wanted)
        # the law's second step lands on the limit up to rounding: that is its bound, not a new clip
        torque_clipped = bound | (np.abs(torque - torque_wanted) > 1e-9 * config.torque_limit)
    else:
        attitude_reference[..., 2] = wrap_angle(attitude_reference[..., 2])
        attitude = euler_to_quat(attitude_reference)
        body_rates = euler_rates_to_body_rates(attitude_reference, yd_dot)

    new_state = CascadeState(
        t=float(t),
        batch_shape=batch_shape,
        position_law=position_law,
        attitude_law=attitude_law,
        attitude_filter=filter_state,
        u=u_cmd,
        transfer=transfer if weight < 1.0 else None,
    )
    diagnostics = Diagnostics(
        law=config.law,
        preset=config.preset,
        tilt_clipped=np.asarray(tilt_clipped),
        thrust_clipped=np.asarray(thrust_clipped),
        torque_clipped=torque_clipped,
        adaptive_norm=adaptive_norm,
        switch_offset=u_cmd - u_active,
    )
    command = Command(
        thrust=thrust,
        torque=torque,
        attitude=attitude,
        body_rates=body_rates,
        u=u_cmd,
        attitude_reference=attitude_reference,
        diagnostics=diagnostics,
    )
    return new_state, command


class FlightController:
    """The controller library's public entry point::

        fc = FlightController(law="nnfobc", output="torque", preset="tuned", rate_hz=250)
        cmd = fc.update(t, VehicleState(position=p, velocity=v, quaternion=q, body_rates=w),
                        Reference(position=pd, velocity=vd, acceleration=ad, yaw=psi_d))

    Parameters
    ----------
    law : one of ``laws.LAWS`` (``pid bc fobc nnbc nnfobc afnn_dbc sosmc afcn_csosmc``).
    output : ``"attitude"`` (attitude target quaternion + body-rate feed-forward + thrust) or
        ``"torque"`` (the attitude laws run here too; body torques + thrust).
    preset : ``"tuned"`` (ours, for this vehicle at 250 Hz) or ``"thesis"`` (Table IV.1 and the
        chapter III values verbatim).
    rate_hz : the rate `update` is called at; the laws are discretised at 1/rate_hz.
    vehicle : the nominal parameters the laws may assume (the thesis values by default).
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
            vehicle=vehicle if vehicle is not None else NominalVehicle(),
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
        return replace(self._config, law=law, preset=preset, gains=preset_gains(law, preset))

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

    def update(self, t: float, state: VehicleState, reference: Reference) -> Command:
        """One control step at time t [s]: the command for the vehicle state and reference."""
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
        six U in AXES order; None: the hover command (see `switched`)."""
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
