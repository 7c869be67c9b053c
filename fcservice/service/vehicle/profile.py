"""The autopilot profile: everything the service does differently per autopilot, as one interface.

A profile answers, without I/O: which streams to ask for and at what interval, how to ask for
the offboard mode and how to see from HEARTBEAT that it was entered, which message carries the
state and how it decodes, how a `fcservice.setpoint.Setpoint` becomes the autopilot's setpoint
message (its type_mask: what the autopilot treats as feed-forward), what the autopilot supports
(torque setpoints, scenario disturbances), and its landing and disarm rules.

`profile_for(autopilot)` picks one from HEARTBEAT's autopilot field; `PROFILES` lists them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from fcservice.control.types import Reference, VehicleState
from fcservice.setpoint import Setpoint

__all__ = ["AutopilotProfile", "LandingRules", "Support", "PROFILES", "profile_for", "NoProfileError"]


class NoProfileError(LookupError):
    """HEARTBEAT names an autopilot the service has no profile for."""


@dataclass(frozen=True)
class Support:
    """Whether the autopilot can do something: True, False, or None while it cannot be told yet;
    `why` says how that was decided, for the user."""

    able: bool | None
    why: str


@dataclass(frozen=True)
class LandingRules:
    """How a landing ends (vehicle seconds; retries bounded).

    touchdown_hold: the vehicle has stopped descending this long (the descent reference below
    the ground), or the autopilot says landed → thrust to its minimum. landed_timeout: how long
    the autopilot may take to report landed after that. disarm_retry / disarm_attempts: a
    refused disarm is asked again this often, this many times. handover_timeout: after handing
    the landing to the autopilot (NAV_LAND), how long it may take to disarm.
    """

    touchdown_hold: float = 0.5
    landed_timeout: float = 15.0
    disarm_retry: float = 1.0
    disarm_attempts: int = 10
    handover_timeout: float = 60.0


class AutopilotProfile(Protocol):
    """What the service needs to know of an autopilot (module docstring)."""

    name: str
    #: The message carrying the vehicle's state.
    state_message: str
    landing: LandingRules

    def message_intervals(self, rate_hz: int) -> tuple[tuple[int, float], ...]:
        """(message id, interval [µs]; −1: off) to ask for, the state at the control rate."""

    def offboard_command(self) -> tuple[int, tuple[float, ...]]:
        """The COMMAND_LONG (command, params) that asks for the offboard mode."""

    def hold_command(self) -> tuple[int, tuple[float, ...]]:
        """The COMMAND_LONG (command, params) that asks for the autopilot's own hold mode."""

    def in_offboard(self, custom_mode: int) -> bool:
        """HEARTBEAT's custom mode says the autopilot is in the offboard mode."""

    def state_from(self, msg: Any) -> tuple[float, VehicleState]:
        """(vehicle time [s], state NWU/FLU) of a `state_message`; ValueError when invalid."""

    def setpoint_message(self, mav: Any, setpoint: Setpoint, target: tuple[int, int], time_s: float) -> Any:
        """The setpoint message of `setpoint` (frames converted, type_mask per autopilot)."""

    def position_target_message(self, mav: Any, reference: Reference, target: tuple[int, int],
                                time_s: float) -> Any:
        """The autopilot's own position controller asked to fly `reference` (NWU; position,
        velocity, acceleration, yaw): the baseline the laws are compared with."""

    def idle_message(self, mav: Any, torque_output: bool, yaw: float, target: tuple[int, int],
                     time_s: float) -> Any:
        """A level, minimum-thrust setpoint that keeps the offboard stream alive on the ground."""

    def torque_support(self, capabilities: int | None) -> Support:
        """Whether the autopilot takes torque setpoints (from AUTOPILOT_VERSION.capabilities)."""

    def landed(self, landed_state: int) -> bool | None:
        """EXTENDED_SYS_STATE's landed state: True landed, False not, None not reported."""

    def disarm_params(self, forced: bool) -> tuple[float, ...]:
        """MAV_CMD_COMPONENT_ARM_DISARM params to disarm (`forced`: even when not landed)."""


def _px4() -> AutopilotProfile:
    from fcservice.service.vehicle.px4 import PX4

    return PX4()


#: HEARTBEAT.autopilot → the profile flying it (an ArduPilot profile registers MAV_AUTOPILOT_ARDUPILOTMEGA).
PROFILES: dict[int, Callable[[], AutopilotProfile]] = {12: _px4}  # MAV_AUTOPILOT_PX4


def profile_for(autopilot: int) -> AutopilotProfile:
    """The profile for HEARTBEAT's autopilot field; NoProfileError when there is none."""
    try:
        return PROFILES[autopilot]()
    except KeyError:
        from pymavlink.dialects.v20 import common as mavlink

        name = mavlink.enums["MAV_AUTOPILOT"].get(autopilot)
        raise NoProfileError(f"the vehicle's autopilot is {name.name if name else autopilot}: "
                             "the service has no profile for it (it flies PX4)") from None
