"""One set of behaviour assertions, run on fcplant (``--fidelity px4``) and on real PX4 SITL.

Each test is a thing an offboard program relies on; the figures come from PX4 SITL as measured
(``docs/px4.md``), and both vehicles must show them. The tests run in this file's order on one
vehicle per session (boot first, then commands, then one flight), each leaving it disarmed on
the ground. Where the two differ on purpose, :data:`STATUSTEXT_ON_LINKS` says so and why.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.vehicle_probe import HeightHold, Vehicle, custom_main_mode

ACCEPTED, TEMPORARILY_REJECTED, UNSUPPORTED = 0, 1, 3
AUTO_LOITER, AUTO_RTL, OFFBOARD = (4, 3), (4, 5), (6, 0)
ON_GROUND, IN_AIR = mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_IN_AIR
EXTENSION_CAPABILITY = 1024   # MAVLink's former SET_ACTUATOR_TARGET bit: fcplant's torque extension

# PX4 SITL prints its refusals on its console ("Disarming denied: not landed") but sent no
# STATUSTEXT on either MAVLink link in any run measured; fcplant also says them over MAVLink,
# which a ground station shows — a deliberate, harmless difference, so the text is asserted
# on fcplant only.
STATUSTEXT_ON_LINKS = {"fcplant": True, "px4": False}
#: the heading offset [deg] 1 rad/s of body yaw rate leaves (PX4 measured ~25; fcplant ~47: see test_flight_rules)
RATE_OFFSET_BOUND_DEG = {"fcplant": 60.0, "px4": 40.0}

LEVEL = (1.0, 0.0, 0.0, 0.0)


def _yaw_pitch(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """NED→FRD quaternion of a heading ``yaw`` and a ``pitch`` (negative: nose down) [rad]."""
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return (cy * cp, -sy * sp, cy * sp, sy * cp)


def _wait(condition, timeout: float, period: float = 0.1) -> float | None:
    """Seconds until ``condition()`` held, or None after ``timeout``."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if condition():
            return time.monotonic() - start
        time.sleep(period)
    return None


def _landed_state(v: Vehicle) -> int | None:
    return v.landed_state(timeout=3.0)


# ---------------------------------------------------------------------------- at boot


def test_boots_disarmed_in_auto_loiter_as_px4(vehicle: Vehicle) -> None:
    beat = vehicle.heartbeat()
    assert (beat.get_srcSystem(), beat.get_srcComponent()) == (1, 1)
    assert (beat.type, beat.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert beat.custom_mode == 0x03040000           # AUTO.LOITER
    assert beat.base_mode == 29                      # CUSTOM | AUTO | GUIDED | STABILIZE, not armed
    assert beat.system_status == mavlink.MAV_STATE_STANDBY
    vehicle.set_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0)
    assert _landed_state(vehicle) == ON_GROUND


def test_autopilot_version_says_px4_without_torque_setpoints(vehicle: Vehicle) -> None:
    acks, sent = vehicle.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert acks == [ACCEPTED]
    version = vehicle.wait_for("AUTOPILOT_VERSION", since=sent, timeout=3.0)
    assert version is not None
    major, minor = version.flight_sw_version >> 24, (version.flight_sw_version >> 16) & 0xFF
    assert (major, minor) >= (1, 14)                 # the versions without SET_ACTUATOR_CONTROL_TARGET
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert not version.capabilities & EXTENSION_CAPABILITY


# ---------------------------------------------------------------------------- commands


@pytest.mark.parametrize("command", [mavlink.MAV_CMD_USER_1, mavlink.MAV_CMD_USER_5])
def test_unknown_command_is_unsupported(vehicle: Vehicle, command: int) -> None:
    assert vehicle.command(command)[0] == [UNSUPPORTED]


def test_a_mode_command_is_acked_twice(vehicle: Vehicle) -> None:
    acks, _ = vehicle.set_mode(*AUTO_LOITER)
    assert acks == [ACCEPTED, ACCEPTED]


def test_offboard_without_setpoints_is_taken_disarmed_but_arming_is_refused(vehicle: Vehicle) -> None:
    acks, _ = vehicle.set_mode(*OFFBOARD)
    assert acks == [ACCEPTED, ACCEPTED]
    assert vehicle.wait_mode(OFFBOARD[0], timeout=3.0)
    acks, _ = vehicle.arm(True)
    assert acks == [TEMPORARILY_REJECTED]
    time.sleep(1.5)
    assert not vehicle.armed()
    assert vehicle.set_mode(*AUTO_LOITER)[0] == [ACCEPTED, ACCEPTED]


