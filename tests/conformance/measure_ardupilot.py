"""Measure what an emulation of ArduCopter needs, on a running vehicle (ArduCopter SITL or fcplant).

    python tests/conformance/measure_ardupilot.py [PORT]   # the UDP port the vehicle sends to (default 14650)

Start the vehicle first, sending to PORT: ``WIPE=1 ../shared/ardupilot-sitl/run WORKDIR 0 PORT``
(defaults: arming checks on, GUID_OPTIONS 0) or ``fcplant --autopilot ardupilot --api 127.0.0.1:PORT``.
The script listens there and prints one line per measurement (times from the first HEARTBEAT):
identity, parameters, acks (unknown command, unknown mode, ODOMETRY interval), arming refusals
until the EKF is ready, stream rates asked against delivered, ATTITUDE_QUATERNION /
LOCAL_POSITION_NED stamp alignment, SET_ATTITUDE_TARGET outside GUIDED, a climb-rate hop in
GUIDED_NOGPS, the GUID_TIMEOUT, a disarm tried in the air, and LAND to auto-disarm with the
landed_state sequence. The vehicle flies: give the SITL a fresh WORKDIR (WIPE=1).
The figures are what ``docs/ardupilot.md`` tabulates under "measured on ArduCopter SITL".
"""

from __future__ import annotations

import sys
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

GUIDED, LAND, GUIDED_NOGPS, STABILIZE = 4, 9, 20, 0
_LANDED = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


def report(name: str, value: object) -> None:
    print(f"{name:<48} {value}", flush=True)


