"""The autopilot's telemetry: one encoder per MAVLink message, from a snapshot of the vehicle.

Every encoder converts the project's NWU/FLU values to MAVLink's NED/FRD through
:mod:`plant.frames` and stamps simulation time. ODOMETRY follows PX4: pose in
MAV_FRAME_LOCAL_NED, velocity and body rates in MAV_FRAME_BODY_FRD (its ``child_frame_id``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import cast

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from plant import frames
from plant.autopilot import ardupilot
from plant.autopilot.core import InnerLoopStatus
from plant.autopilot.modes import Mode, ModeState, custom_mode
from plant.simulator import PlantState

__all__ = ["ENCODERS", "Snapshot", "autopilot_version", "copter_heartbeat", "heartbeat", "statustext"]

_UNKNOWN_COVARIANCE = [float("nan")] + [0.0] * 20
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
_STATUSTEXT_LENGTH = 50


@dataclass(frozen=True)
class Snapshot:
    """What telemetry reports: the vehicle after a control period, the loops, the modes, counters.

    The MAVLink-frame values are computed on first use and shared by every encoder and link.
    """

    state: PlantState
    inner: InnerLoopStatus
    modes: ModeState
    rejected_setpoints: int
    saturated_steps: int
    rx_bad_bytes: int
    rx_dropped: int
    landed: bool | None = None  # the autopilot's judgement (None: the physics' resting)
    estimate: PlantState | None = None  # what the estimator says (None: the truth); the pose messages report it
    odometry_velocity_ned: bool = False  # ODOMETRY velocity in LOCAL_NED (PX4) rather than BODY_FRD

    @cached_property
    def reported(self) -> PlantState:
        return self.estimate if self.estimate is not None else self.state

    @cached_property
    def position_ned(self) -> list[float]:
        return _listed(frames.nwu_to_ned(self.reported.position))

    @cached_property
    def velocity_ned(self) -> list[float]:
        return _listed(frames.nwu_to_ned(self.reported.velocity))

    @cached_property
    def velocity_body_frd(self) -> list[float]:
        """Velocity in the body frame FRD (ODOMETRY's child_frame_id BODY_FRD at ideal fidelity)."""
        body = frames.quat_to_rotation(self.reported.quaternion).T @ self.reported.velocity
        return _listed(frames.flu_to_frd(body))

    @cached_property
    def quaternion_ned_frd(self) -> list[float]:
        return _listed(frames.quat_nwu_flu_to_ned_frd(self.reported.quaternion))

    @cached_property
    def body_rates_frd(self) -> list[float]:
        return _listed(frames.flu_to_frd(self.reported.body_rates))

    @cached_property
    def euler_ned(self) -> list[float]:
        return _listed(frames.euler_nwu_to_ned(frames.quat_to_euler(self.reported.quaternion)))


def _listed(vector: np.ndarray) -> list[float]:
    """A float vector as the list pymavlink's encoders take (``tolist`` is typed ``Any``)."""
    return cast(list[float], vector.tolist())


def _ms(t: float) -> int:
    return int(round(t * 1e3))


def _us(t: float) -> int:
    return int(round(t * 1e6))


def _landed_state(snapshot: Snapshot) -> int:
    if snapshot.state.landed if snapshot.landed is None else snapshot.landed:
        return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
    if snapshot.modes.mode is Mode.AUTO_TAKEOFF:
        return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
    if snapshot.modes.mode is Mode.AUTO_LAND:
        return int(mavlink.MAV_LANDED_STATE_LANDING)
    return int(mavlink.MAV_LANDED_STATE_IN_AIR)


def heartbeat(mav: mavlink.MAVLink, modes: ModeState, mode_flags: bool = False) -> mavlink.MAVLink_message:
    """PX4's HEARTBEAT; ``mode_flags``: base_mode also carries PX4's flags of the mode (`Mode.base_mode_flags`)."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if modes.armed else 0)
    if mode_flags:
        base |= modes.mode.base_mode_flags
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, custom_mode(modes.mode), int(modes.system_status)
    )


def copter_heartbeat(mav: mavlink.MAVLink, modes: ModeState, landed: bool) -> mavlink.MAVLink_message:
    """ArduCopter's HEARTBEAT: autopilot 3, base_mode 81 (+128 armed), the Copter mode number."""
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        ardupilot.base_mode(modes.armed),
        ardupilot.COPTER_MODE_NUMBERS[modes.mode],
        int(ardupilot.system_status(modes, landed)),
    )