# ---------------------------------------------------------------------------- telemetry


def test_odometry_comes_once_per_estimator_cycle_in_local_ned(vehicle: Vehicle) -> None:
    assert vehicle.set_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, 250.0) == [ACCEPTED]
    since = time.monotonic()
    time.sleep(3.0)
    frames = vehicle.frames("ODOMETRY", since + 0.5)
    stamps = np.array([f.msg.time_usec for f in frames], dtype=float) * 1e-6
    assert len(stamps) > 50
    steps = np.diff(stamps)
    # per vehicle second (not wall time: a loaded machine slows a real-time plant, not its clock)
    rate = len(steps) / (stamps[-1] - stamps[0])
    assert 100.0 < rate < 150.0, f"ODOMETRY at {rate:.1f} Hz with 250 Hz asked (PX4: 125)"
    assert abs(np.median(steps) - 0.008) < 5e-4     # EKF2_PREDICT_US 10 ms on a 4 ms IMU: 8 ms
    o = frames[-1].msg
    assert (o.frame_id, o.child_frame_id) == (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED)
    assert o.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT


# ---------------------------------------------------------------------------- a flight


@pytest.fixture
def hop(vehicle: Vehicle):
    """Setpoints streaming at 50 Hz, OFFBOARD, armed on the ground; disarmed on the ground after."""
    for message, hz in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0), (mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0),
                        (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0)):
        vehicle.set_interval(message, hz)
    hold = HeightHold(vehicle)
    attitude = {"q": LEVEL, "rates": (0.0, 0.0, 0.0), "rates_ignored": True}
    vehicle.setpoint = lambda: (attitude["q"], hold.thrust(), attitude["rates"], attitude["rates_ignored"])
    vehicle.start_stream(50.0)
    time.sleep(1.0)
    assert vehicle.set_mode(*OFFBOARD)[0] == [ACCEPTED, ACCEPTED]
    assert vehicle.wait_mode(OFFBOARD[0], timeout=3.0)
    assert vehicle.arm(True)[0] == [ACCEPTED]
    assert _wait(vehicle.armed, timeout=3.0) is not None   # HEARTBEAT comes at 1 Hz
    yield vehicle, hold, attitude
    hold.fixed = 0.0
    vehicle.arm(False)
    if vehicle.armed():   # a failed test in the air: force it down (21196), never leave it flying
        vehicle.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
    vehicle.stop_stream()
    vehicle.set_mode(*AUTO_LOITER)


def _height(v: Vehicle) -> float:
    return -v.wait_for("LOCAL_POSITION_NED", timeout=2.0, since=time.monotonic() - 0.3).z


def _mean_yaw_offset(v: Vehicle, yaw: float) -> float:
    """Mean over the last second of the estimated heading minus ``yaw`` [deg]."""
    time.sleep(1.0)
    yaws = [f.msg.yaw for f in v.frames("ATTITUDE", time.monotonic() - 1.0)]
    return math.degrees(float(np.mean([math.remainder(y - yaw, 2 * math.pi) for y in yaws])))


def _take_off(v: Vehicle, hold: HeightHold, up: float) -> None:
    start = _height(v)
    hold.fixed, hold.target_up = None, start + up
    assert _wait(lambda: _landed_state(v) == IN_AIR, timeout=5.0) is not None
    assert _wait(lambda: _height(v) > start + 0.6 * up, timeout=15.0) is not None


def _land(v: Vehicle, hold: HeightHold) -> float | None:
    """Descend until the vehicle stops (touched down), cut to 0.05; seconds until ON_GROUND."""
    hold.target_up = None
    moving = _wait(lambda: abs(v.wait_for("LOCAL_POSITION_NED", timeout=2.0).vz) > 0.3, timeout=5.0)
    assert moving is not None, "the descent did not start"
    quiet_since: list[float] = []

    def stopped() -> bool:
        vz = v.wait_for("LOCAL_POSITION_NED", timeout=2.0).vz
        now = time.monotonic()
        if abs(vz) > 0.1:
            quiet_since.clear()
        elif not quiet_since:
            quiet_since.append(now)
        return bool(quiet_since) and now - quiet_since[0] > 1.0

    assert _wait(stopped, timeout=30.0) is not None, "no touch-down"
    assert _landed_state(v) == IN_AIR   # on the ground, but thrust above the land detector's
    hold.fixed = 0.05
    return _wait(lambda: _landed_state(v) == ON_GROUND, timeout=10.0)


