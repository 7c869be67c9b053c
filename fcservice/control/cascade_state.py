"""The cascade's configuration and memory: what is fixed between two switches (`CascadeConfig`),
what the pure step carries from one call to the next (`CascadeState`, `Transfer`), and the
interval a step integrates over (`step_interval`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fcservice.control import command_filter
from fcservice.control.command_filter import element_coefficients
from fcservice.control.laws import LawModule, law_module
from fcservice.control.subsystems import ATTITUDE, POSITION, model_parameters
from fcservice.control.torque import rotor_parameters
from fcservice.control.types import ControlInputError
from fcservice.control.vehicle import NominalVehicle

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
    module: LawModule = field(init=False, repr=False)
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
        init=False, repr=False, default_factory=dict
    )
    # the command filter at the intervals other than dt that occurred (`attitude_filter_at`)
    _filters: dict[float, tuple[command_filter.CommandFilter, np.ndarray | None]] = field(
        init=False, repr=False, default_factory=dict
    )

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
        object.__setattr__(
            self, "limits", np.array([vehicle.thrust_min, vehicle.thrust_max, math.sin(vehicle.tilt_max)])
        )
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
