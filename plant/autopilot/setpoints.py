"""Offboard setpoints: what the autopilot core accepts, and their validation at the MAVLink boundary.

Three kinds of setpoint drive :class:`plant.autopilot.core.AutopilotCore`:

- :class:`AttitudeSetpoint` — **attitude mode** (SET_ATTITUDE_TARGET, #82), tracked by the
  inner attitude/rate loop;
- :class:`TorqueSetpoint` — **torque mode** (SET_ACTUATOR_CONTROL_TARGET, #139, group 0),
  straight to the mixer;
- :class:`PositionSetpoint` — the autopilot's own position hold / takeoff / land.

Inside, everything is in the project's frames (NWU world, FLU body); the ``*_from_mavlink``
functions are the only place where MAVLink's NED/FRD values come in, converted by
:mod:`plant.frames`. The shell guards, the core trusts: an invalid setpoint raises
:class:`InvalidSetpoint` here and never reaches the physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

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
    "torque_setpoint_from_mavlink",
]

RATE_IGNORE = (1, 2, 4)  # ATTITUDE_TARGET_TYPEMASK_BODY_{ROLL,PITCH,YAW}_RATE_IGNORE
THROTTLE_IGNORE = 64
ATTITUDE_IGNORE = 128
QUATERNION_TOLERANCE = 1e-3  # |‖q‖ − 1| above this is a broken sender, not rounding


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
    rate_window_s
        PX4's semantics when > 0: the body rates are not a feed-forward but a second rate
        setpoint, which PX4 publishes beside its attitude loop's; the rate loop tracks them for
        this long after the setpoint arrives (until the attitude loop's next output), then the
        attitude loop's rates alone. 0: feed-forward (or ``rates_only``).
    """

    q_nwu_flu: tuple[float, float, float, float]
    thrust_norm: float
    body_rates_ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rates_only: bool = False
    rate_window_s: float = 0.0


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
    """The autopilot's own position control: hold a point, or move vertically at a speed.

    Attributes
    ----------
    position_nwu
        Point to hold [m]; with ``vertical_speed`` set only its x, y are held.
    yaw
        Heading to hold [rad] (NWU, ψ).
    vertical_speed
        Climb (+) or descent (−) rate [m/s] instead of holding the height, or None.
    """

    position_nwu: tuple[float, float, float]
    yaw: float
    vertical_speed: float | None = None


class _AttitudeTargetFields(Protocol):
    target_system: int
    target_component: int
    type_mask: int
    q: Sequence[float]
    body_roll_rate: float
    body_pitch_rate: float
    body_yaw_rate: float
    thrust: float


class _ActuatorControlFields(Protocol):
    target_system: int
    target_component: int
    group_mlx: int
    controls: Sequence[float]


def _check_target(msg: _AttitudeTargetFields | _ActuatorControlFields, system: int, component: int) -> None:
    if msg.target_system != system or msg.target_component not in (component, 0):
        raise InvalidSetpoint(
            f"setpoint for {msg.target_system}/{msg.target_component}, this is {system}/{component}")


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
    rate_window_s: float = 0.0,
) -> AttitudeSetpoint:
    """Validate and convert a SET_ATTITUDE_TARGET into an :class:`AttitudeSetpoint`.

    ``previous`` supplies what type_mask says to ignore (attitude, thrust); with none, the
    attitude falls back to level and the thrust to 0. Ignored rates are zero. With
    ``rate_window_s`` > 0 rates that are not ignored are PX4's second rate setpoint
    (:attr:`AttitudeSetpoint.rate_window_s`), not a feed-forward.

    Raises
    ------
    InvalidSetpoint
        Wrong target, a NaN/Inf, a quaternion off unit length by > 1e-3, thrust outside [0, 1],
        or everything ignored.
    """
    _check_target(msg, system, component)
    mask = int(msg.type_mask)
    rates_frd = _finite((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), "body rate")
    rates_frd = tuple(0.0 if mask & bit else rate for rate, bit in zip(rates_frd, RATE_IGNORE))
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
        q_nwu_flu=q,  # type: ignore[arg-type]
        thrust_norm=thrust,
        body_rates_ff=tuple(frames.frd_to_flu(rates_frd).tolist()),  # type: ignore[arg-type]
        rates_only=rates_only,
        rate_window_s=rate_window_s if not rates_only and not all(mask & bit for bit in RATE_IGNORE) else 0.0,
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
    return TorqueSetpoint(torque_norm=tuple(torque_flu.tolist()), thrust_norm=thrust)  # type: ignore[arg-type]
