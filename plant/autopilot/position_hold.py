"""The autopilot's own simple position control: its own modes, and position targets.

Hold (the offboard-loss action, POSCTL / AUTO_LOITER), takeoff and land need the vehicle to
fly itself, and a position target (SET_POSITION_TARGET_LOCAL_NED in PX4's OFFBOARD or
ArduCopter's GUIDED) asks it to follow a trajectory. A cascade like PX4's `mc_pos_control`
and ArduCopter's `AC_PosControl`, reduced to what those need: position P (+ the target's
velocity feed-forward) → velocity setpoint (limited) → velocity P (+ the target's
acceleration feed-forward) → acceleration → thrust vector m (a + g ẑ) → attitude with the
thrust axis along it and the held heading, tilt limited → an
:class:`~plant.autopilot.setpoints.AttitudeSetpoint` for the inner loop.

It assumes the nominal vehicle (no integral term): good enough to hold a point after a
failsafe, to land and to follow a smooth trajectory as an autopilot's baseline, not a flight
controller for the thesis's disturbances (which is the point of the comparison).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from plant import frames
from plant.autopilot.setpoints import AttitudeSetpoint, PositionSetpoint
from plant.params import VehicleParams

__all__ = ["PositionHoldGains", "position_hold_setpoint"]


@dataclass(frozen=True)
class PositionHoldGains:
    """Gains and limits (PX4 parameter names in comments)."""

    position_p_xy: float = 0.95  # MPC_XY_P [1/s]
    position_p_z: float = 1.0  # MPC_Z_P [1/s]
    velocity_p_xy: float = 1.8  # MPC_XY_VEL_P_ACC [1/s]
    velocity_p_z: float = 4.0  # MPC_Z_VEL_P_ACC [1/s]
    speed_max_xy: float = 2.0  # [m/s]
    climb_speed_max: float = 1.5  # MPC_Z_VEL_MAX_UP [m/s]
    descent_speed_max: float = 1.0  # MPC_Z_VEL_MAX_DN [m/s]
    tilt_max: float = math.radians(35.0)  # MPC_TILTMAX_AIR [rad]


def position_hold_setpoint(
    position_nwu: ArrayLike,
    velocity_nwu: ArrayLike,
    setpoint: PositionSetpoint,
    params: VehicleParams,
    gains: PositionHoldGains = PositionHoldGains(),
) -> AttitudeSetpoint:
    """The attitude and thrust that bring the vehicle to ``setpoint`` (or keep it there)."""
    position = np.asarray(position_nwu, dtype=float)
    velocity = np.asarray(velocity_nwu, dtype=float)
    # an axis not held has no position error: its velocity feed-forward alone drives it
    error = np.where(setpoint.held, np.asarray(setpoint.position_nwu, dtype=float) - position, 0.0)
    feed_forward = np.asarray(setpoint.velocity_nwu, dtype=float)
    velocity_sp_xy = gains.position_p_xy * error[:2] + feed_forward[:2]
    speed = float(np.linalg.norm(velocity_sp_xy))
    if speed > gains.speed_max_xy:
        velocity_sp_xy *= gains.speed_max_xy / speed
    if setpoint.vertical_speed is not None:
        velocity_sp_z = setpoint.vertical_speed
    else:
        velocity_sp_z = gains.position_p_z * error[2] + feed_forward[2]
    velocity_sp_z = float(np.clip(velocity_sp_z, -gains.descent_speed_max, gains.climb_speed_max))
    acceleration = np.asarray(setpoint.acceleration_nwu, dtype=float) + np.array(
        [
            gains.velocity_p_xy * (velocity_sp_xy[0] - velocity[0]),
            gains.velocity_p_xy * (velocity_sp_xy[1] - velocity[1]),
            gains.velocity_p_z * (velocity_sp_z - velocity[2]),
        ]
    )
    # Keep the vertical component (the vehicle must not fall) and shorten the horizontal one
    # until the tilt is within the limit.
    vertical = max(acceleration[2] + params.gravity, 0.1 * params.gravity)
    horizontal = acceleration[:2]
    horizontal_max = vertical * math.tan(gains.tilt_max)
    horizontal_norm = float(np.linalg.norm(horizontal))
    if horizontal_norm > horizontal_max:
        horizontal = horizontal * (horizontal_max / horizontal_norm)
    thrust_vector = params.mass * np.array([horizontal[0], horizontal[1], vertical])
    z_body = thrust_vector / np.linalg.norm(thrust_vector)
    heading = np.array([math.cos(setpoint.yaw), math.sin(setpoint.yaw), 0.0])
    y_body = np.cross(z_body, heading)
    y_body /= np.linalg.norm(y_body)
    x_body = np.cross(y_body, z_body)
    q = frames.rotation_to_quat(np.stack((x_body, y_body, z_body), axis=-1))
    thrust = float(np.clip(np.linalg.norm(thrust_vector) / params.thrust_max, 0.0, 1.0))
    return AttitudeSetpoint(q_nwu_flu=tuple(float(v) for v in q), thrust_norm=thrust)  # type: ignore[arg-type]
