"""A real MAVLink UDP relay between the service and a vehicle, which filters what the vehicle sends.

The vehicle (``fcplant``) sends to the relay's `vehicle_port`; the relay forwards each frame it
keeps to the service's port from a socket of its own and sends the service's answers back to
the vehicle's address. `keep(msg)` decides per frame (pymavlink message, vehicle to service);
the service's frames all pass. The filters below make a vehicle misbehave the way a real link
or autopilot can, without a fault knob in the vehicle: a land detector that never says landed,
a state stream that stops or slows mid-flight. Every HEARTBEAT the vehicle sends is recorded
(`heartbeats`: wall time, base_mode, custom_mode), also those the service no longer reads, and
the wall time of the last frame of each kind kept (`last_kept`). Wall times are `time.time()`,
the clock of run.json's events.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

Keep = Callable[[Any], bool]


class Relay:
    """The relay, running in a thread from `start()` to `close()` (module docstring)."""

    def __init__(self, service_port: int, keep: Keep) -> None:
        self.keep = keep
        self.heartbeats: list[tuple[float, int, int]] = []
        self.last_kept: dict[str, float] = {}
        self.dropped = 0
        self._service = ("127.0.0.1", service_port)
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind(("127.0.0.1", 0))
        self._service_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._service_side.bind(("127.0.0.1", 0))
        self.vehicle_port: int = self._vehicle_side.getsockname()[1]
        self._vehicle: tuple[str, int] | None = None
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavlink-relay", daemon=True)

    def start(self) -> Relay:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self._vehicle_side.close()
        self._service_side.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._vehicle_side, self._service_side], [], [], 0.1)
            for sock in ready:
                data, addr = sock.recvfrom(65536)
                if sock is self._vehicle_side:
                    self._vehicle = addr
                    kept = self._filtered(data)
                    if kept:
                        self._service_side.sendto(kept, self._service)
                elif self._vehicle is not None:
                    self._vehicle_side.sendto(data, self._vehicle)

    def _filtered(self, data: bytes) -> bytes:
        """The frames of one datagram that `keep` keeps (an unparsable datagram passes whole)."""
        messages = self._parser.parse_buffer(data) or []
        if not messages:
            return data
        kept = []
        for msg in messages:
            if msg.get_type() == "HEARTBEAT":
                self.heartbeats.append((time.time(), msg.base_mode, msg.custom_mode))
            if self.keep(msg):
                kept.append(msg.get_msgbuf())
                self.last_kept[msg.get_type()] = time.time()
            else:
                self.dropped += 1
        return b"".join(kept)


class InFlight:
    """The vehicle's time [s] since EXTENDED_SYS_STATE first said IN_AIR (None before), from
    the ODOMETRY timestamps that pass through the relay: when a fault starts."""

    def __init__(self) -> None:
        self.took_off: float | None = None
        self.now: float | None = None

    def see(self, msg: Any) -> float | None:
        kind = msg.get_type()
        if kind == "ODOMETRY":
            self.now = msg.time_usec * 1e-6
        elif (
            kind == "EXTENDED_SYS_STATE"
            and msg.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
            and self.took_off is None
            and self.now is not None
        ):
            self.took_off = self.now
        return None if self.took_off is None or self.now is None else self.now - self.took_off


def never_landed() -> Keep:
    """A land detector that never reports landed once the vehicle has flown: every
    EXTENDED_SYS_STATE saying ON_GROUND after the first IN_AIR is dropped."""
    flight = InFlight()

    def keep(msg: Any) -> bool:
        flown = flight.see(msg) is not None
        return not (
            flown and msg.get_type() == "EXTENDED_SYS_STATE" and msg.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        )

    return keep


def odometry_thinned(after_s: float, keep_one_in: int) -> Keep:
    """ODOMETRY from `after_s` of vehicle time in the air on: one in `keep_one_in` passes (0:
    none, the stream stops); everything else passes."""
    flight = InFlight()
    count = 0

    def keep(msg: Any) -> bool:
        nonlocal count
        in_air = flight.see(msg)
        if msg.get_type() != "ODOMETRY" or in_air is None or in_air < after_s:
            return True
        count += 1
        return keep_one_in > 0 and count % keep_one_in == 0

    return keep
