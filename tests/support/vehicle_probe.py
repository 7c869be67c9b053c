"""A small MAVLink client for probing an autopilot's behaviour: real PX4 SITL or fcplant alike.

It plays the offboard program: it writes first to the vehicle's API port from a port of its
own (PX4 and fcplant both answer whoever writes to them), records every frame the vehicle sends
with the wall time it came, and offers the few actions a behaviour probe needs (commands with
all their acks, message intervals, a setpoint stream in a background thread).

Used by ``measure_px4.py`` (the measurement table of ``docs/px4.md``) and by the conformance
tests, so both judge a vehicle by exactly the same code.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

__all__ = ["Frame", "HeightHold", "Vehicle", "custom_main_mode", "OFFBOARD_MAIN_MODE"]

OFFBOARD_MAIN_MODE = 6
_RATE_IGNORE = 0b111       # ATTITUDE_TARGET_TYPEMASK_BODY_{ROLL,PITCH,YAW}_RATE_IGNORE


def custom_main_mode(custom_mode: int) -> tuple[int, int]:
    """PX4's (main mode, sub mode) of a HEARTBEAT custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


@dataclass(frozen=True)
class Frame:
    """One message from the vehicle and the wall time [s, time.monotonic] it arrived."""

    wall: float
    msg: mavlink.MAVLink_message