def test_flight_rules(hop, vehicle: Vehicle) -> None:
    """Take-off → velocity frame → body rates → disarm refused aloft → offboard loss → landing.

    One test, as one flight: each rule is checked in the state the previous one left.
    """
    v, hold, attitude = hop
    assert _landed_state(v) == ON_GROUND          # armed, no thrust yet: still landed
    beat = v.heartbeat()
    assert beat.base_mode == 145                    # CUSTOM | STABILIZE | ARMED in OFFBOARD
    assert beat.system_status == mavlink.MAV_STATE_ACTIVE
    _take_off(v, hold, 2.0)

    # ODOMETRY's velocity is LOCAL_POSITION_NED's (NED), not the body's: fly east nose first
    east = math.pi / 2
    attitude["q"] = _yaw_pitch(east, 0.0)
    time.sleep(3.0)
    attitude["q"] = _yaw_pitch(east, math.radians(-10.0))
    time.sleep(2.0)
    odometry = v.wait_for("ODOMETRY", since=time.monotonic() - 0.1)
    position = v.wait_for("LOCAL_POSITION_NED", since=time.monotonic() - 0.1)
    assert position.vy > 0.5, f"not flying east: {position.vy:.2f} m/s"
    assert abs(odometry.vx - position.vx) < 0.25 and abs(odometry.vy - position.vy) < 0.25

    # body rates not ignored are obeyed: the heading settles off the one asked. On PX4 by ~25 deg
    # per rad/s (measured), on fcplant (the rates as the attitude loop's feed-forward) by ~47. A
    # known difference: fcplant's earlier model (a second rate setpoint for one estimator cycle)
    # gave PX4's 25 here but never tracked a yaw step, which PX4 does (docs/px4.md)
    attitude["q"] = _yaw_pitch(east, 0.0)
    time.sleep(3.0)
    held = _mean_yaw_offset(v, east)
    attitude["rates"], attitude["rates_ignored"] = (0.0, 0.0, 1.0), False
    time.sleep(2.0)
    turned = _mean_yaw_offset(v, east)
    assert 12.0 < turned < RATE_OFFSET_BOUND_DEG[v.name], f"heading {turned:.1f} deg off with 1 rad/s asked (PX4: 25)"
    attitude["rates"], attitude["rates_ignored"] = (0.0, 0.0, 0.0), True
    time.sleep(3.0)
    back = _mean_yaw_offset(v, east)
    assert abs(back - held) < 8.0, f"heading {back:.1f} deg off after the rates were ignored again"

    # disarming in the air is refused, and says why
    acks, sent = v.arm(False)
    assert acks == [TEMPORARILY_REJECTED]
    assert v.armed()
    if STATUSTEXT_ON_LINKS[v.name]:
        assert "Disarming denied: not landed" in v.texts(sent)

    # offboard loss: the stream stops → after COM_OF_LOSS_T (1 s) a return (PX4 without RC)
    v.stop_stream()
    left = _wait(lambda: v.mode() != OFFBOARD, timeout=6.0)
    assert left is not None and left >= 0.9, f"OFFBOARD left after {left} s"
    beat = v.heartbeat()
    assert custom_main_mode(beat.custom_mode) == AUTO_RTL
    assert beat.system_status == mavlink.MAV_STATE_CRITICAL
    v.start_stream(50.0)
    time.sleep(1.0)
    assert v.set_mode(*OFFBOARD)[0] == [ACCEPTED, ACCEPTED]
    assert v.wait_mode(OFFBOARD[0], timeout=3.0)

    # landing: landed only once the thrust is minimal, after the land detector's time
    landed_after = _land(v, hold)
    assert landed_after is not None, "never ON_GROUND at thrust 0.05"
    assert landed_after > 1.0, f"ON_GROUND {landed_after:.2f} s after the thrust cut (PX4: 2.2)"
    acks, _ = v.arm(False)
    assert acks == [ACCEPTED]
    assert _wait(lambda: not v.armed(), timeout=3.0) is not None