class Link:
    """pymavlink on udpin: every frame from system 1 kept with its wall time."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=245, source_component=190, dialect="common"
        )
        self.frames: list[tuple[float, mavlink.MAVLink_message]] = []

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, min(0.02, end - time.monotonic())))
            if msg is not None and msg.get_type() != "BAD_DATA" and msg.get_srcSystem() == 1:
                self.frames.append((time.monotonic(), msg))
            if msg is None and time.monotonic() >= end:
                return

    def since(self, kind: str, t: float) -> list[mavlink.MAVLink_message]:
        return [m for w, m in self.frames if w >= t and m.get_type() == kind]

    def last(self, kind: str) -> mavlink.MAVLink_message | None:
        found = self.since(kind, -1.0)
        return found[-1] if found else None

    def command(self, command: int, *params: float, wait: float = 1.5) -> tuple[list[int], float]:
        values = list(params) + [0.0] * (7 - len(params))
        sent = time.monotonic()
        self.conn.mav.command_long_send(1, 1, command, 0, *values)
        self.pump(wait)
        return [m.result for m in self.since("COMMAND_ACK", sent) if m.command == command], sent

    def texts(self, since: float) -> list[str]:
        return [m.text for m in self.since("STATUSTEXT", since)]

    def param(self, name: str) -> mavlink.MAVLink_message | None:
        sent = time.monotonic()
        self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        self.pump(1.0)
        values = [m for m in self.since("PARAM_VALUE", sent) if m.param_id == name]
        return values[-1] if values else None

    def set_param(self, name: str, value: float, kind: int) -> mavlink.MAVLink_message | None:
        sent = time.monotonic()
        self.conn.mav.param_set_send(1, 1, name.encode(), value, kind)
        self.pump(1.0)
        values = [m for m in self.since("PARAM_VALUE", sent) if m.param_id == name]
        return values[-1] if values else None

    def attitude(self, thrust: float) -> None:
        self.conn.mav.set_attitude_target_send(0, 1, 1, 0b111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust)

    def fly(self, thrust_of, seconds: float, hz: float = 40.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.attitude(thrust_of())
            self.pump(1.0 / hz)

    def up(self) -> float:
        p = self.last("LOCAL_POSITION_NED")
        return -p.z if p is not None else 0.0


def main(port: int = 14650) -> int:
    v = Link(port)
    v.conn.wait_heartbeat(timeout=120)
    boot = time.monotonic()
    v.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    v.pump(2.5)
    beat = v.last("HEARTBEAT")
    report(
        "HEARTBEAT type/autopilot/sys/comp", (beat.type, beat.autopilot, beat.get_srcSystem(), beat.get_srcComponent())
    )
    report("HEARTBEAT base_mode/custom_mode/system_status", (beat.base_mode, beat.custom_mode, beat.system_status))
    kinds = sorted({m.get_type() for _, m in v.frames})
    report("streamed unasked (first 2.5 s)", kinds)
    for name in (
        "GUID_OPTIONS",
        "GUID_TIMEOUT",
        "MOT_THST_HOVER",
        "ARMING_SKIPCHK",
        "WP_SPD_UP",
        "WP_SPD_DN",
        "LAND_SPD_MS",
        "LAND_SPEED",
        "DISARM_DELAY",
        "PILOT_SPD_UP",
    ):
        p = v.param(name)
        report(
            f"PARAM {name} value/type/count",
            None if p is None else (round(p.param_value, 4), p.param_type, p.param_count),
        )
    acks, sent = v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    version = v.since("AUTOPILOT_VERSION", sent)
    report("REQUEST_MESSAGE(AUTOPILOT_VERSION) acks", acks)
    if version:
        report(
            "AUTOPILOT_VERSION flight_sw_version/capabilities",
            (hex(version[-1].flight_sw_version), version[-1].capabilities),
        )
    for command in (mavlink.MAV_CMD_USER_1, mavlink.MAV_CMD_USER_5):
        report(f"unknown command {command} acks", v.command(command)[0])
    acks, sent = v.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99)
    report("DO_SET_MODE 99 acks / texts", (acks, v.texts(sent)))
    acks, sent = v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, 1e4)
    report("SET_MESSAGE_INTERVAL(ODOMETRY) acks / texts", (acks, v.texts(sent)))
    for message, hz in (
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100.0),
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 200.0),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, 250.0),
        (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0),
        (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2.0),
    ):
        report(
            f"SET_MESSAGE_INTERVAL({message}, {hz:g} Hz) acks",
            v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message, 1e6 / hz)[0],
        )
    acks, sent = v.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED_NOGPS)
    report("DO_SET_MODE GUIDED_NOGPS acks", acks)
    while True:  # arming refused until the EKF is ready
        acks, sent = v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, wait=1.0)
        if acks == [0]:
            report("arming accepted at [s after first HEARTBEAT]", round(sent - boot, 1))
            break
        texts = v.texts(sent)
        if texts:
            report(f"arm refused at {sent - boot:5.1f} s: acks/text", (acks, texts[:2]))
        if time.monotonic() - boot > 90:
            report("arming", "never accepted in 90 s")
            return 1
        v.pump(2.0)
    first_position = v.since("LOCAL_POSITION_NED", boot)
    report(
        "first LOCAL_POSITION_NED at [s]",
        round(next(w for w, m in v.frames if m.get_type() == "LOCAL_POSITION_NED") - boot, 1)
        if first_position
        else None,
    )
    t0 = time.monotonic()
    v.pump(3.0)
    for kind in (
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "EXTENDED_SYS_STATE",
        "SYS_STATUS",
        "HEARTBEAT",
    ):
        stamps = (
            [m.time_boot_ms for m in v.since(kind, t0)]
            if kind not in ("EXTENDED_SYS_STATE", "SYS_STATUS", "HEARTBEAT")
            else []
        )
        count = len(v.since(kind, t0))
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-3) if len(stamps) > 2 else count / 3.0
        report(f"{kind} delivered [Hz]", round(rate, 1))
    quats = {m.time_boot_ms for m in v.since("ATTITUDE_QUATERNION", t0)}
    positions = {m.time_boot_ms for m in v.since("LOCAL_POSITION_NED", t0)}
    report("LOCAL_POSITION_NED stamps also on an ATTITUDE_QUATERNION", f"{len(quats & positions)}/{len(positions)}")
    # landed state and attitude outside GUIDED: STABILIZE, armed; thrust 0.9 asked
    v.command(mavlink.MAV_CMD_DO_SET_MODE, 1, STABILIZE)
    v.fly(lambda: 0.9, 2.0)
    report("STABILIZE + SET_ATTITUDE_TARGET 0.9 for 2 s: up [m]", round(v.up(), 3))
    v.command(mavlink.MAV_CMD_DO_SET_MODE, 1, GUIDED_NOGPS)
    report("armed after the mode changes", bool(v.last("HEARTBEAT").base_mode & 128))
    if not v.last("HEARTBEAT").base_mode & 128:
        v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    landed = [(0.0, v.last("EXTENDED_SYS_STATE").landed_state)]
    start = time.monotonic()

    def note_landed() -> None:
        state = v.last("EXTENDED_SYS_STATE").landed_state
        if state != landed[-1][1]:
            landed.append((round(time.monotonic() - start, 1), state))

    def climb(thrust: float, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            v.fly(lambda: thrust, 0.1)
            note_landed()

    climb(0.8, 6.0)  # climb-rate semantics (GUID_OPTIONS 0): 0.8 → 0.6 · WP_SPD_UP
    vz = [-m.vz for m in v.since("LOCAL_POSITION_NED", time.monotonic() - 1.0)]
    report("GUID_OPTIONS 0, thrust 0.8: climb [m/s] / up [m]", (round(float(np.mean(vz)), 2), round(v.up(), 2)))
    climb(0.5, 3.0)
    vz = [-m.vz for m in v.since("LOCAL_POSITION_NED", time.monotonic() - 1.0)]
    report("GUID_OPTIONS 0, thrust 0.5: climb [m/s]", round(float(np.mean(vz)), 2))
    climb(0.8, 1.0)
    stopped = time.monotonic()  # setpoints stop while climbing: GUID_TIMEOUT
    v.pump(6.0)
    samples = [(w - stopped, -m.vz) for w, m in v.frames if w >= stopped and m.get_type() == "LOCAL_POSITION_NED"]
    slow = next((round(t, 1) for t, vz in samples if abs(vz) < 0.2), None)
    report("setpoints stopped while climbing: |vz| < 0.2 after [s]", slow)
    report("mode after GUID_TIMEOUT", v.last("HEARTBEAT").custom_mode)
    acks, sent = v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    report("disarm in the air: acks / texts", (acks, v.texts(sent)))
    acks, _ = v.command(mavlink.MAV_CMD_DO_SET_MODE, 1, LAND)
    report("DO_SET_MODE LAND acks", acks)
    touchdown = None
    end = time.monotonic() + 60.0
    while time.monotonic() < end and v.last("HEARTBEAT").base_mode & 128:
        v.pump(0.1)
        note_landed()
        if touchdown is None and v.up() < 0.05:
            touchdown = time.monotonic()
    report("landed_state sequence (s, state)", [(t, _LANDED.get(s, s)) for t, s in landed])
    if touchdown is not None:
        report("LAND: disarmed after touchdown [s]", round(time.monotonic() - touchdown, 1))
    report("mode after the landing", v.last("HEARTBEAT").custom_mode)
    report(
        "HEARTBEAT base_mode/system_status landed", (v.last("HEARTBEAT").base_mode, v.last("HEARTBEAT").system_status)
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(*(int(a) for a in sys.argv[1:2])))