class Vehicle:
    """The vehicle at ``api`` (HOST:PORT it listens on, or ``udpin:HOST:PORT`` where a vehicle that
    sends first, as ArduPilot SITL does, sends to); frames recorded from construction on."""

    def __init__(self, api: str, system: int = 1, component: int = 1, name: str = "") -> None:
        self.system, self.component, self.name = system, component, name
        url = api if api.startswith("udpin:") else f"udpout:{api}"
        self._conn = mavutil.mavlink_connection(url, source_system=245, source_component=190, dialect="common")
        self._frames: list[Frame] = []
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._closed = threading.Event()
        self._reader = threading.Thread(target=self._read, name="vehicle-rx", daemon=True)
        self._reader.start()
        self._stream: threading.Thread | None = None
        self._stream_stop = threading.Event()
        self.setpoint: Callable[[], tuple[tuple[float, float, float, float], float, tuple[float, float, float], bool]] | None = None

    # ------------------------------------------------------------------ plumbing

    def _read(self) -> None:
        while not self._closed.is_set():
            msg = self._conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.system:
                continue
            with self._lock:
                self._frames.append(Frame(time.monotonic(), msg))

    def send(self, msg: mavlink.MAVLink_message) -> None:
        with self._send_lock:
            self._conn.mav.send(msg)

    def close(self) -> None:
        self.stop_stream()
        self._closed.set()
        self._reader.join(timeout=2.0)
        self._conn.close()

    def __enter__(self) -> Vehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ what came

    def frames(self, kind: str, since: float = -math.inf) -> list[Frame]:
        with self._lock:
            return [f for f in self._frames if f.wall >= since and f.msg.get_type() == kind]

    def wait_for(self, kind: str, condition: Callable[[mavlink.MAVLink_message], bool] = lambda m: True,
                 timeout: float = 5.0, since: float | None = None) -> mavlink.MAVLink_message | None:
        """The first ``kind`` frame since ``since`` (default: now) meeting ``condition``, or None."""
        start = time.monotonic() if since is None else since
        deadline = time.monotonic() + timeout
        while True:
            for frame in self.frames(kind, start):
                if condition(frame.msg):
                    return frame.msg
            if time.monotonic() > deadline:
                return None
            time.sleep(0.02)

    def heartbeat(self, timeout: float = 30.0) -> mavlink.MAVLink_message:
        """The vehicle's latest HEARTBEAT (waits for one, announcing ourselves until it comes)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.send(self._conn.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                      mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            beats = [f for f in self.frames("HEARTBEAT") if f.msg.get_srcComponent() == self.component]
            if beats:
                return beats[-1].msg
            time.sleep(0.2)
        raise TimeoutError(f"no HEARTBEAT from {self.system}/{self.component} in {timeout:g} s")

    def mode(self) -> tuple[int, int]:
        """(main, sub) mode of the latest HEARTBEAT."""
        return custom_main_mode(self.heartbeat().custom_mode)

    def armed(self) -> bool:
        return bool(self.heartbeat().base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def landed_state(self, timeout: float = 3.0) -> int | None:
        msg = self.wait_for("EXTENDED_SYS_STATE", timeout=timeout)
        return None if msg is None else msg.landed_state

    def texts(self, since: float) -> list[str]:
        return [f.msg.text for f in self.frames("STATUSTEXT", since)]

    # ------------------------------------------------------------------ asking

    def command(self, command: int, *params: float, wait: float = 1.5) -> tuple[list[int], float]:
        """Send COMMAND_LONG; the results of every COMMAND_ACK for it within ``wait`` s, and when it was sent."""
        values = list(params) + [0.0] * (7 - len(params))
        sent = time.monotonic()
        self.send(self._conn.mav.command_long_encode(self.system, self.component, command, 0, *values))
        first = self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout=wait, since=sent)
        if first is not None:
            time.sleep(min(0.5, wait))  # later acks of the same command
        acks = [f.msg.result for f in self.frames("COMMAND_ACK", sent) if f.msg.command == command]
        return acks, sent

    def set_param(self, name: str, value: float, kind: int, timeout: float = 3.0) -> mavlink.MAVLink_message | None:
        """PARAM_SET (the value as the vehicle's encoding wants it); the PARAM_VALUE answering it, or None."""
        sent = time.monotonic()
        self.send(self._conn.mav.param_set_encode(self.system, self.component, name.encode(), value, kind))
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout=timeout, since=sent)

    def get_param(self, name: str, timeout: float = 3.0) -> mavlink.MAVLink_message | None:
        sent = time.monotonic()
        self.send(self._conn.mav.param_request_read_encode(self.system, self.component, name.encode(), -1))
        return self.wait_for("PARAM_VALUE", lambda m: m.param_id == name, timeout=timeout, since=sent)

    def set_interval(self, message_id: int, hz: float) -> list[int]:
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / hz)[0]

    def set_mode(self, main: int, sub: int = 0) -> tuple[list[int], float]:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def arm(self, arm: bool) -> tuple[list[int], float]:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def wait_mode(self, main: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.mode()[0] == main:
                return True
            time.sleep(0.1)
        return False

    # ------------------------------------------------------------------ offboard setpoints

    def attitude_target(self, q_ned_frd: tuple[float, float, float, float], thrust: float,
                        body_rates_frd: tuple[float, float, float] = (0.0, 0.0, 0.0),
                        rates_ignored: bool = True) -> mavlink.MAVLink_message:
        return self._conn.mav.set_attitude_target_encode(
            int(time.monotonic() * 1e3) & 0xFFFFFFFF, self.system, self.component,
            _RATE_IGNORE if rates_ignored else 0, list(q_ned_frd), *body_rates_frd, thrust)

    def start_stream(self, hz: float = 50.0) -> None:
        """SET_ATTITUDE_TARGET at ``hz`` from ``self.setpoint()`` until :meth:`stop_stream`."""
        self.stop_stream()
        self._stream_stop.clear()

        def run() -> None:
            period = 1.0 / hz
            next_time = time.monotonic()
            while not self._stream_stop.is_set():
                if self.setpoint is not None:
                    q, thrust, rates, ignored = self.setpoint()
                    self.send(self.attitude_target(q, thrust, rates, ignored))
                next_time += period
                self._stream_stop.wait(max(0.0, next_time - time.monotonic()))

        self._stream = threading.Thread(target=run, name="vehicle-setpoints", daemon=True)
        self._stream.start()

    def stop_stream(self) -> None:
        if self._stream is not None:
            self._stream_stop.set()
            self._stream.join(timeout=2.0)
            self._stream = None

    def hold_level(self, thrust: float) -> None:
        """Stream a level attitude (yaw 0, rates ignored) at ``thrust``."""
        self.setpoint = lambda: ((1.0, 0.0, 0.0, 0.0), thrust, (0.0, 0.0, 0.0), True)


class HeightHold:
    """Thrust that holds an estimated height (or a descent rate), for a level hop in OFFBOARD.

    A PID on LOCAL_POSITION_NED's height, its integral finding the vehicle's hover thrust (PX4's
    SIH vehicle hovers at 0.49, fcplant's at 0.32), called from the setpoint thread.
    """

    def __init__(self, vehicle: Vehicle, hover_guess: float = 0.4) -> None:
        self.vehicle = vehicle
        self.hover_guess = hover_guess
        self.target_up: float | None = None   # None: descend at ``descent``
        self.descent = 0.5
        self.fixed: float | None = 0.0        # a fixed thrust instead (0 until told otherwise)
        self._integral = 0.0
        self._last = time.monotonic()

    def thrust(self) -> float:
        now = time.monotonic()
        dt, self._last = min(now - self._last, 0.1), now
        if self.fixed is not None:
            return self.fixed
        frames = self.vehicle.frames("LOCAL_POSITION_NED", now - 0.3)
        if not frames:
            return self.hover_guess
        p = frames[-1].msg
        up, v_up = -p.z, -p.vz
        if self.target_up is None:
            error_rate = -self.descent - v_up
            accel = 1.5 * error_rate
            self._integral = min(max(self._integral + 0.8 * error_rate * dt, -4.0), 4.0)
        else:
            error = self.target_up - up
            accel = 1.2 * error - 1.8 * v_up
            self._integral = min(max(self._integral + 0.8 * (error - v_up) * dt, -4.0), 4.0)
        return float(min(max(self.hover_guess * (1.0 + (accel + self._integral) / 9.81), 0.1), 0.8))
