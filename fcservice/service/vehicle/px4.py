"""PX4's profile: how PX4's offboard interface behaves, as measured on PX4 SITL
(`../shared/px4-sitl/README.md`) and emulated by fcplant.

- Offboard: DO_SET_MODE with custom main mode 6; PX4 acknowledges it (twice) even when it will
  not enter it (a stream it cannot take), so the mode counts only once HEARTBEAT shows it.
- State: ODOMETRY, pose in LOCAL_NED, velocity in LOCAL_NED or BODY_FRD (as `child_frame_id`
  says), rates in FRD; vehicle time from its `time_usec`.
- Attitude setpoints: SET_ATTITUDE_TARGET with the attitude's body rates. PX4 takes those
  rates as a rate setpoint beside its own attitude loop (for one estimator cycle after each
  setpoint), not as a feed-forward; ignoring them still flew worse where measured (below).
- Torque setpoints: SET_ACTUATOR_CONTROL_TARGET group 0, which PX4 ≥ 1.14 drops silently
  (and still accepts OFFBOARD for, then refuses to arm); only an autopilot that says so in
  AUTOPILOT_VERSION (the former SET_ACTUATOR_TARGET capability, 1024: fcplant's torque
  extension) takes it, so torque output is refused before arming on any other.
- Position targets (the baseline: PX4's own position controller): SET_POSITION_TARGET_LOCAL_NED
  in LOCAL_NED with position, velocity, acceleration, yaw and yaw rate, all used (type_mask 0):
  PX4's multicopter position controller takes velocity and acceleration as feed-forward.
- Landing: the land detector (EXTENDED_SYS_STATE) must report landed — in offboard attitude
  mode after 1–3 s at minimum thrust — before PX4 accepts a disarm.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import Reference, VehicleState
from fcservice.service.vehicle.profile import LandingRules, ProfileDefaults, Support, position_target_local_ned
from fcservice.setpoint import Setpoint
from plant.frames import euler_to_quat, flu_to_frd, frd_to_flu, ned_to_nwu, quat_nwu_flu_to_ned_frd, quat_to_rotation

__all__ = ["PX4", "odometry_to_state", "OFFBOARD_MAIN_MODE"]

OFFBOARD_MAIN_MODE = 6  # PX4 custom main mode
_AUTO_MAIN_MODE, _LOITER_SUB_MODE = 4, 3  # AUTO.LOITER: PX4's hold
#: MAVLink's former MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET, bit 10 (RESERVED3 in today's
#: common.xml): real PX4 (capabilities 0xe8ff measured) does not set it, fcplant's torque
#: extension does. Not 32: that is MAV_PROTOCOL_CAPABILITY_FTP, which PX4 sets.
CAPABILITY_SET_ACTUATOR_TARGET = 1024
_FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even when not landed
_IGNORE_BODY_RATES = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
#: Streams asked of the vehicle [Hz]; 0: the control rate; −1: off (ODOMETRY carries the pose,
#: so the duplicates only cost decoding time in the loop's process).
_MESSAGE_RATES = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: -1,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: -1,
}
_LANDED = {
    mavlink.MAV_LANDED_STATE_ON_GROUND: True,
    mavlink.MAV_LANDED_STATE_IN_AIR: False,
    mavlink.MAV_LANDED_STATE_TAKEOFF: False,
    mavlink.MAV_LANDED_STATE_LANDING: False,
}


def odometry_to_state(msg: Any) -> VehicleState:
    """ODOMETRY (NED/FRD) → VehicleState (NWU/FLU), through plant.frames only."""
    q_ned_frd = np.asarray(msg.q, dtype=float)
    velocity = np.array([msg.vx, msg.vy, msg.vz])
    if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        velocity = quat_to_rotation(q_ned_frd) @ velocity  # body FRD → NED
    return VehicleState(
        position=ned_to_nwu([msg.x, msg.y, msg.z]),
        velocity=ned_to_nwu(velocity),
        quaternion=quat_nwu_flu_to_ned_frd(q_ned_frd),
        body_rates=frd_to_flu([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
    )


class PX4(ProfileDefaults):
    """The PX4 autopilot profile (module docstring)."""

    name = "px4"
    landing = LandingRules()

    def message_intervals(self, rate_hz: int) -> tuple[tuple[int, float], ...]:
        return tuple(
            (message_id, 1e6 / (hz or rate_hz) if hz >= 0 else -1.0) for message_id, hz in _MESSAGE_RATES.items()
        )

    def offboard_command(self) -> tuple[int, tuple[float, ...]]:
        return mavlink.MAV_CMD_DO_SET_MODE, (
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(OFFBOARD_MAIN_MODE),
        )

    def hold_command(self) -> tuple[int, tuple[float, ...]]:
        return mavlink.MAV_CMD_DO_SET_MODE, (
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(_AUTO_MAIN_MODE),
            float(_LOITER_SUB_MODE),
        )

    def in_offboard(self, custom_mode: int) -> bool:
        return (custom_mode >> 16) & 0xFF == OFFBOARD_MAIN_MODE

    def state_from(self, msg: Any) -> tuple[float, VehicleState]:
        return msg.time_usec * 1e-6, odometry_to_state(msg)

    def setpoint_message(self, mav: Any, setpoint: Setpoint, target: tuple[int, int], time_s: float) -> Any:
        if setpoint.torque is not None:
            torque = flu_to_frd(setpoint.torque)
            controls = [*torque.tolist(), setpoint.thrust, 0.0, 0.0, 0.0, 0.0]
            return mav.set_actuator_control_target_encode(int(time_s * 1e6), 0, *target, controls)
        assert setpoint.attitude is not None and setpoint.body_rates is not None  # attitude output
        q = quat_nwu_flu_to_ned_frd(setpoint.attitude)
        rates = flu_to_frd(setpoint.body_rates)
        # Body rates sent with the attitude (type_mask 0). fcplant takes them as the attitude
        # loop's feed-forward; PX4 as a rate setpoint beside its attitude loop for one estimator
        # cycle. Ignoring them measured worse on both (the demo on fcplant: NNFOBC's first 20 s
        # 0.50 m against 0.27 m, the whole demo 0.44 m against 0.30 m; one loaded iv-hover on
        # PX4 SITL: 0.81 m against 0.47 m), so they stay until a proper comparison on PX4 says
        # otherwise.
        return mav.set_attitude_target_encode(
            int(time_s * 1e3), *target, 0, q.tolist(), *rates.tolist(), setpoint.thrust
        )

    def position_target_message(self, mav: Any, reference: Reference, target: tuple[int, int], time_s: float) -> Any:
        return position_target_local_ned(mav, reference, target, time_s)

    def idle_message(self, mav: Any, torque_output: bool, yaw: float, target: tuple[int, int], time_s: float) -> Any:
        if torque_output:
            return mav.set_actuator_control_target_encode(int(time_s * 1e6), 0, *target, [0.0] * 8)
        q = quat_nwu_flu_to_ned_frd(euler_to_quat([0.0, 0.0, yaw]))
        return mav.set_attitude_target_encode(
            int(time_s * 1e3), *target, _IGNORE_BODY_RATES, q.tolist(), 0.0, 0.0, 0.0, 0.0
        )

    def torque_support(self, capabilities: int | None) -> Support:
        if capabilities is None:
            return Support(None, "no AUTOPILOT_VERSION heard")
        if capabilities & CAPABILITY_SET_ACTUATOR_TARGET:
            return Support(True, "AUTOPILOT_VERSION advertises SET_ACTUATOR_TARGET")
        return Support(
            False,
            "its AUTOPILOT_VERSION does not advertise SET_ACTUATOR_TARGET: PX4 1.14 and "
            "later have no SET_ACTUATOR_CONTROL_TARGET; fly --output attitude, or fcplant "
            "--extension torque",
        )

    def landed(self, landed_state: int) -> bool | None:
        return _LANDED.get(landed_state)

    def disarm_params(self, forced: bool) -> tuple[float, ...]:
        return (0.0, float(_FORCE_DISARM if forced else 0))
