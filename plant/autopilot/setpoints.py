"""Offboard setpoints: what the autopilot core accepts, and their validation at the MAVLink boundary.

Three kinds of setpoint drive :class:`plant.autopilot.core.AutopilotCore`:

- :class:`AttitudeSetpoint` — **attitude mode** (SET_ATTITUDE_TARGET, #82), tracked by the
  inner attitude/rate loop;
- :class:`TorqueSetpoint` — **torque mode** (SET_ACTUATOR_CONTROL_TARGET, #139, group 0),
  straight to the mixer;
- :class:`PositionSetpoint` — the autopilot's own position control: hold / takeoff / land,
  and position targets (SET_POSITION_TARGET_LOCAL_NED, #84) with velocity and acceleration
  feed-forward, as PX4's OFFBOARD and ArduCopter's GUIDED follow them.

Inside, everything is in the project's frames (NWU world, FLU body); the ``*_from_mavlink``
functions are the only place where MAVLink's NED/FRD values come in, converted by
:mod:`plant.frames`. The shell guards, the core trusts: an invalid setpoint raises
:class:`InvalidSetpoint` here and never reaches the physics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from plant import frames

__all__ = [
    "ATTITUDE_IGNORE",
    "AttitudeSetpoint",
    "InvalidSetpoint",
    "PositionSetpoint",
    "QUATERNION_TOLERANCE",
    "RATE_IGNORE",
    "THROTTLE_IGNORE",
    "TorqueSetpoint",
    "attitude_setpoint_from_mavlink",
    "position_setpoint_from_mavlink",
    "torque_setpoint_from_mavlink",
]

RATE_IGNORE = (1, 2, 4)  # ATTITUDE_TARGET_TYPEMASK_BODY_{ROLL,PITCH,YAW}_RATE_IGNORE
THROTTLE_IGNORE = 64
ATTITUDE_IGNORE = 128
QUATERNION_TOLERANCE = 1e-3  # |‖q‖ − 1| above this is a broken sender, not rounding
# POSITION_TARGET_TYPEMASK: bits 0-2 x/y/z ignored, 3-5 vx/vy/vz, 6-8 afx/afy/afz, 9 force
# (not flown: acceleration, never force), 10 yaw, 11 yaw rate
POSITION_IGNORE = (1, 2, 4)
VELOCITY_IGNORE = (8, 16, 32)
ACCELERATION_IGNORE = (64, 128, 256)
FORCE_SETPOINT = 512
YAW_IGNORE = 1024
_ZERO3 = (0.0, 0.0, 0.0)


class InvalidSetpoint(ValueError):
    """A setpoint that must not reach the physics; the message says why (it goes to STATUSTEXT)."""


@dataclass(frozen=True)
class AttitudeSetpoint:
    """Attitude mode: desired attitude, normalised thrust, body-rate feed-forward.

    Attributes
    ----------
    q_nwu_flu
        Desired attitude, unit quaternion (w, x, y, z) body FLU → world NWU.
    thrust_norm
        Collective thrust U_z / U_z,max in [0, 1].
    body_rates_ff
        Body rates (p, q, r) FLU [rad/s]: a feed-forward added to the attitude loop's output,
        or, when ``rates_only``, the rate setpoint itself.
    rates_only
        The attitude is ignored (type_mask bit 128): the rate loop tracks ``body_rates_ff``.
    """

    q_nwu_flu: tuple[float, float, float, float]
    thrust_norm: float
    body_rates_ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rates_only: bool = False


@dataclass(frozen=True)
class TorqueSetpoint:
    """Torque mode: body torques normalised by the vehicle's maximum torques, and thrust.

    Attributes
    ----------
    torque_norm
        (τx, τy, τz) FLU divided by ``VehicleParams.torque_max``, each in [−1, 1].
    thrust_norm
        Collective thrust U_z / U_z,max in [0, 1].
    """

    torque_norm: tuple[float, float, float]
    thrust_norm: float


@dataclass(frozen=True)
class PositionSetpoint:
    """The autopilot's own position control: hold or follow a point, or move vertically at a speed.

    Attributes
    ----------
    position_nwu
        Point to hold [m]; with ``vertical_speed`` set only its x, y are held.
    yaw
        Heading to hold [rad] (NWU, ψ).
    vertical_speed
        Climb (+) or descent (−) rate [m/s] instead of holding the height, or None.
    velocity_nwu, acceleration_nwu
        Feed-forward of a moving target [m/s, m/s²] (a trajectory's derivatives).
    held
        Per axis, whether the position is held; an axis not held follows the velocity
        feed-forward alone (a target with only a velocity on it).
    """

    position_nwu: tuple[float, float, float]
    yaw: float
    vertical_speed: float | None = None
    velocity_nwu: tuple[float, float, float] = _ZERO3
    acceleration_nwu: tuple[float, float, float] = _ZERO3
    held: tuple[bool, bool, bool] = (True, True, True)


class _AttitudeTargetFields(Protocol):
    target_system: int
    target_component: int
    type_mask: int
    q: Sequence[float]
    body_roll_rate: float
    body_pitch_rate: float
    body_yaw_rate: float
    thrust: float


class _PositionTargetFields(Protocol):
    target_system: int
    target_component: int
    coordinate_frame: int
    type_mask: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    afx: float
    afy: float
    afz: float
    yaw: float


class _ActuatorControlFields(Protocol):
    target_system: int
    target_component: int
    group_mlx: int
    controls: Sequence[float]


def _check_target(
    msg: _AttitudeTargetFields | _ActuatorControlFields | _PositionTargetFields, system: int, component: int
) -> None:
    if msg.target_system != system or msg.target_component not in (component, 0):
        raise InvalidSetpoint(f"setpoint for {msg.target_system}/{msg.target_component}, this is {system}/{component}")


def _finite(values: Sequence[float], what: str) -> tuple[float, ...]:
    # Python floats, not an array: a setpoint is a handful of numbers, checked every period.
    floats = tuple(map(float, values))
    if not all(map(math.isfinite, floats)):
        raise InvalidSetpoint(f"{what} is not finite: {list(floats)}")
    return floats


def attitude_setpoint_from_mavlink(
    msg: _AttitudeTargetFields,
    system: int,
    component: int,
    previous: AttitudeSetpoint | None,
) -> AttitudeSetpoint:
    """Validate and convert a SET_ATTITUDE_TARGET into an :class:`AttitudeSetpoint`.

    ``previous`` supplies what type_mask says to ignore (attitude, thrust); with none, the
    attitude falls back to level and the thrust to 0. Ignored rates are zero.

    Raises
    ------
    InvalidSetpoint
        Wrong target, a NaN/Inf, a quaternion off unit length by > 1e-3, thrust outside [0, 1],
        or everything ignored.
    """
    _check_target(msg, system, component)
    mask = int(msg.type_mask)
    rates_frd = _finite((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), "body rate")
    rates_frd = tuple(0.0 if mask & bit else rate for rate, bit in zip(rates_frd, RATE_IGNORE, strict=True))
    rates_only = bool(mask & ATTITUDE_IGNORE)
    if rates_only and all(mask & bit for bit in RATE_IGNORE):
        raise InvalidSetpoint("type_mask ignores both the attitude and every body rate")
    if mask & THROTTLE_IGNORE:
        thrust = previous.thrust_norm if previous is not None else 0.0
    else:
        thrust = _finite((msg.thrust,), "thrust")[0]
        if not 0.0 <= thrust <= 1.0:
            raise InvalidSetpoint(f"thrust {thrust:g} outside 0..1")
    if rates_only:
        q = previous.q_nwu_flu if previous is not None else (1.0, 0.0, 0.0, 0.0)
    else:
        q_ned_frd = _finite(msg.q, "quaternion")
        norm = math.hypot(*q_ned_frd)
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            raise InvalidSetpoint(f"quaternion norm {norm:.4g} is not 1")
        q = tuple(frames.quat_normalize(frames.quat_ned_frd_to_nwu_flu(q_ned_frd)).tolist())
    return AttitudeSetpoint(
        q_nwu_flu=q,
        thrust_norm=thrust,
        body_rates_ff=tuple(frames.frd_to_flu(rates_frd).tolist()),
        rates_only=rates_only,
    )


def position_setpoint_from_mavlink(
    msg: _PositionTargetFields,
    system: int,
    component: int,
    position_nwu: Sequence[float],
    yaw: float,
) -> PositionSetpoint:
    """Validate and convert a SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) into a :class:`PositionSetpoint`.

    type_mask is honoured per field: an ignored position axis is not held (it follows its
    velocity, if any), an ignored velocity or acceleration is no feed-forward, an ignored yaw
    keeps ``yaw``; ``position_nwu`` (where the vehicle is) fills the ignored position axes.

    Raises
    ------
    InvalidSetpoint
        Wrong target or frame, a force setpoint, NaN/Inf in a field used, or everything ignored.
    """
    _check_target(msg, system, component)
    if msg.coordinate_frame != 1:  # MAV_FRAME_LOCAL_NED; offsets and body frames are not flown
        raise InvalidSetpoint(f"position target frame {msg.coordinate_frame} is not supported (only LOCAL_NED, 1)")
    mask = int(msg.type_mask)
    if mask & FORCE_SETPOINT:
        raise InvalidSetpoint("position target with a force setpoint (type_mask bit 9) is not supported")

    def used(values: tuple[float, float, float], bits: tuple[int, int, int], what: str) -> tuple[float, ...]:
        kept = tuple(0.0 if mask & bit else value for value, bit in zip(values, bits, strict=True))
        return _finite(kept, what)

    x_held, y_held, z_held = (not mask & bit for bit in POSITION_IGNORE)
    held = (x_held, y_held, z_held)
    moving = any(not mask & bit for bit in VELOCITY_IGNORE + ACCELERATION_IGNORE)
    if not any(held) and not moving:
        raise InvalidSetpoint("type_mask ignores the position, the velocity and the acceleration")
    position = frames.ned_to_nwu(used((msg.x, msg.y, msg.z), POSITION_IGNORE, "position")).tolist()
    position = [p if keep else float(here) for p, keep, here in zip(position, held, position_nwu, strict=True)]
    velocity = frames.ned_to_nwu(used((msg.vx, msg.vy, msg.vz), VELOCITY_IGNORE, "velocity")).tolist()
    acceleration = frames.ned_to_nwu(used((msg.afx, msg.afy, msg.afz), ACCELERATION_IGNORE, "acceleration")).tolist()
    heading = yaw if mask & YAW_IGNORE else float(frames.euler_ned_to_nwu([0.0, 0.0, _finite((msg.yaw,), "yaw")[0]])[2])
    return PositionSetpoint(
        position_nwu=tuple(position),
        yaw=float(heading),
        velocity_nwu=tuple(velocity),
        acceleration_nwu=tuple(acceleration),
        held=held,
    )


def torque_setpoint_from_mavlink(msg: _ActuatorControlFields, system: int, component: int) -> TorqueSetpoint:
    """Validate and convert a SET_ACTUATOR_CONTROL_TARGET (group 0) into a :class:`TorqueSetpoint`.

    controls[0..2] are roll, pitch, yaw torques (FRD) in −1..1, controls[3] thrust in 0..1;
    controls[4..7] must be finite and are unused.

    Raises
    ------
    InvalidSetpoint
        Wrong target or group, a NaN/Inf, or a value out of range.
    """
    _check_target(msg, system, component)
    if msg.group_mlx != 0:
        raise InvalidSetpoint(f"actuator control group {msg.group_mlx} is not supported (only 0)")
    controls = _finite(msg.controls, "actuator control")
    torque_frd, thrust = controls[:3], controls[3]
    if any(abs(v) > 1.0 for v in torque_frd):
        raise InvalidSetpoint(f"normalised torque {list(torque_frd)} outside -1..1")
    if not 0.0 <= thrust <= 1.0:
        raise InvalidSetpoint(f"thrust {thrust:g} outside 0..1")
    torque_flu = frames.frd_to_flu(torque_frd)
    return TorqueSetpoint(torque_norm=tuple(torque_flu.tolist()), thrust_norm=thrust)
