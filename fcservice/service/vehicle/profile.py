"""The autopilot profile: everything the service does differently per autopilot, as one interface.

A profile answers, without I/O: which streams to ask for and at what interval, how to ask for
the offboard mode and how to see from HEARTBEAT that it was entered, which message carries the
state and how it decodes, how a `fcservice.setpoint.Setpoint` becomes the autopilot's setpoint
message (its type_mask: what the autopilot treats as feed-forward), what the autopilot supports
(torque setpoints, scenario disturbances), and its landing and disarm rules.

`profile_for(autopilot)` picks one from HEARTBEAT's autopilot field; `PROFILES` lists them,
`profile_named(name)` forces one (`--autopilot`). `ProfileDefaults` holds what an autopilot does
unless its profile says otherwise (PX4's ways: one state message, state within seconds, no
vehicle parameter to check, NAV_LAND for the autopilot's own landing, INT32 parameters bytewise).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from fcservice.control.types import Reference, VehicleState
from fcservice.setpoint import Setpoint
from plant.frames import euler_nwu_to_ned, nwu_to_ned

__all__ = [
    "AutopilotProfile",
    "LandingRules",
    "Support",
    "Preparation",
    "ProfileDefaults",
    "PROFILES",
    "PROFILE_NAMES",
    "profile_for",
    "profile_named",
    "NoProfileError",
    "position_target_local_ned",
]


#: How an INT32 parameter travels in a float field: its bytes (PX4) or its number (ArduPilot).
ParamEncoding = Literal["bytewise", "ccast"]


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
    #: the autopilot lands and disarms by itself (`land_command`), as ArduCopter's LAND mode
    #: does; False: the service lands, the autopilot's land detector confirms, the service disarms
    by_autopilot: bool = False


@dataclass(frozen=True)
class Preparation:
    """What the vehicle's parameters (`vehicle_params`) mean for the flight, decided before arming.

    refusal: why the vehicle cannot fly what was asked (the flight is refused: exit 2), else
    None. changes: vehicle parameters to set first (only ever with the user's consent). notes:
    what the user should know (said, and kept in run.json).
    """

    refusal: str | None
    changes: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


class AutopilotProfile(Protocol):
    """What the service needs to know of an autopilot (module docstring)."""

    name: str
    #: The messages carrying the vehicle's state (`state_from` joins them).
    state_messages: frozenset[str]
    #: What the first state waits for, for the user, and for how long [s] at most.
    ready_what: str
    ready_timeout: float
    #: s of vehicle time an arming refusal is asked again (pre-arm checks still running); 0: none.
    arming_patience: float
    #: The vehicle's parameters read before arming (`prepare` decides on them).
    vehicle_params: tuple[str, ...]
    #: How a ground station decoding component 191 by this autopilot reads an INT32.
    param_encoding: ParamEncoding
    #: Thrust of the idle setpoint while the motors spool up, landed, before the law takes off
    #: (0: the autopilot needs no spool-up step); `spooling` switches it on.
    spool_thrust: float
    spooling: bool
    #: The autopilot's own position controller flies (the baseline), not a law: the profile's
    #: offboard mode and take-off may differ for it (set before the offboard mode is asked).
    position_control: bool
    #: The autopilot's own take-off (`takeoff_command`) flies: `position_target_message` sends nothing.
    taking_off: bool
    #: s of vehicle time without a setpoint after which the autopilot's own failsafe flies (read
    #: from the vehicle by `prepare`; None: not known), and what that failsafe does, for the user.
    setpoint_timeout: float | None
    setpoint_failsafe: str
    landing: LandingRules

    def message_intervals(self, rate_hz: int) -> tuple[tuple[int, float], ...]:
        """(message id, interval [µs]; −1: off) to ask for, the state at the control rate."""

    def offboard_command(self) -> tuple[int, tuple[float, ...]]:
        """The COMMAND_LONG (command, params) that asks for the offboard mode."""

    def hold_command(self) -> tuple[int, tuple[float, ...]]:
        """The COMMAND_LONG (command, params) that asks for the autopilot's own hold mode."""

    def land_command(self) -> tuple[int, tuple[float, ...]]:
        """The COMMAND_LONG (command, params) that hands the landing to the autopilot."""

    def in_offboard(self, custom_mode: int) -> bool:
        """HEARTBEAT's custom mode says the autopilot is in the offboard mode."""

    def takeoff_command(self, height: float) -> tuple[int, tuple[float, ...]] | None:
        """The COMMAND_LONG with which the autopilot's own position controller takes off to `height`
        [m above its origin] from the ground, while no setpoint is sent; None: it follows position
        targets from the ground (PX4)."""

    def state_from(self, msg: Any) -> tuple[float, VehicleState] | None:
        """(vehicle time [s], state NWU/FLU) after one of `state_messages`; None while no whole
        state is known yet; ValueError when invalid."""

    def prepare(self, params: Mapping[str, float], model_hover: float, consent: bool) -> Preparation:
        """The flight's preparation from `vehicle_params`' values; `model_hover`: the laws' model's
        hover thrust fraction; `consent`: the user lets the service set the thrust semantics."""

    def setpoint_message(self, mav: Any, setpoint: Setpoint, target: tuple[int, int], time_s: float) -> Any:
        """The setpoint message of `setpoint` (frames converted, type_mask per autopilot)."""

    def position_target_message(self, mav: Any, reference: Reference, target: tuple[int, int], time_s: float) -> Any:
        """The autopilot's own position controller asked to fly `reference` (NWU; position,
        velocity, acceleration, yaw): the baseline the laws are compared with; None: send nothing
        now (the autopilot's own take-off flies)."""

    def idle_message(self, mav: Any, torque_output: bool, yaw: float, target: tuple[int, int], time_s: float) -> Any:
        """A level, minimum-thrust setpoint that keeps the offboard stream alive on the ground;
        None: nothing to send (the offboard mode needs no stream)."""

    def torque_support(self, capabilities: int | None) -> Support:
        """Whether the autopilot takes torque setpoints (from AUTOPILOT_VERSION.capabilities)."""

    def landed(self, landed_state: int) -> bool | None:
        """EXTENDED_SYS_STATE's landed state: True landed, False not, None not reported."""

    def disarm_params(self, forced: bool) -> tuple[float, ...]:
        """MAV_CMD_COMPONENT_ARM_DISARM params to disarm (`forced`: even when not landed)."""

    def param_value(self, carried: float, mav_type: int) -> float:
        """The number a vehicle's PARAM_VALUE float field carries for a parameter of `mav_type`."""

    def param_carried(self, value: float, mav_type: int) -> float:
        """The float field that carries `value` in a PARAM_SET to the vehicle."""


class ProfileDefaults:
    """What an autopilot does unless its profile says otherwise (the module's docstring)."""

    state_messages = frozenset({"ODOMETRY"})
    ready_what = "the vehicle's state"
    ready_timeout = 10.0
    arming_patience = 0.0
    vehicle_params: tuple[str, ...] = ()
    param_encoding: ParamEncoding = "bytewise"
    spool_thrust = 0.0
    spooling = False
    position_control = False
    taking_off = False
    setpoint_timeout: float | None = None
    setpoint_failsafe = "the autopilot's offboard-loss failsafe flew"

    def takeoff_command(self, height: float) -> tuple[int, tuple[float, ...]] | None:
        return None

    def land_command(self) -> tuple[int, tuple[float, ...]]:
        from pymavlink.dialects.v20 import common as mavlink

        return mavlink.MAV_CMD_NAV_LAND, ()

    def prepare(self, params: Mapping[str, float], model_hover: float, consent: bool) -> Preparation:
        return Preparation(None)

    def param_value(self, carried: float, mav_type: int) -> float:
        if mav_type == 6:  # MAV_PARAM_TYPE_INT32, its bytes in the float
            return float(struct.unpack("<i", struct.pack("<f", carried))[0])
        return float(carried)

    def param_carried(self, value: float, mav_type: int) -> float:
        if mav_type == 6:
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return float(value)


def position_target_local_ned(mav: Any, reference: Reference, target: tuple[int, int], time_s: float) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED of `reference` (NWU → LOCAL_NED): position, velocity,
    acceleration, yaw and yaw rate, all used (type_mask 0). PX4's and ArduCopter's position
    controllers both take velocity and acceleration as feed-forward."""
    from pymavlink.dialects.v20 import common as mavlink

    assert reference.position is not None  # free flight: the gimbal rig has no position to fly
    zero = np.zeros(3)
    position = nwu_to_ned(reference.position)
    velocity = nwu_to_ned(zero if reference.velocity is None else reference.velocity)
    acceleration = nwu_to_ned(zero if reference.acceleration is None else reference.acceleration)
    yaw = float(euler_nwu_to_ned([0.0, 0.0, float(reference.yaw)])[2])
    yaw_rate = -float(reference.yaw_rate)  # about up (NWU) → about down (NED)
    return mav.set_position_target_local_ned_encode(
        int(time_s * 1e3),
        *target,
        mavlink.MAV_FRAME_LOCAL_NED,
        0,
        *position.tolist(),
        *velocity.tolist(),
        *acceleration.tolist(),
        yaw,
        yaw_rate,
    )


def _px4() -> AutopilotProfile:
    from fcservice.service.vehicle.px4 import PX4

    return PX4()


def _ardupilot() -> AutopilotProfile:
    from fcservice.service.vehicle.ardupilot import ArduPilot

    return ArduPilot()


#: HEARTBEAT.autopilot → the profile flying it.
PROFILES: dict[int, Callable[[], AutopilotProfile]] = {12: _px4, 3: _ardupilot}  # PX4, ARDUPILOTMEGA
#: `--autopilot` names → HEARTBEAT.autopilot.
PROFILE_NAMES: dict[str, int] = {"px4": 12, "ardupilot": 3}


def profile_named(name: str) -> AutopilotProfile:
    """The profile `--autopilot NAME` forces (one of `PROFILE_NAMES`)."""
    return PROFILES[PROFILE_NAMES[name]]()


def profile_for(autopilot: int) -> AutopilotProfile:
    """The profile for HEARTBEAT's autopilot field; NoProfileError when there is none."""
    try:
        return PROFILES[autopilot]()
    except KeyError:
        from pymavlink.dialects.v20 import common as mavlink

        name = mavlink.enums["MAV_AUTOPILOT"].get(autopilot)
        raise NoProfileError(
            f"the vehicle's autopilot is {name.name if name else autopilot}: "
            "the service has no profile for it (it flies PX4 and ArduPilot)"
        ) from None
