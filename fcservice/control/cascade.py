"""The cascade and the public API of the controller library: `FlightController`.

One control step (``controllers.md``, ``model.md`` II.28–II.29):

    x, y, z laws → U_x, U_y, U_z → II.29 → φ_d, θ_d (+ ψ_d) → command filter (φ_d, θ_d and their
    first two derivatives) → either an attitude target (quaternion, body-rate feed-forward,
    thrust U_z) — ``output="attitude"`` — or the φ, θ, ψ laws → torques [l U_φ, l U_θ, U_ψ] —
    ``output="torque"``.

On the attitude-only test rig (chapter III) the `Reference` carries the attitude and only the
three attitude laws run (torque output, thrust held at the nominal weight).

The numeric core is the pure `cascade_step(config, state, t, vehicle_state, reference)`
(`cascade_core`, over the configuration and memory of `cascade_state` and the kernels of
`cascade_kernels`); `FlightController` is the thin stateful shell around it. Switching law in
flight is bumpless (`switching`): the new law starts from the current signals and the previous
command, and the command cross-fades from the old law (still running) to the new one, so thrust,
attitude and torque continue without a jump. Call `warm_up` at start so the first real tick
does not compile or load the kernels.

Sample time: every step integrates over the actual interval since the previous state, from the
timestamps ``t`` it is given (`step_interval`), not over the nominal 1/rate_hz: the laws'
integrators and adaptation, FOBC's and NNFOBC's Oustaloup sections (re-discretised at that
interval, ``fractional.FractionalOperator.at``) and the command filter (its exact
discretisation at that interval, `CascadeConfig.attitude_filter_at`). So a state stream slower
than the nominal rate, or jittery, is still controlled as designed; the controller reports the
achieved rate (`FlightController.achieved_rate_hz`, `FlightController.rate_below_nominal`).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from fcservice.control import command_filter
from fcservice.control.cascade_core import cascade_step
from fcservice.control.cascade_state import (
    INTERVAL_BOUNDS,
    INTERVAL_RESOLUTION,
    OUTPUTS,
    RATE_AVERAGING,
    RATE_MARGIN,
    CascadeConfig,
    CascadeState,
    ControllerConfigError,
    Transfer,
    initial_cascade_state,
    step_interval,
)
from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_module, preset_gains
from fcservice.control.subsystems import AXES
from fcservice.control.switching import switched, transfer_weight
from fcservice.control.types import Command, ControlInputError, Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle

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
            raise ControllerConfigError(f"transfer_time must be > 0 s, got {transfer_time!r}")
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
        return (
            state.intervals >= RATE_AVERAGING
            and state.mean_interval is not None
            and state.mean_interval * RATE_MARGIN > self._config.dt
        )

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

    def switch(
        self, law: str, preset: str | None = None, gains: Any = None, immediate: bool = False, previous_u: Any = None
    ) -> None:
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
    hover = VehicleState(
        position=np.zeros(3), velocity=np.zeros(3), quaternion=np.array([1.0, 0.0, 0.0, 0.0]), body_rates=np.zeros(3)
    )
    free_flight, rig = Reference(position=np.zeros(3)), Reference(attitude=np.zeros(3))
    for law in laws:
        for output in outputs:
            for reference in (free_flight, rig) if output == "torque" else (free_flight,):
                controller = FlightController(law=law, output=output, vehicle=NominalVehicle())
                for k in range(3):  # a law's first step starts its state; the later ones run on it
                    controller.update(k * controller.config.dt, hover, reference)
