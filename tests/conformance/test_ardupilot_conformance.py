"""One set of behaviour assertions, run on fcplant (``--autopilot ardupilot``) and on real ArduCopter SITL.

Each test is a thing an offboard program flying ArduCopter relies on; the figures come from
ArduCopter SITL as measured (``docs/ardupilot.md``), and both vehicles must show them. The tests
run in this file's order on one vehicle per module (boot, commands, parameters, arming, then one
flight), each leaving it disarmed on the ground. Where the two differ on purpose,
:data:`FCPLANT_TEXTS` says so and why.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.vehicle_probe import Vehicle

ACCEPTED, DENIED, UNSUPPORTED, FAILED = 0, 2, 3, 4
STABILIZE, GUIDED, LAND, GUIDED_NOGPS = 0, 4, 9, 20
ON_GROUND, IN_AIR, LANDING = 1, 2, 4
INT32, REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32
LEVEL = (1.0, 0.0, 0.0, 0.0)
CLIMB = 0.8  # a climb-rate demand: (0.8 - 0.5) * 2 * WP_SPD_UP (2.5 m/s) = 1.5 m/s
DESCEND = 0.3  # (0.3 - 0.5) * 2 * WP_SPD_DN (1.5 m/s) = -0.6 m/s
# fcplant's refusal text is its own ("Arm: EKF not ready"); ArduCopter names its failing check
FCPLANT_TEXTS = {"fcplant": True, "ardupilot": False}
# how long the first ack may take: a real-time vehicle on a loaded 2-core machine can lag seconds
# (an ack is asserted once; later duplicates would still be caught 0.5 s after the first)
ACK_WAIT_S = 5.0


def _wait(condition, timeout: float, period: float = 0.1) -> float | None:
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if condition():
            return time.monotonic() - start
        time.sleep(period)
    return None


def _mode(v: Vehicle) -> int:
    return v.heartbeat().custom_mode


def _set_mode(v: Vehicle, number: int) -> list[int]:
    return v.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, wait=ACK_WAIT_S)[0]


def _arm(v: Vehicle, arm: bool) -> tuple[list[int], float]:
    return v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, wait=ACK_WAIT_S)


def _climb_rate(v: Vehicle, seconds: float = 1.0) -> float:
    """Mean climb rate [m/s, up +] over the last ``seconds`` of LOCAL_POSITION_NED."""
    time.sleep(seconds)
    return -float(np.mean([f.msg.vz for f in v.frames("LOCAL_POSITION_NED", time.monotonic() - seconds)]))


# ---------------------------------------------------------------------------- at boot


def test_boots_disarmed_in_stabilize_and_streams_nothing_unasked(copter: Vehicle) -> None:
    # ArduCopter's first heartbeats say BOOT (1); fcplant is up at once (a difference without effect)
    booted = _wait(lambda: copter.heartbeat().system_status != mavlink.MAV_STATE_BOOT, timeout=10.0)
    assert booted is not None, "still booting 10 s after the first HEARTBEAT"
    beat = copter.heartbeat()
    assert (beat.get_srcSystem(), beat.get_srcComponent()) == (1, 1)
    assert (beat.type, beat.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    # GUIDED_ENABLED (8) comes and goes on ArduCopter (89 seen): custom_mode is the mode
    base_mode = beat.base_mode & ~mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    assert (base_mode, beat.custom_mode, beat.system_status) == (81, STABILIZE, mavlink.MAV_STATE_STANDBY)
    time.sleep(1.0)
    for kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "EXTENDED_SYS_STATE"):
        assert not copter.frames(kind), f"{kind} streamed before anyone asked"


def test_arming_is_refused_until_the_ekf_is_ready(copter: Vehicle) -> None:
    assert _set_mode(copter, GUIDED_NOGPS) == [ACCEPTED]
    acks, sent = _arm(copter, True)
    assert acks == [FAILED]
    if FCPLANT_TEXTS[copter.name]:
        assert "Arm: EKF not ready" in copter.texts(sent)
    assert not copter.armed()


def test_autopilot_version_says_ardupilot_c_cast_parameters(copter: Vehicle) -> None:
    acks, sent = copter.command(
        mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, wait=ACK_WAIT_S
    )
    assert acks == [ACCEPTED]
    version = copter.wait_for("AUTOPILOT_VERSION", since=sent, timeout=3.0)
    assert version is not None and version.flight_sw_version >> 24 == 4
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


# ---------------------------------------------------------------------------- commands


@pytest.mark.parametrize("command", [mavlink.MAV_CMD_USER_1, mavlink.MAV_CMD_USER_5])
def test_unknown_command_is_unsupported(copter: Vehicle, command: int) -> None:
    assert copter.command(command, wait=ACK_WAIT_S)[0] == [UNSUPPORTED]


def test_an_unknown_mode_fails_once_and_says_so(copter: Vehicle) -> None:
    acks, sent = copter.command(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99, wait=ACK_WAIT_S
    )
    assert acks == [FAILED]
    assert "No such mode 99" in copter.texts(sent)
    assert _set_mode(copter, GUIDED_NOGPS) == [ACCEPTED]  # one ack, not PX4's two
    assert _mode(copter) == GUIDED_NOGPS or _wait(lambda: _mode(copter) == GUIDED_NOGPS, 3.0) is not None


def test_odometry_does_not_exist_and_streams_come_at_the_rate_asked(copter: Vehicle) -> None:
    acks, sent = copter.command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, 1e4, wait=ACK_WAIT_S
    )
    assert acks == [DENIED]
    assert "No ap_message for mavlink id (331)" in copter.texts(sent)
    assert copter.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100.0) == [ACCEPTED]
    since = time.monotonic()
    time.sleep(2.0)
    stamps = np.array([f.msg.time_boot_ms for f in copter.frames("ATTITUDE_QUATERNION", since + 0.5)], dtype=float)
    rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-3)  # per vehicle second
    assert 80.0 < rate < 120.0, f"ATTITUDE_QUATERNION at {rate:.1f} Hz with 100 Hz asked"


def test_parameters_are_c_cast_with_their_types(copter: Vehicle) -> None:
    options = copter.get_param("GUID_OPTIONS")
    assert options is not None and (options.param_type, options.param_value) == (INT32, 0.0)
    timeout = copter.get_param("GUID_TIMEOUT")
    assert timeout is not None and (timeout.param_type, timeout.param_value) == (REAL32, 3.0)
    changed = copter.set_param("GUID_OPTIONS", 8.0, INT32)
    assert changed is not None and changed.param_value == 8.0  # 8.0f, not the bytes of int 8
    assert copter.set_param("GUID_OPTIONS", 0.0, INT32).param_value == 0.0


def test_arming_skipping_every_check_is_accepted(copter: Vehicle) -> None:
    assert copter.set_param("ARMING_SKIPCHK", -1.0, INT32).param_value == -1.0
    armed = _wait(lambda: _arm(copter, True)[0] == [ACCEPTED], timeout=20.0, period=1.0)
    assert armed is not None, "arming still refused 20 s after skipping every check"
    assert _wait(copter.armed, 3.0) is not None
    assert _arm(copter, False)[0] == [ACCEPTED]
    assert _wait(lambda: not copter.armed(), 3.0) is not None


# ---------------------------------------------------------------------------- a flight


def test_guided_nogps_flight_climb_rate_timeout_and_land(copter: Vehicle) -> None:
    """Climb-rate thrust → height held at 0.5 → disarm refused aloft → GUID_TIMEOUT descending → LAND disarms."""
    v = copter
    for message, hz in (
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0),
        (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0),
    ):
        assert v.set_interval(message, hz) == [ACCEPTED]
    # ArduCopter has a local position only once its EKF has one (tens of seconds after boot)
    assert v.wait_for("LOCAL_POSITION_NED", timeout=60.0) is not None, "no LOCAL_POSITION_NED in 60 s"
    assert v.landed_state() == ON_GROUND
    thrust = {"value": 0.5}
    v.setpoint = lambda: (LEVEL, thrust["value"], (0.0, 0.0, 0.0), True)
    v.start_stream(40.0)
    try:
        assert _set_mode(v, GUIDED_NOGPS) == [ACCEPTED]
        assert _arm(v, True)[0] == [ACCEPTED]
        thrust["value"] = CLIMB
        assert _wait(lambda: v.landed_state() == IN_AIR, timeout=8.0) is not None  # after the spool-up
        time.sleep(1.0)
        climb = _climb_rate(v)
        assert abs(climb - 1.5) < 0.3, f"climbing {climb:.2f} m/s at thrust {CLIMB} (ArduCopter: 1.51)"
        thrust["value"] = 0.5
        time.sleep(2.0)
        assert abs(_climb_rate(v)) < 0.2, "thrust 0.5 does not hold the height"
        assert v.heartbeat().system_status == mavlink.MAV_STATE_ACTIVE
        assert _arm(v, False)[0] == [FAILED] and v.armed()  # not in the air

        thrust["value"] = DESCEND
        time.sleep(1.5)
        v.stop_stream()  # GUID_TIMEOUT (3 s): the descent goes on, then the copter holds a climb rate of 0
        stopped = time.monotonic()
        time.sleep(1.5)
        assert _climb_rate(v, 0.5) < -0.4, "the descent stopped before GUID_TIMEOUT"
        held = _wait(lambda: abs(_climb_rate(v, 0.3)) < 0.2, timeout=8.0)
        assert held is not None, "still descending 10 s after the targets stopped"
        assert 2.5 < time.monotonic() - stopped < 9.0
        assert _mode(v) == GUIDED_NOGPS  # GUID_TIMEOUT changes no mode
    finally:
        v.stop_stream()
    assert v.set_param("LAND_SPD_MS", 1.5, REAL32).param_value == 1.5  # down sooner (default 0.5 m/s)
    assert _set_mode(v, LAND) == [ACCEPTED]
    assert _wait(lambda: v.landed_state() == LANDING, timeout=5.0) is not None
    assert _wait(lambda: not v.armed(), timeout=60.0) is not None, "LAND never disarmed"
    assert v.landed_state() == ON_GROUND
    beat = v.heartbeat()
    assert (beat.custom_mode, beat.system_status) == (LAND, mavlink.MAV_STATE_STANDBY)
