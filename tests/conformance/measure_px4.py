"""Measure what an emulation of PX4 needs, on a running vehicle (real PX4 SITL or fcplant).

    python tests/conformance/measure_px4.py [API [GCS]]   # HOST:PORT, default 127.0.0.1:14580 127.0.0.1:18570

Start the vehicle first (``../shared/px4-sitl/run WORKDIR`` for PX4; ``fcplant`` for ours);
the script writes to its API port and prints one line per measurement: the identity at boot,
AUTOPILOT_VERSION, the acks, the ODOMETRY stream at 250 Hz asked, its frames, and a vertical
hop flown in OFFBOARD attitude mode (take-off, a disarm tried in the air, a landing, how long the
land detector takes at minimum thrust, the disarm accepted). The vehicle flies: give it a fresh
WORKDIR. The figures are what ``docs/px4.md`` tabulates under "measured on PX4 SITL".
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

if __package__ in (None, ""):  # run as a script: the tests' support package is beside this folder
    sys.path.insert(0, __file__.rsplit("/", 2)[0])
from support.vehicle_probe import HeightHold, Vehicle, custom_main_mode  # noqa: E402  (a script and a test helper)

_LANDED = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


def report(name: str, value: object) -> None:
    print(f"{name:<44} {value}", flush=True)


def rate_hz(vehicle: Vehicle, kind: str, seconds: float) -> float:
    since = time.monotonic()
    time.sleep(seconds)
    frames = vehicle.frames(kind, since)
    return len(frames) / seconds


def latest(vehicle: Vehicle, kind: str) -> mavlink.MAVLink_message:
    msg = vehicle.wait_for(kind, timeout=2.0, since=time.monotonic() - 0.5)
    assert msg is not None, f"no {kind}"
    return msg


def main(api: str = "127.0.0.1:14580", gcs: str = "127.0.0.1:18570") -> int:
    with Vehicle(api) as v, Vehicle(gcs) as ground:
        ground.heartbeat(timeout=60.0)
        beat = v.heartbeat(timeout=60.0)
        report("HEARTBEAT type/autopilot/sys/comp", (beat.type, beat.autopilot, beat.get_srcSystem(), beat.get_srcComponent()))
        report("HEARTBEAT custom_mode (main, sub)", f"0x{beat.custom_mode:08x} {custom_main_mode(beat.custom_mode)}")
        report("HEARTBEAT base_mode / system_status", (beat.base_mode, beat.system_status))
        time.sleep(3.0)
        heartbeats = v.frames("HEARTBEAT", time.monotonic() - 3.0)
        report("HEARTBEAT rate [Hz] (API link)", round(len([f for f in heartbeats if f.msg.get_srcComponent() == 1]) / 3.0, 2))

        acks, sent = v.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        version = v.wait_for("AUTOPILOT_VERSION", since=sent, timeout=2.0)
        report("REQUEST_MESSAGE(148) acks", acks)
        if version is not None:
            sw = version.flight_sw_version
            report("AUTOPILOT_VERSION flight_sw_version", f"0x{sw:08x} = {sw >> 24}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF} type {sw & 0xFF}")
            caps = version.capabilities
            names = [name[len("MAV_PROTOCOL_CAPABILITY_"):] for name, value in vars(mavlink).items()
                     if name.startswith("MAV_PROTOCOL_CAPABILITY_") and isinstance(value, int)
                     and name != "MAV_PROTOCOL_CAPABILITY_ENUM_END" and caps & value]
            report("AUTOPILOT_VERSION capabilities", f"0x{caps:x} {sorted(names)}")
            # MAVLink's SET_ACTUATOR_TARGET capability was value 1024 (bit 10, now RESERVED3); 32 is FTP.
            report("  SET_ACTUATOR_TARGET (1024) / FTP (32) set", (bool(caps & 1024), bool(caps & 32)))
            report("AUTOPILOT_VERSION vendor/product/uid", (version.vendor_id, version.product_id, version.uid))

        report("MAV_CMD_USER_1 acks", v.command(mavlink.MAV_CMD_USER_1)[0])
        report("DO_SET_MODE POSCTL acks (disarmed)", v.set_mode(3)[0])
        time.sleep(1.5)   # HEARTBEAT comes at 1 Hz
        report("mode 1.5 s after POSCTL", v.mode())
        acks, sent = v.set_mode(6)
        time.sleep(1.5)
        report("DO_SET_MODE OFFBOARD, no setpoints: acks", acks)
        report("  mode after 1.5 s", v.mode())
        report("  STATUSTEXT API / GCS link", (v.texts(sent), ground.texts(sent)))
        acks, sent = v.arm(True)
        report("  arm (OFFBOARD asked, no setpoints): acks", acks)
        time.sleep(0.5)
        report("  STATUSTEXT API / GCS link", (v.texts(sent), ground.texts(sent)))
        v.set_mode(4, 3)

        report("SET_MESSAGE_INTERVAL ODOMETRY 250 Hz acks", v.set_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, 250.0))
        v.set_interval(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 10.0)
        v.set_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
        report("ODOMETRY rate [Hz] with 250 asked", round(rate_hz(v, "ODOMETRY", 3.0), 1))
        odometry = v.frames("ODOMETRY", time.monotonic() - 1.0)
        o = odometry[-1].msg
        report("ODOMETRY frame_id / child_frame_id", (o.frame_id, o.child_frame_id))
        report("ODOMETRY estimator_type / quality", (o.estimator_type, o.quality))
        steps = np.diff([f.msg.time_usec for f in odometry]) * 1e-6
        report("ODOMETRY time_usec step [ms] median/min/max", (round(float(np.median(steps)) * 1e3, 2),
                                                           round(float(steps.min()) * 1e3, 2), round(float(steps.max()) * 1e3, 2)))
        report("ODOMETRY at rest z / vz [m, m/s]", (round(o.z, 3), round(o.vz, 3)))
        report("ODOMETRY pose_covariance[0] / velocity_covariance[0]", (o.pose_covariance[0], o.velocity_covariance[0]))
        report("landed_state at boot", _LANDED.get(v.landed_state(), "none"))

        # ---- a hop in OFFBOARD attitude mode
        hold = HeightHold(v)

        def setpoint() -> tuple[tuple[float, float, float, float], float, tuple[float, float, float], bool]:
            return (1.0, 0.0, 0.0, 0.0), hold.thrust(), (0.0, 0.0, 0.0), True

        v.setpoint = setpoint
        v.start_stream(50.0)
        time.sleep(1.0)
        acks, sent = v.set_mode(6)
        report("DO_SET_MODE OFFBOARD with stream: acks", acks)
        report("  mode in HEARTBEAT", v.wait_mode(6, 3.0) and v.mode())
        acks, sent = v.arm(True)
        report("arm in OFFBOARD: acks", acks)
        time.sleep(0.5)
        report("  STATUSTEXT API / GCS link", (v.texts(sent), ground.texts(sent)))
        beat = v.heartbeat()
        report("  HEARTBEAT base_mode / system_status armed", (beat.base_mode, beat.system_status))
        time.sleep(0.5)
        report("landed_state armed on the ground", _LANDED.get(v.landed_state(), "none"))
        hold.fixed, hold.target_up = None, 2.0
        t0 = time.monotonic()
        states = []
        while time.monotonic() - t0 < 8.0:
            states.append((time.monotonic() - t0, v.landed_state()))
            time.sleep(0.25)
        changes = [(round(t, 2), _LANDED.get(s)) for i, (t, s) in enumerate(states) if i == 0 or s != states[i - 1][1]]
        report("landed_state during take-off [s, state]", changes)
        p = latest(v, "LOCAL_POSITION_NED")
        report("estimated height after 8 s [m]", round(-p.z, 2))

        # velocity frame: fly sideways tilted, compare ODOMETRY velocity with LOCAL_POSITION_NED's
        tilt = math.radians(10.0)
        q_tilted = (math.cos(tilt / 2), 0.0, -math.sin(tilt / 2), 0.0)   # pitch forward (FRD)
        v.setpoint = lambda: (q_tilted, hold.thrust() / math.cos(tilt), (0.0, 0.0, 0.0), True)
        time.sleep(2.0)
        o, p = latest(v, "ODOMETRY"), latest(v, "LOCAL_POSITION_NED")
        report("tilted: ODOMETRY v vs LOCAL_POSITION_NED v", ([round(x, 2) for x in (o.vx, o.vy, o.vz)],
                                                          [round(x, 2) for x in (p.vx, p.vy, p.vz)]))
        v.setpoint = setpoint
        time.sleep(3.0)

        # body rates in SET_ATTITUDE_TARGET, not ignored: yaw rate 1 rad/s with a fixed yaw-0 attitude
        att0 = latest(v, "ATTITUDE")
        v.setpoint = lambda: ((1.0, 0.0, 0.0, 0.0), hold.thrust(), (0.0, 0.0, 1.0), False)
        time.sleep(2.0)
        att1 = latest(v, "ATTITUDE")
        yaws = [f.msg.yawspeed for f in v.frames("ATTITUDE", time.monotonic() - 1.5)]
        report("yaw rate 1 rad/s sent, yaw 0 held: yaw [deg] before/after", (round(math.degrees(att0.yaw), 1), round(math.degrees(att1.yaw), 1)))
        report("  measured yaw rate mean/max [rad/s]", (round(float(np.mean(yaws)), 2), round(float(np.max(yaws)), 2)))
        v.setpoint = setpoint
        time.sleep(3.0)

        acks, sent = v.arm(False)
        report("disarm in the air: acks", acks)
        time.sleep(0.5)
        report("  STATUSTEXT API / GCS link", (v.texts(sent), ground.texts(sent)))
        report("mode command in air: acks count", len(v.set_mode(6)[0]))

        # offboard loss in the air: the stream stops
        v.stop_stream()
        stopped = time.monotonic()
        left = None
        while time.monotonic() - stopped < 5.0:
            if v.mode()[0] != 6:
                left = time.monotonic() - stopped
                break
            time.sleep(0.05)
        report("setpoints stopped in air: OFFBOARD left after [s]", None if left is None else round(left, 2))
        time.sleep(0.5)
        beat = v.heartbeat()
        report("  mode / system_status then", (custom_main_mode(beat.custom_mode), beat.system_status))
        report("  STATUSTEXT API / GCS link", (v.texts(stopped), ground.texts(stopped)))
        v.start_stream(50.0)
        time.sleep(1.0)
        report("  back to OFFBOARD: acks", v.set_mode(6)[0])

        # landing: descend at 0.5 m/s, then minimum thrust once on the ground
        hold.target_up = None
        t0 = time.monotonic()
        states = []
        while time.monotonic() - t0 < 12.0:
            states.append((time.monotonic() - t0, v.landed_state(), latest(v, "LOCAL_POSITION_NED")))
            if states[-1][1] == 1:
                break
            time.sleep(0.25)
        changes = [(round(t, 2), _LANDED.get(s), round(-p.z, 2)) for i, (t, s, p) in enumerate(states)
                   if i == 0 or s != states[i - 1][1]]
        report("landed_state descending at 0.5 m/s [s, state, h]", changes)
        for thrust in (0.2, 0.1, 0.05):
            hold.fixed = thrust
            t_cut = time.monotonic()
            landed_at = None
            while time.monotonic() - t_cut < 6.0:
                if v.landed_state() == 1:
                    landed_at = time.monotonic() - t_cut
                    break
                time.sleep(0.1)
            report(f"thrust {thrust}: ON_GROUND after [s]", None if landed_at is None else round(landed_at, 2))
            if landed_at is not None:
                break
        acks, sent = v.arm(False)
        report("disarm once ON_GROUND: acks", acks)
        time.sleep(0.5)
        report("  STATUSTEXT API / GCS link", (v.texts(sent), ground.texts(sent)))
        time.sleep(1.0)
        report("armed after", v.armed())
        v.stop_stream()
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
