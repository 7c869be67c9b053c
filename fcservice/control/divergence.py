"""Numeric guards in flight: a pure divergence detector.

Each control tick the shell hands `check` the measured state, the reference position and the
`Command` just computed; it answers with the detector's new state and, when the law is
diverging, a `Verdict` saying why. The service then gives the vehicle to the PID law.

What counts as diverging (each a `Verdict.kind`):

- ``non-finite``: a NaN or ±Inf anywhere in the command (U, thrust, torque, attitude target,
  rates, adaptive norm) or the state — at once;
- ``adaptive``: an adaptive norm (``Diagnostics.adaptive_norm``) beyond its law's own bound
  (`bounds_for`: the projection's radius), or beyond ``adaptive_norm_max`` for a law whose bound
  is switched off — at once: the projection makes it impossible unless the law is broken;
- ``command``: |U_z| or a torque's U beyond ``command_factor`` times what the vehicle can give
  on that axis (`Bounds.authority`) — for ``window`` seconds;
- ``tilt``: the angle between body and world z beyond ``tilt`` — for ``window``;
- ``rate``: a body rate beyond ``body_rate`` — for ``window``;
- ``position``: the position error beyond ``position_error`` — for ``position_window``.

A windowed condition must hold on every tick of its window: one tick back inside restarts it.
One vehicle (no batch axes): the detector runs in the service's loop, one tick at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from fcservice.control.subsystems import AXES
from fcservice.control.types import Command, Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle

__all__ = [
    "Bounds",
    "DivergenceGuard",
    "GuardLimits",
    "GuardLimitsError",
    "GuardState",
    "Verdict",
    "bounds_for",
    "check",
]


class GuardLimitsError(ValueError):
    """A detector limit that is not a positive number."""


@dataclass(frozen=True)
class GuardLimits:
    """The detector's thresholds. Defaults: above the worst value that any tuned law holds for
    a whole window on the chapter IV scenarios (``docs/robustness.md``, "Numeric guards"):
    U_z 1.35 × the thrust the vehicle can give (margin 2.2), tilt 54° (1.3), rates 3.8 rad/s
    (3.2), position error 2 m, the eight's start (2.0).

    command_factor: |U_i| limit as a multiple of the vehicle's authority on axis i.
    tilt [rad]: 70° = twice the cascade's default tilt limit of 35°.
    body_rate [rad/s]: on any body axis. position_error [m]: Euclidean.
    window, position_window [s]: how long a condition must last.
    adaptive_margin: relative slack over a law's bound (float rounding of the projection).
    adaptive_norm_max: the ceiling for a law whose bound is switched off (inf).
    """

    command_factor: float = 3.0
    tilt: float = math.radians(70.0)
    body_rate: float = 12.0
    position_error: float = 4.0
    window: float = 0.2
    position_window: float = 0.5
    adaptive_margin: float = 1e-6
    adaptive_norm_max: float = 1e6

    def __post_init__(self) -> None:
        may_be_zero = ("window", "position_window", "adaptive_margin")  # 0: at once / exactly
        for f in fields(self):
            value = getattr(self, f.name)
            number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            if not number or not (value > 0 or value == 0 and f.name in may_be_zero):
                raise GuardLimitsError(f"guard limit {f.name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True, eq=False)
class Bounds:
    """What the vehicle and the active law allow, fixed between two switches.

    authority (6,): the largest |U_i| the vehicle can give, AXES order ([N] for z, φ, θ; [N m]
    for ψ); inf for x and y, whose U is a virtual input that II.29 turns into a tilt clipped at
    tilt_max — what is flown cannot run away there, and a diverging x, y shows in the tilt and
    the position (tuned NNBC on iv-ramp, attitude output, asks for 3.8 times the thrust in U_x
    for seconds and tracks within 2.3 m). adaptive (6,): the bound of each subsystem's adaptive
    norm (0 for a law without adaptation, inf where its bound is switched off).
    """

    authority: np.ndarray
    adaptive: np.ndarray


def bounds_for(vehicle: NominalVehicle, gains: Any) -> Bounds:
    """The `Bounds` of a law's ``Gains`` on a vehicle.

    The adaptive bound follows from each law's projection: NNBC/NNFOBC project ‖π̂_F‖ and ‖π̂_G‖
    on ``weight_bound`` and clip ε̂_F, ε̂_G at ``robust_bound``, so their norm
    √(‖π̂_F‖² + ‖π̂_G‖² + ε̂_F² + ε̂_G²) is at most √2·√(weight_bound² + robust_bound²);
    AFNN-DBC and AFCN-CSOSMC bound π̂ by ``pi_max`` (None: no bound). Other laws adapt nothing.
    """
    torque_max = np.asarray(vehicle.torque_max, dtype=float)
    authority = np.concatenate(
        ([np.inf, np.inf, vehicle.thrust_max], torque_max / np.array([vehicle.arm, vehicle.arm, 1.0]))
    )
    if hasattr(gains, "weight_bound"):
        adaptive = math.sqrt(2.0) * np.hypot(gains.weight_bound, gains.robust_bound)
    elif hasattr(gains, "pi_max"):
        adaptive = np.inf if gains.pi_max is None else gains.pi_max
    else:
        adaptive = 0.0
    return Bounds(authority=authority, adaptive=np.broadcast_to(np.asarray(adaptive, dtype=float), (6,)).copy())


@dataclass(frozen=True)
class GuardState:
    """Since when [s] each windowed condition has held (None: it does not hold now);
    ``GuardState()`` is the detector armed, nothing seen."""

    command_since: float | None = None
    tilt_since: float | None = None
    rate_since: float | None = None
    position_since: float | None = None

    @property
    def quiet(self) -> bool:
        """No condition holds: the command of this tick is a good one to fall back from."""
        return all(getattr(self, f.name) is None for f in fields(self))


@dataclass(frozen=True)
class Verdict:
    """The law is diverging: kind (see the module doc), reason (one short line, for a
    STATUSTEXT), axis (AXES name or body axis, None when it does not apply), value and limit
    (the offending number and its threshold, in the reason's unit), t [s] of the verdict."""

    kind: str
    reason: str
    axis: str | None
    value: float
    limit: float
    t: float


def _first_non_finite(arrays: dict[str, Any]) -> str | None:
    present = [np.ravel(value) for value in arrays.values() if value is not None]
    # one isfinite over everything on the common path; the name is looked up only on a failure
    if np.isfinite(np.concatenate(present)).all():
        return None
    for name, value in arrays.items():
        if value is not None and not np.all(np.isfinite(value)):
            return name
    return None


def _tilt(quaternion: np.ndarray) -> float:
    """The angle [rad] between body z and world z: cos = R33 = 1 − 2(x² + y²)."""
    _, x, y, _ = quaternion
    return math.acos(min(max(1.0 - 2.0 * (x * x + y * y), -1.0), 1.0))


def _held(since: float | None, active: bool, t: float) -> float | None:
    return (t if since is None else since) if active else None


def check(
    limits: GuardLimits,
    bounds: Bounds,
    state: GuardState,
    t: float,
    vehicle_state: VehicleState,
    command: Command,
    reference_position: np.ndarray | None,
) -> tuple[GuardState, Verdict | None]:
    """One tick of the detector: its new state and a `Verdict` when the law is diverging.

    reference_position (3,) [m]: None on the attitude-only rig (no position check there).
    """
    diagnostics = command.diagnostics
    name = _first_non_finite(
        {
            "U": command.u,
            "thrust": command.thrust,
            "torque": command.torque,
            "attitude target": command.attitude,
            "rate target": command.body_rates,
            "attitude ref": command.attitude_reference,
            "adaptive norm": diagnostics.adaptive_norm,
            "position": vehicle_state.position,
            "velocity": vehicle_state.velocity,
            "attitude": vehicle_state.quaternion,
            "body rate": vehicle_state.body_rates,
        }
    )
    if name is not None:
        return state, Verdict("non-finite", f"non-finite {name}", None, math.nan, math.nan, t)

    norm = np.asarray(diagnostics.adaptive_norm, dtype=float)
    norm_limit = np.minimum(bounds.adaptive * (1.0 + limits.adaptive_margin), limits.adaptive_norm_max)
    beyond = norm > norm_limit
    if beyond.any():
        i = int(np.argmax(norm - norm_limit))
        return state, Verdict(
            "adaptive",
            f"adaptive {AXES[i]} {norm[i]:.4g} > {norm_limit[i]:.4g}",
            AXES[i],
            float(norm[i]),
            float(norm_limit[i]),
            t,
        )

    u_ratio = np.abs(np.asarray(command.u, dtype=float)) / bounds.authority
    tilt = _tilt(np.asarray(vehicle_state.quaternion, dtype=float))
    rates = np.abs(np.asarray(vehicle_state.body_rates, dtype=float))
    error = math.inf if reference_position is None else math.dist(vehicle_state.position, reference_position)
    new = GuardState(
        command_since=_held(state.command_since, bool(u_ratio.max() > limits.command_factor), t),
        tilt_since=_held(state.tilt_since, tilt > limits.tilt, t),
        rate_since=_held(state.rate_since, bool(rates.max() > limits.body_rate), t),
        position_since=_held(state.position_since, reference_position is not None and error > limits.position_error, t),
    )

    def lasted(since: float | None, window: float) -> bool:
        return since is not None and t - since >= window - 1e-9

    if lasted(new.command_since, limits.window):
        i = int(np.argmax(u_ratio))
        value, limit = float(abs(command.u[i])), limits.command_factor * float(bounds.authority[i])
        return new, Verdict("command", f"|U_{AXES[i]}| {value:.3g} > {limit:.3g}", AXES[i], value, limit, t)
    if lasted(new.tilt_since, limits.window):
        value, limit = math.degrees(tilt), math.degrees(limits.tilt)
        return new, Verdict("tilt", f"tilt {value:.0f} > {limit:.0f} deg", None, value, limit, t)
    if lasted(new.rate_since, limits.window):
        i = int(np.argmax(rates))
        return new, Verdict(
            "rate",
            f"rate {'xyz'[i]} {rates[i]:.3g} > {limits.body_rate:.3g} rad/s",
            "xyz"[i],
            float(rates[i]),
            limits.body_rate,
            t,
        )
    if lasted(new.position_since, limits.position_window):
        return new, Verdict(
            "position", f"pos error {error:.3g} > {limits.position_error:.3g} m", None, error, limits.position_error, t
        )
    return new, None


class DivergenceGuard:
    """The detector beside one controller, for any loop that flies a `FlightController` (the
    service's supervisor, a simulator adapter): `check` re-arms itself whenever the controller's
    configuration changes (a switch, new gains) and keeps the last command it found good.

    limits: the thresholds (None: the guard is off, `check` answers None).
    """

    def __init__(self, limits: GuardLimits | None = GuardLimits()) -> None:  # noqa: B008 (frozen)
        self.limits = limits
        self.state = GuardState()
        #: The last command's U (AXES order) made while no condition held: where a take-over starts.
        self.good_u: np.ndarray | None = None
        self._config: Any = None
        self._bounds: Bounds | None = None

    def check(
        self, config: Any, t: float, vehicle_state: VehicleState, reference: Reference, command: Command
    ) -> Verdict | None:
        """One tick for the controller whose ``config`` (``FlightController.config``: its
        vehicle and gains) made `command` from `vehicle_state` and `reference`: a `Verdict`
        when its law is diverging, else None."""
        if self.limits is None:
            return None
        if config is not self._config:  # a switch, new gains: re-armed
            self._config, self._bounds = config, bounds_for(config.vehicle, config.gains)
            self.state, self.good_u = GuardState(), None
        assert self._bounds is not None
        self.state, verdict = check(
            self.limits,
            self._bounds,
            self.state,
            t,
            vehicle_state,
            command,
            None if reference.is_attitude_only else reference.position,
        )
        if verdict is None and self.state.quiet:
            self.good_u = command.u
        return verdict