def statustext(mav: mavlink.MAVLink, severity: int, text: str) -> mavlink.MAVLink_message:
    return mav.statustext_encode(severity, text.encode("utf-8")[:_STATUSTEXT_LENGTH])


def autopilot_version(mav: mavlink.MAVLink, version: int, capabilities: int) -> mavlink.MAVLink_message:
    """AUTOPILOT_VERSION with the fidelity's version and capabilities (`plant.autopilot.fidelity`)."""
    return mav.autopilot_version_encode(capabilities, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)


def _odometry(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    # PX4: child_frame_id LOCAL_NED, the velocity of LOCAL_POSITION_NED, from its estimator
    if s.odometry_velocity_ned:
        child, velocity, kind, quality = (
            mavlink.MAV_FRAME_LOCAL_NED,
            s.velocity_ned,
            mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT,
            0,
        )
    else:
        child, velocity, kind, quality = (
            mavlink.MAV_FRAME_BODY_FRD,
            s.velocity_body_frd,
            mavlink.MAV_ESTIMATOR_TYPE_MOCAP,
            100,
        )
    return mav.odometry_encode(
        _us(s.state.t),
        mavlink.MAV_FRAME_LOCAL_NED,
        child,
        *s.position_ned,
        s.quaternion_ned_frd,
        *velocity,
        *s.body_rates_frd,
        _UNKNOWN_COVARIANCE,
        _UNKNOWN_COVARIANCE,
        0,
        kind,
        quality,
    )


def _attitude(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    return mav.attitude_encode(_ms(s.state.t), *s.euler_ned, *s.body_rates_frd)


def _attitude_quaternion(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    return mav.attitude_quaternion_encode(_ms(s.state.t), *s.quaternion_ned_frd, *s.body_rates_frd)


def _local_position(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    return mav.local_position_ned_encode(_ms(s.state.t), *s.position_ned, *s.velocity_ned)


def _attitude_target(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    q = frames.quat_nwu_flu_to_ned_frd(s.inner.q_target_nwu_flu)
    rates = frames.flu_to_frd(s.inner.rate_setpoint)
    return mav.attitude_target_encode(_ms(s.state.t), 0, q.tolist(), *rates.tolist(), s.inner.thrust_norm)


def _actuator_output(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    speeds = np.zeros(32)
    speeds[:4] = s.state.rotor_speeds
    return mav.actuator_output_status_encode(_us(s.state.t), 0b1111, speeds.tolist())


def _sys_status(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    cap = 65535
    # errors_count1..3 are "autopilot-specific": rejected setpoints, saturated physics steps,
    # received frames dropped because the plant fell behind.
    return mav.sys_status_encode(
        _SENSORS,
        _SENSORS,
        _SENSORS,
        0,
        65535,
        -1,
        -1,
        0,
        min(s.rx_bad_bytes, cap),
        min(s.rejected_setpoints, cap),
        min(s.saturated_steps, cap),
        min(s.rx_dropped, cap),
        0,
    )


def _extended_sys_state(mav: mavlink.MAVLink, s: Snapshot) -> mavlink.MAVLink_message:
    return mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, _landed_state(s))


ENCODERS: dict[int, Callable[[mavlink.MAVLink, Snapshot], mavlink.MAVLink_message]] = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: _odometry,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: _actuator_output,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
}
"""Telemetry the plant streams, by message id (the ids SET_MESSAGE_INTERVAL accepts)."""
