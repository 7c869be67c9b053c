"""COMMAND_LONG / COMMAND_INT and SET_MODE: the MAV_RESULT of each command, per dialect.

Wiring only: arming and mode changes are :mod:`plant.autopilot.modes`' rules, ArduCopter's
differences :mod:`plant.autopilot.ardupilot`'s; this decodes the command's parameters, asks
the rule and turns its outcome into the result the command is acked with.
"""

from __future__ import annotations

import enum
import math

from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot import ardupilot, telemetry
from plant.autopilot import modes as mode_rules
from plant.autopilot.fidelity import TORQUE_EXTENSION
from plant.autopilot.modes import Mode
from plant.autopilot.streams import Channel
from plant.autopilot.vehicle import Vehicle
from plant.scenario import scenario_names

__all__ = ["Result", "command_result", "mode_from_set_mode", "requested_message", "whole"]


class Result(enum.IntEnum):
    """MAV_RESULT, the answer in COMMAND_ACK."""

    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED


def whole(value: float, unused: int = 0) -> int:
    """A COMMAND_LONG parameter as an integer; NaN (how MAVSDK marks an unused one) is ``unused``."""
    return int(round(value)) if math.isfinite(value) else unused


def command_result(vehicle: Vehicle, channel: Channel, msg: mavlink.MAVLink_message) -> int:
    """Carry out a command from ``channel`` and say how it went (a MAV_RESULT)."""
    result = _copter_command_result(vehicle, msg) if vehicle.fidelity.ardupilot else None
    return _command_result(vehicle, channel, msg) if result is None else result


def requested_message(msg: mavlink.MAVLink_message) -> int | None:
    """The message an accepted command asks to be sent back (REQUEST_MESSAGE, capabilities), if any."""
    if msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
        return whole(msg.param1, -1)
    if msg.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return int(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    return None


def mode_from_set_mode(vehicle: Vehicle, msg: mavlink.MAVLink_message) -> None:
    """SET_MODE (never acked, on either autopilot): its custom mode requested."""
    if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        _request_mode(
            vehicle,
            ardupilot.copter_mode(msg.custom_mode)[0]
            if vehicle.fidelity.ardupilot
            else mode_rules.decode_custom_mode(msg.custom_mode),
        )


def _request_mode(vehicle: Vehicle, mode: Mode | None) -> int:
    if mode is None:
        return Result.DENIED  # a mode the plant does not fly
    new, outcome = mode_rules.request_mode(
        vehicle.modes, mode, vehicle.core.state.t, vehicle.fidelity.offboard_needs_stream_disarmed
    )
    return Result.ACCEPTED if vehicle.apply(new, outcome) else Result.TEMPORARILY_REJECTED


def _copter_command_result(vehicle: Vehicle, msg: mavlink.MAVLink_message) -> int | None:
    """ArduCopter's answer where it differs from PX4's (None: the same handling)."""
    command, now = msg.command, vehicle.core.state.t
    if command == mavlink.MAV_CMD_DO_SET_MODE:
        mode, text = ardupilot.copter_mode(whole(msg.param2, -1))
        if mode is None:
            vehicle.say(mavlink.MAV_SEVERITY_WARNING, text)
            return Result.FAILED
        return _request_mode(vehicle, mode)
    if (
        command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        and whole(msg.param1) == 1
        and not vehicle.modes.armed
        and not ardupilot.arming_ready(
            now, int(vehicle.values["ARMING_SKIPCHK"]) == -1, float(vehicle.values["SIM_EKF_READY_S"])
        )
    ):
        vehicle.say(mavlink.MAV_SEVERITY_CRITICAL, ardupilot.ARM_NOT_READY_TEXT)
        return Result.FAILED
    if command == mavlink.MAV_CMD_NAV_TAKEOFF:  # GUIDED, armed, on the ground: climb by param7
        if vehicle.modes.mode is not Mode.GUIDED or not vehicle.modes.armed or not vehicle.landed:
            return Result.FAILED
        vehicle.take_off_to(max(msg.param7, 0.5))
        return Result.ACCEPTED
    if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and whole(msg.param1, -1) == mavlink.MAVLINK_MSG_ID_ODOMETRY:
        vehicle.say(mavlink.MAV_SEVERITY_INFO, ardupilot.NO_SUCH_STREAM_TEXT.format(mavlink.MAVLINK_MSG_ID_ODOMETRY))
        return Result.DENIED
    return None


def _command_result(vehicle: Vehicle, channel: Channel, msg: mavlink.MAVLink_message) -> int:
    command = msg.command
    now = vehicle.core.state.t
    if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        px4 = vehicle.fidelity.name == "px4"
        new, outcome = mode_rules.request_arm(
            vehicle.modes,
            whole(msg.param1) == 1,
            whole(msg.param2) == mode_rules.FORCE_DISARM_MAGIC,
            vehicle.landed,
            now,
            mode_rules.ARM_DENIED_PX4 if px4 else mode_rules.ARM_DENIED_NO_STREAM,
        )
        return Result.ACCEPTED if vehicle.apply(new, outcome) else vehicle.fidelity.refused_result
    if command == mavlink.MAV_CMD_DO_SET_MODE:
        if not whole(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result.DENIED
        main, sub = whole(msg.param2) & 0xFF, whole(msg.param3) & 0xFF
        return _request_mode(vehicle, mode_rules.decode_custom_mode((main << 16) | (sub << 24)))
    if command == mavlink.MAV_CMD_NAV_TAKEOFF:
        if not vehicle.landed:
            return Result.DENIED
        return _request_mode(vehicle, Mode.AUTO_TAKEOFF)
    if command == mavlink.MAV_CMD_NAV_LAND:
        if not vehicle.modes.armed:
            return Result.DENIED
        return _request_mode(vehicle, Mode.AUTO_LAND)
    if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
        taken = channel.set_interval(whole(msg.param1, -1), msg.param2, vehicle)
        return Result.ACCEPTED if taken else Result.DENIED
    if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
        wanted = whole(msg.param1, -1)
        known = wanted in telemetry.ENCODERS or wanted in (
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT,
        )
        return Result.ACCEPTED if known else Result.DENIED
    if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return Result.ACCEPTED
    if command == mavlink.MAV_CMD_USER_1 and TORQUE_EXTENSION in vehicle.extensions:
        return _start_scenario(vehicle, msg.param1)
    return Result.UNSUPPORTED


def _start_scenario(vehicle: Vehicle, index_value: float) -> int:
    """MAV_CMD_USER_1: scenario time 0 is now; param1 the catalogue index (−1: keep)."""
    count = len(scenario_names())
    index = whole(index_value, -2)
    if not -1 <= index < count:
        vehicle.say(mavlink.MAV_SEVERITY_WARNING, f"Scenario index {index_value:g} is not in 0..{count - 1}")
        return Result.DENIED
    return Result.ACCEPTED if vehicle.start_scenario(index) else Result.DENIED
