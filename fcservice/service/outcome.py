"""How a flight ends, as data: the mission's exceptions, the result they leave in run.json, and
the exit code of that result. Pure: the shell says it, and acts on `Ending.leave_safely`."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "VehicleLost",
    "FlightAborted",
    "NoVehicle",
    "OutputRefused",
    "OffboardLeft",
    "StateLost",
    "Ending",
    "ending_of",
    "exit_code",
]


class VehicleLost(Exception):
    """The vehicle's heartbeat stopped; the mission restarts when it is back."""


class FlightAborted(Exception):
    """The vehicle refused a step of the flow (a command NACKed or never acknowledged)."""


class NoVehicle(FlightAborted):
    """No heartbeat within the connect time-out."""


class OutputRefused(FlightAborted):
    """The vehicle cannot take the setpoint type asked for (a user's choice: exit 2)."""


class OffboardLeft(FlightAborted):
    """The autopilot left offboard by itself mid-flight (its failsafe, a pilot): the vehicle is
    the autopilot's now, so the service stops its output and asks nothing more of it."""


class StateLost(FlightAborted):
    """The vehicle's state stream stopped while it still talks: the laws fly blind, so the
    flight ends and the autopilot, which still has its estimate, lands the vehicle."""


@dataclass(frozen=True)
class Ending:
    """A flight the mission could not finish: what to say, run.json's result, and whether the
    service still asks the autopilot to land (not when the autopilot has taken the vehicle)."""

    said: str
    result: str
    leave_safely: bool


def ending_of(exc: FlightAborted | TimeoutError) -> Ending:
    """The ending of a mission that raised `exc` (a step refused, or a wait that timed out)."""
    reason = str(exc) or "a step of the flow timed out"
    kind = "refused" if isinstance(exc, OutputRefused) else "no vehicle" if isinstance(exc, NoVehicle) else "aborted"
    said = f"flight {'refused' if kind == 'refused' else 'aborted'}: {reason}"
    return Ending(said, f"{kind}: {reason}", leave_safely=not isinstance(exc, OffboardLeft))


def exit_code(result: str) -> int:
    """0: landed, or stopped on request after flying and left safe; 2: the vehicle cannot take
    what the user asked for; 1: anything else (aborted, nothing flown)."""
    if result in ("landed", "stopped"):
        return 0
    return 2 if result.startswith("refused:") else 1
