"""ArduCopter's interface as data and pure rules: fcplant's ArduPilot dialect.

Every number here was measured on ArduCopter SITL (4.8.0-dev, ``docs/ardupilot.md``, "measured
on ArduCopter SITL"; ``tests/conformance/measure_ardupilot.py`` measures them again). What
differs from PX4's dialect, and what the shell (:mod:`plant.autopilot.server`) does with it:

- HEARTBEAT autopilot 3 (ARDUPILOTMEGA), type 2, base_mode 81 (+128 armed), custom_mode the
  Copter mode number (:data:`COPTER_MODES`), system_status STANDBY while landed (armed or not);
- DO_SET_MODE(1, number): one ack, 0 or 4 FAILED with "No such mode N"; unknown commands 3;
  a refused arm or disarm 4 FAILED; ODOMETRY does not exist (SET_MESSAGE_INTERVAL DENIED);
  nothing streams until asked;
- GUIDED_NOGPS / GUIDED fly SET_ATTITUDE_TARGET; its thrust is a climb-rate demand
  (:func:`climb_rate_demand`) unless GUID_OPTIONS bit 3 makes it raw thrust; after
  GUID_TIMEOUT without a target the copter levels and holds a climb rate of 0;
- GUIDED also flies SET_POSITION_TARGET_LOCAL_NED, but not while landed (NAV_TAKEOFF first);
- arming waits for the EKF (:func:`arming_ready`); the land detector says landed after 1 s at
  rest, and LAND disarms a while after touchdown and stays in LAND;
- landed, the first positive thrust in GUIDED(_NOGPS) spools the motors up with the throttle
  held at zero for :data:`SPOOL_UP_S` (:func:`spooled`); then the land detector says in the air
  while the thrust stays positive, lifted off or not (measured: IN_AIR at a 0.05 raw thrust).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.modes import Mode, ModeState, SystemStatus

__all__ = [
    "ARM_NOT_READY_TEXT",
    "COPTER_MODES",
    "COPTER_MODE_NUMBERS",
    "LAND_COMPLETE_S",
    "LAND_DISARM_S",
    "NO_SUCH_STREAM_TEXT",
    "RAW_THRUST_OPTION",
    "SPOOL_UP_S",
    "arming_ready",
    "base_mode",
    "climb_rate_demand",
    "climb_rate_thrust",
    "copter_mode",
    "spooled",
    "system_status",
]

# Copter mode numbers (ArduCopter `mode.h`) of the modes fcplant flies
COPTER_MODES = {
    0: Mode.STABILIZE,
    4: Mode.GUIDED,
    5: Mode.AUTO_LOITER,
    6: Mode.AUTO_RTL,
    9: Mode.AUTO_LAND,
    20: Mode.GUIDED_NOGPS,
}
COPTER_MODE_NUMBERS = {mode: number for number, mode in COPTER_MODES.items()}
# every number ArduCopter has a mode for: the others are "No such mode" (measured for 99)
_COPTER_NUMBERS = frozenset({*range(0, 8), 9, 11, *range(13, 29)})

RAW_THRUST_OPTION = 8  # GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET.thrust is raw thrust 0..1
BASE_MODE = 81  # CUSTOM_MODE | STABILIZE | MANUAL_INPUT, measured disarmed
LAND_COMPLETE_S = 1.0  # ArduCopter's LAND_DETECTOR_TRIGGER_SEC at rest before "landed"
LAND_DISARM_S = 3.0  # LAND: at rest this long → disarmed (measured 3.6 s after z < 5 cm)
SKIPCHK_READY_S = 9.0  # ARMING_SKIPCHK -1: arming accepted ~9 s after boot (measured)
CLIMB_VELOCITY_GAIN = 4.0  # [1/s] the vertical velocity loop of a climb-rate demand
#: s landed at positive thrust with the throttle held at zero (the motors' spool-up) before the
#: thrust asked applies and the land detector says in the air: liftoff came 1.9 s after arming at
#: the laws' thrust on ArduCopter SITL, IN_AIR 2.5 s after arming at a 0.05 raw thrust
SPOOL_UP_S = 1.9
ARM_NOT_READY_TEXT = "Arm: EKF not ready"  # fcplant's words; ArduCopter says "Arm: ..." (its reason)
NO_SUCH_STREAM_TEXT = "No ap_message for mavlink id ({})"  # measured, for ODOMETRY (331)


def copter_mode(number: int) -> tuple[Mode | None, str]:
    """The mode of a Copter mode number, or None and the STATUSTEXT ArduCopter (or fcplant) says."""
    mode = COPTER_MODES.get(number)
    if mode is not None:
        return mode, ""
    if number in _COPTER_NUMBERS:
        return None, f"Mode {number} is not flown by fcplant"
    return None, f"No such mode {number}"


def base_mode(armed: bool) -> int:
    """HEARTBEAT.base_mode: 81, +128 armed (the GUIDED flag comes and goes on ArduCopter: not copied)."""
    return BASE_MODE | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)


def system_status(modes: ModeState, landed: bool) -> SystemStatus:
    """STANDBY while landed, armed or not; ACTIVE airborne; CRITICAL on a failsafe."""
    if modes.failsafe:
        return SystemStatus.CRITICAL
    return SystemStatus.STANDBY if landed or not modes.armed else SystemStatus.ACTIVE


def arming_ready(now: float, skip_checks: bool, ekf_ready_s: float) -> bool:
    """Whether arming passes its checks ``now`` [s after boot]: the EKF's readiness, or with every
    check skipped (ARMING_SKIPCHK -1) the sensors' start-up alone."""
    return now >= (min(SKIPCHK_READY_S, ekf_ready_s) if skip_checks else ekf_ready_s)


def climb_rate_demand(thrust: float, speed_up: float, speed_down: float) -> float:
    """The climb rate [m/s, up +] a GUIDED thrust field asks without raw thrust: 0.5 holds the
    height, 1 climbs at WP_SPD_UP, 0 descends at WP_SPD_DN (measured: 0.8 → 1.51 m/s)."""
    excess = 2.0 * (thrust - 0.5)
    return excess * (speed_up if excess > 0.0 else speed_down)


def climb_rate_thrust(climb_rate: float, velocity_up: float, tilt_cos: float, hover_thrust: float) -> float:
    """Normalised collective thrust that tracks ``climb_rate`` [m/s]: hover thrust scaled by the
    vertical acceleration asked, over the tilt's cosine (ArduCopter's `AC_PosControl`, reduced)."""
    acceleration = CLIMB_VELOCITY_GAIN * (climb_rate - velocity_up)
    thrust = hover_thrust * (1.0 + acceleration / 9.80665) / max(tilt_cos, math.cos(math.radians(60.0)))
    return min(max(thrust, 0.0), 1.0)


def spooled(spool_since: float | None, now: float) -> bool:
    """Whether the motors have spooled up ``now``: a positive thrust asked since ``spool_since``
    (None: not asked since arming, or the thrust went back to zero) for :data:`SPOOL_UP_S`."""
    return spool_since is not None and now - spool_since >= SPOOL_UP_S
