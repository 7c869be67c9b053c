"""ArduPilot's profile: how ArduCopter's external-attitude interface behaves, as measured on the
prebuilt ArduCopter SITL (`../shared/ardupilot-sitl/README.md`, docs/ardupilot.md).

- Offboard: GUIDED_NOGPS, Copter mode 20, by DO_SET_MODE(1, 20); ArduCopter's ack is honest,
  and HEARTBEAT's custom_mode is the mode number itself (no PX4 main/sub packing).
- State: two messages, asked at the control rate with SET_MESSAGE_INTERVAL (ArduPilot sends
  no ODOMETRY and refuses the interval for it): ATTITUDE_QUATERNION (attitude and FRD rates)
  and LOCAL_POSITION_NED (position and velocity, from the EKF origin, which exists only some
  tens of seconds after boot). `StateJoin` aligns them: a state at each position, at its time,
  with the attitude of the same scheduler tick (or one carried to it by its rates).
- Thrust: SET_ATTITUDE_TARGET.thrust is a climb-rate demand unless GUID_OPTIONS bit 3 makes it
  raw collective thrust; the service reads GUID_OPTIONS before arming and refuses (exit 2) when
  the bit is clear, or sets it only with the user's consent (`--set-raw-thrust`). The laws'
  normalised thrust is scaled to the vehicle by its own hover thrust, MOT_THST_HOVER, against the
  laws' model's hover fraction, so the laws' feed-forward hovers the vehicle (measured SITL: 0.39
  against the model's 0.32).
- Setpoint loss: for GUID_TIMEOUT seconds without a target ArduCopter keeps flying the last one
  (attitude and thrust), then levels and holds a zero climb rate: its own failsafe, read and
  reported, never changed (measured: the service paused at a 35° tilt, the SITL copter hit the
  ground at 2.7 m/s 2.3 s later, before the failsafe levelled it).
- Baseline (ArduCopter's own position controller): GUIDED, mode 4, flies
  SET_POSITION_TARGET_LOCAL_NED (position, velocity and acceleration as feed-forward), but not
  from the ground: there it answers any target with its ground handling (the motors at idle,
  the target dropped), and an attitude target ends its take-off. So it takes off with
  NAV_TAKEOFF while the service sends nothing, and is sent targets once it reports in the air.
- Landing: LAND mode (9); ArduCopter's land detector disarms it by itself 2–4 s after touchdown.
- Arming: refused (COMMAND_ACK FAILED) until its pre-arm checks pass — with the default checks
  until the EKF has an origin — so a refusal is asked again for a while before it counts.
- Parameters: PARAM_VALUE carries the number cast to float (C-cast), for the vehicle's own and
  for ground stations decoding component 191 by the vehicle's autopilot.
- Torque: ArduPilot has no MAVLink torque setpoint; torque output is refused before arming.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import Reference, VehicleState
from fcservice.service.vehicle.profile import (
    LandingRules,
    ParamEncoding,
    Preparation,
    Support,
    position_target_local_ned,
)
from fcservice.setpoint import Setpoint
from plant.frames import euler_to_quat, flu_to_frd, frd_to_flu, ned_to_nwu, quat_nwu_flu_to_ned_frd

__all__ = ["ArduPilot", "StateJoin", "GUIDED", "GUIDED_NOGPS", "LAND", "RAW_THRUST_BIT"]

GUIDED, GUIDED_NOGPS, LAND, ALT_HOLD = 4, 20, 9, 2  # ArduCopter mode numbers (HEARTBEAT.custom_mode)
RAW_THRUST_BIT = 8  # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET.thrust is raw thrust, not a climb rate
#: s of vehicle time: an attitude older than this beside a position makes no state (its
#: stream stopped).
_POSITION_STALE = 0.1
_IGNORE_BODY_RATES = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
#: Streams asked of the vehicle [Hz]; 0: the control rate. Nothing else streams on Copter
#: until asked (its MAVn_* stream rates are 0).
_MESSAGE_RATES = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5,
}
_LANDED = {
    mavlink.MAV_LANDED_STATE_ON_GROUND: True,
    mavlink.MAV_LANDED_STATE_IN_AIR: False,
    mavlink.MAV_LANDED_STATE_TAKEOFF: False,
    mavlink.MAV_LANDED_STATE_LANDING: False,
}


@dataclass
class StateJoin:
    """The vehicle's state from ATTITUDE_QUATERNION and LOCAL_POSITION_NED, aligned in time.

    Both carry the vehicle's boot time in ms and, asked at the same rate, ArduPilot sends them
    in the same scheduler tick, the attitude first (measured: equal time_boot_ms, 0.1 ms apart).
    A state is made at each position, at its time, with the latest attitude no more than
    `_POSITION_STALE` s older (the same tick's when both stream), its quaternion carried to the
    position's time by its body rates.
    """

    attitude_time: float = -np.inf
    quaternion: np.ndarray | None = None  # NED/FRD (w, x, y, z)
    rates: np.ndarray | None = None  # FRD [rad/s]

    def take(self, msg: Any) -> tuple[float, VehicleState] | None:
        t = msg.time_boot_ms * 1e-3
        if msg.get_type() == "ATTITUDE_QUATERNION":
            q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
            if not np.all(np.isfinite(q)) or not 0.9 < float(np.linalg.norm(q)) < 1.1:
                raise ValueError("ATTITUDE_QUATERNION: not a rotation")
            self.attitude_time, self.quaternion = t, q
            self.rates = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
            return None
        if self.quaternion is None or self.rates is None or not 0.0 <= t - self.attitude_time <= _POSITION_STALE:
            return None
        q = self.quaternion
        if t > self.attitude_time:  # one attitude older: q̇ = ½ q ⊗ (0, ω), a first-order step
            w, x, y, z = q
            p, r_, s_ = self.rates * (0.5 * (t - self.attitude_time))
            q = q + np.array(
                [-x * p - y * r_ - z * s_, w * p + y * s_ - z * r_, w * r_ + z * p - x * s_, w * s_ + x * r_ - y * p]
            )
            q = q / np.linalg.norm(q)
        return t, VehicleState(
            position=ned_to_nwu([msg.x, msg.y, msg.z]),
            velocity=ned_to_nwu([msg.vx, msg.vy, msg.vz]),
            quaternion=quat_nwu_flu_to_ned_frd(q),
            body_rates=frd_to_flu(self.rates),
        )


class ArduPilot:
    """The ArduPilot (ArduCopter) profile (module docstring)."""

    name = "ardupilot"
    state_messages = frozenset({"ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"})
    ready_what = "LOCAL_POSITION_NED (ArduPilot sends it once its EKF has an origin)"
    ready_timeout = 120.0  # s: the origin came 14–45 s after boot on the SITL, loaded
    arming_patience = 60.0  # s: pre-arm checks pass ~23 s after boot with the default checks
    vehicle_params: tuple[str, ...] = ("GUID_OPTIONS", "MOT_THST_HOVER", "GUID_TIMEOUT")
    param_encoding: ParamEncoding = "ccast"
    landing = LandingRules(by_autopilot=True)
    #: Landed, ArduCopter answers the first positive thrust by spooling its motors up with the
    #: throttle at zero, and takes off only then (1.9 s after arming, measured): a law flying
    #: meanwhile winds up (SOSMC to full thrust: 7.4 m over its 2.5 m target). A small thrust
    #: asks for the spool-up first; the law starts once ArduCopter reports in the air.
    spool_thrust = 0.05
    setpoint_failsafe = "ArduCopter's GUID_TIMEOUT failsafe levelled the copter and held a zero climb rate"

    def __init__(self) -> None:
        self._join = StateJoin()
        self.thrust_scale = 1.0  # vehicle thrust per unit of the laws' normalised thrust
        self.spooling = False
        self.position_control = False  # the baseline: GUIDED and its position controller
        #: NAV_TAKEOFF asked and the vehicle not in the air yet: no target may be sent (module docstring)
        self.taking_off = False
        self.setpoint_timeout: float | None = None  # GUID_TIMEOUT, once read (`prepare`)

    @property
    def _offboard_mode(self) -> int:
        return GUIDED if self.position_control else GUIDED_NOGPS

    def message_intervals(self, rate_hz: int) -> tuple[tuple[int, float], ...]:
        return tuple((message_id, 1e6 / (hz or rate_hz)) for message_id, hz in _MESSAGE_RATES.items())

    def offboard_command(self) -> tuple[int, tuple[float, ...]]:
        return mavlink.MAV_CMD_DO_SET_MODE, (
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(self._offboard_mode),
        )

    def takeoff_command(self, height: float) -> tuple[int, tuple[float, ...]] | None:
        if not self.position_control:
            return None  # the laws take off in GUIDED_NOGPS by thrust (after the spool-up step)
        return mavlink.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(height))

    def hold_command(self) -> tuple[int, tuple[float, ...]]:
        return mavlink.MAV_CMD_DO_SET_MODE, (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(ALT_HOLD))

    def land_command(self) -> tuple[int, tuple[float, ...]]:
        return mavlink.MAV_CMD_DO_SET_MODE, (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(LAND))

    def in_offboard(self, custom_mode: int) -> bool:
        return custom_mode == self._offboard_mode

    def state_from(self, msg: Any) -> tuple[float, VehicleState] | None:
        return self._join.take(msg)

    def prepare(self, params: Mapping[str, float], model_hover: float, consent: bool) -> Preparation:
        # GUIDED holds a position target however old it is: no failsafe to report
        self.setpoint_timeout = None if self.position_control else float(params["GUID_TIMEOUT"])
        if self.position_control:  # GUIDED flies position targets: no thrust field, no scaling
            return Preparation(
                None,
                {},
                ("ArduCopter's own position controller flies (GUIDED): GUID_OPTIONS' thrust semantics do not matter",),
            )
        options = int(params["GUID_OPTIONS"])
        changes: dict[str, float] = {}
        notes = [
            f"setpoint loss: ArduCopter keeps flying the last target for GUID_TIMEOUT = {params['GUID_TIMEOUT']:g} s, "
            "then levels and holds a zero climb rate"
        ]
        if not options & RAW_THRUST_BIT:
            if not consent:
                return Preparation(
                    f"thrust semantics: the vehicle's GUID_OPTIONS = {options} makes SET_ATTITUDE_TARGET's "
                    f"thrust a climb-rate demand, not thrust; set bit 3 on the vehicle (GUID_OPTIONS = "
                    f"{options | RAW_THRUST_BIT}), or pass --set-raw-thrust to let the service set it",
                    {},
                    (),
                )
            changes["GUID_OPTIONS"] = float(options | RAW_THRUST_BIT)
            notes.append(
                f"GUID_OPTIONS set from {options} to {options | RAW_THRUST_BIT} on the vehicle "
                "(--set-raw-thrust): thrust is raw collective thrust"
            )
        hover = float(params["MOT_THST_HOVER"])
        if not 0.05 < hover < 0.95:
            return Preparation(f"the vehicle's hover thrust MOT_THST_HOVER = {hover:g} is no hover thrust", {}, ())
        self.thrust_scale = hover / model_hover
        notes.append(
            f"thrust scaled ×{self.thrust_scale:.3f}: the vehicle's hover thrust MOT_THST_HOVER = "
            f"{hover:.3f}, the laws' model's {model_hover:.3f}"
        )
        return Preparation(None, changes, tuple(notes))

    def setpoint_message(self, mav: Any, setpoint: Setpoint, target: tuple[int, int], time_s: float) -> Any:
        assert setpoint.attitude is not None and setpoint.body_rates is not None  # torque output is refused
        q = quat_nwu_flu_to_ned_frd(setpoint.attitude)
        rates = flu_to_frd(setpoint.body_rates)
        thrust = min(max(setpoint.thrust * self.thrust_scale, 0.0), 1.0)
        # type_mask 0: the rates go with the attitude (ArduCopter takes all three or none, as
        # its attitude loop's feed-forward)
        return mav.set_attitude_target_encode(int(time_s * 1e3), *target, 0, q.tolist(), *rates.tolist(), thrust)

    def position_target_message(self, mav: Any, reference: Reference, target: tuple[int, int], time_s: float) -> Any:
        return None if self.taking_off else position_target_local_ned(mav, reference, target, time_s)

    def idle_message(self, mav: Any, torque_output: bool, yaw: float, target: tuple[int, int], time_s: float) -> Any:
        if self.position_control:
            return None  # GUIDED needs no stream on the ground, and an attitude target would end its take-off
        # zero raw thrust: on the ground ArduCopter stays landed (motors at their idle) until a
        # positive thrust arrives (`spooling`: the spool-up's small one)
        q = quat_nwu_flu_to_ned_frd(euler_to_quat([0.0, 0.0, yaw]))
        thrust = self.spool_thrust if self.spooling else 0.0
        return mav.set_attitude_target_encode(
            int(time_s * 1e3), *target, _IGNORE_BODY_RATES, q.tolist(), 0.0, 0.0, 0.0, thrust
        )

    def torque_support(self, capabilities: int | None) -> Support:
        return Support(False, "ArduPilot has no MAVLink torque setpoint; fly --output attitude")

    def landed(self, landed_state: int) -> bool | None:
        return _LANDED.get(landed_state)

    def disarm_params(self, forced: bool) -> tuple[float, ...]:
        return (0.0, float(21196 if forced else 0))  # 21196: ArduPilot's force-disarm magic too

    def param_value(self, carried: float, mav_type: int) -> float:
        return float(carried)  # C-cast: the number itself, whatever its type

    def param_carried(self, value: float, mav_type: int) -> float:
        return float(value)
