"""The law's lifecycle in flight, and the divergence guard: the one path that switches a law.

`Supervisor.step(t, state, reference, store)` runs one control step and returns the command to
fly and what happened, as data (`LawSwitched`, `GainsRefused`, `GuardTookOver`). Whatever asks
for another law — a ground station's PARAM_SET (the shell has already put it in the parameter
store), or the guard finding the law diverging — the switch is made here, in `_switch`, and
nowhere else. The shell turns the events into words, STATUSTEXT, PARAM_VALUE and run.json.

What a step does, in order:

1. the store's FC_CTRL, preset or that law's gains differ from what the controller was built
   from → switch bumplessly (gains the law refuses, each in its declared range: say so and fly
   on with the old ones);
2. the controller's step;
3. the guard (`fcservice.control.divergence`, limits from FC_GUARD_*), re-armed whenever the
   controller's configuration changes: a diverging law hands the vehicle to `FALLBACK_LAW` at
   once (no cross-fade: that would keep mixing in the diverging law), from the last command the
   guard found good, and this tick flies the fallback's command. The event carries FC_CTRL's
   new value; the shell writes it into the store, so the next step finds nothing to switch.

No I/O and no clock: the times are the vehicle's; the controller is the only memory besides the
guard's state. `ControlInputError` from the law goes to the caller (the tick is skipped).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from fcservice.control.cascade import FlightController
from fcservice.control.divergence import DivergenceGuard, Verdict
from fcservice.control.laws import PRESETS, law_id, law_name, preset_gains
from fcservice.control.types import Command, Reference, VehicleState
from fcservice.service.params import ParamStore, gain_values, guard_limits, service_vehicle
from fcservice.setpoint import OUTPUTS

__all__ = ["FALLBACK_LAW", "Supervisor", "LawSwitched", "GainsRefused", "GuardTookOver", "Event"]

#: The law a diverging one hands the vehicle to (never guarded itself: there is nothing behind it).
FALLBACK_LAW = "pid"


@dataclass(frozen=True)
class LawSwitched:
    """The law in command changed (`cause`: who asked)."""

    law: str
    previous: str
    cause: Literal["parameter", "guard"]


@dataclass(frozen=True)
class GainsRefused:
    """Gains each in range but refused together by the law; `law` flies on with its old ones."""

    law: str
    reason: str


@dataclass(frozen=True)
class GuardTookOver:
    """The guard found `law` diverging; `fallback` flies from this tick, FC_CTRL = `fc_ctrl`."""

    law: str
    fallback: str
    verdict: Verdict
    fc_ctrl: int

    def record(self) -> dict[str, Any]:
        """What run.json keeps of it."""
        return {**dataclasses.asdict(self.verdict), "law": self.law, "fallback": self.fallback}


Event = LawSwitched | GainsRefused | GuardTookOver

_BuildKey = tuple[str, int, tuple[float, ...]]


def _build_key(store: ParamStore) -> _BuildKey:
    """What a controller is built from: law, preset and that law's gain values."""
    law = law_name(int(store["FC_CTRL"]))
    return law, int(store["FC_PRESET"]), gain_values(store, law)


def _gains(store: ParamStore, law: str) -> Any:
    return store.gains(law, preset_gains(law, PRESETS[int(store["FC_PRESET"])], service_vehicle(store)))


class Supervisor:
    """One flight's controller and guard (built from the store when the flight needs a law)."""

    def __init__(self, store: ParamStore, gimbal: bool = False) -> None:
        output = "torque" if gimbal else OUTPUTS[int(store["FC_OUTPUT"])]
        law = law_name(int(store["FC_CTRL"]))
        self.vehicle = service_vehicle(store)
        self.controller = FlightController(
            law=law, output=output, rate_hz=float(store["FC_RATE_HZ"]), vehicle=self.vehicle, gains=_gains(store, law)
        )
        self._built_from = _build_key(store)
        self._store = store
        self._guard = DivergenceGuard(guard_limits(store))
        self.fallbacks: list[GuardTookOver] = []

    @property
    def law(self) -> str:
        return self.controller.law

    def step(
        self, t: float, state: VehicleState, reference: Reference, store: ParamStore
    ) -> tuple[Command, tuple[Event, ...]]:
        """The command for this tick and what happened (module docstring)."""
        events: list[Event] = []
        if store is not self._store:
            self._store = store
            self._guard.limits = guard_limits(store)
            key = _build_key(store)
            if key != self._built_from:
                self._built_from = key
                event = self._switch(key[0], store, "parameter")
                if event is not None:
                    events.append(event)
        command = self.controller.update(t, state, reference)
        verdict = self._check(t, state, reference, command)
        if verdict is not None:
            diverged = self.controller.law
            self._switch(FALLBACK_LAW, store, "guard")
            takeover = GuardTookOver(diverged, FALLBACK_LAW, verdict, law_id(FALLBACK_LAW))
            self.fallbacks.append(takeover)
            # the store will say FC_CTRL = fallback: built from it already, nothing to switch next
            self._built_from = (FALLBACK_LAW, self._built_from[1], gain_values(store, FALLBACK_LAW))
            events.append(takeover)
            command = self.controller.update(t, state, reference)
        return command, tuple(events)

    def _switch(self, law: str, store: ParamStore, cause: Literal["parameter", "guard"]) -> Event | None:
        """The one place a law changes (to `law` with its gains in `store`): bumplessly when
        asked, at once when the guard takes over."""
        previous = self.controller.law
        try:
            gains = _gains(store, law)
            if cause == "guard":
                self.controller.switch(law, gains=gains, immediate=True, previous_u=self._guard.good_u)
            else:
                self.controller.switch(law, gains=gains)
        except ValueError as exc:  # GainError: values each in range, together refused by the law
            return GainsRefused(previous, str(exc))
        return LawSwitched(law, previous, cause) if law != previous else None

    def _check(self, t: float, state: VehicleState, reference: Reference, command: Command) -> Verdict | None:
        if self.controller.law == FALLBACK_LAW:  # nothing behind it to take over
            return None
        return self._guard.check(self.controller.config, t, state, reference, command)
