"""The plant's asyncio shell: the emulated PX4-like autopilot on its two MAVLink links.

Wiring only; decisions live in the pure modules (`modes`, `setpoints`, `core`, `params`,
`telemetry`). The server keeps the clock and the links and routes what they receive; the
vehicle behind it is :class:`plant.autopilot.vehicle.Vehicle`, commands go to
:mod:`plant.autopilot.commands`, parameters to :mod:`plant.autopilot.param_protocol`,
telemetry out through :mod:`plant.autopilot.streams`. Like PX4 SITL the vehicle (system 1, component 1) has

- an **API link** sending to 127.0.0.1:14540 (bound at 14580), where an offboard program listens;
- a **GCS link** sending to 127.0.0.1:14550 (bound at 18570), where a ground station listens;

both answer whoever writes to them, and what is not addressed to the autopilot alone is
forwarded to the other link (so a ground station talks to the flight-control service).

Clocks: real time (one control period of physics per wall-clock period) or **lockstep**, where
each valid setpoint advances the physics one control period and ODOMETRY goes out at once on
the setpoint's link. A setpoint stamped (SET_ATTITUDE_TARGET.time_boot_ms,
SET_ACTUATOR_CONTROL_TARGET.time_usec) with the time of an older state than the latest is
used for nothing but the stream check, so a client with two answers in flight still runs
deterministically; stamp 0 means unstamped (always a tick). When no setpoint has come for
``lockstep_wait_s`` of wall time the clock runs in real time until they resume, so the
offboard-loss failsafe still fires.

Hostile links: with ``signing_key`` both links sign what they send and refuse what is unsigned
(but HEARTBEAT), badly signed, replayed (one stream table for both links) or MAVLink 1; each
link takes at most ``*_rx_limit_hz`` frames/s from one peer (see :mod:`plant.link`).

Example::

    async with PlantServer(PlantConfig(lockstep=True)) as plant:
        await plant.wait_closed()
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot import commands, param_protocol, streams, telemetry
from plant.autopilot.config import API_DEFAULT, COMPONENT_ID, GCS_DEFAULT, SYSTEM_ID, PlantConfig, PlantStats
from plant.autopilot.core import AutopilotCore, Setpoint
from plant.autopilot.fidelity import TORQUE_EXTENSION, Fidelity
from plant.autopilot.modes import ModeState
from plant.autopilot.setpoints import (
    AttitudeSetpoint,
    InvalidSetpoint,
    attitude_setpoint_from_mavlink,
    position_setpoint_from_mavlink,
    torque_setpoint_from_mavlink,
)
from plant.autopilot.streams import Channel
from plant.autopilot.vehicle import Vehicle
from plant.link import MavlinkLink, Received, TlogWriter

__all__ = ["API_DEFAULT", "GCS_DEFAULT", "PlantConfig", "PlantServer", "PlantStats"]

_HEARTBEAT_PERIOD_S = 1.0
_REJECT_TEXT_PERIOD_S = 1.0  # wall clock: rejection STATUSTEXTs are for people
_EPOLL_MARGIN_S = 5e-5  # see _epoll_sleep
# what an offboard program flies with: attitude, torque (the extension) and position targets
_SETPOINT_KINDS = ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
_DEFAULTS = PlantConfig()


def _epoll_sleep(delay: float) -> float:
    """The asyncio sleep that wakes nearest ``delay`` [s] from now.

    The event loop's epoll rounds every timeout up to a whole millisecond, so sleeping
    ``delay`` wakes 0–1 ms late (0.5 ms on average, the clock's jitter). Asking for the
    nearest whole millisecond, a hair less so the loop's own time before epoll cannot
    round it up once more, wakes within ±0.5 ms instead, at no CPU cost; the next tick's
    deadline is still ``next_tick`` exactly, so nothing drifts.
    """
    return max(round(delay, 3) - _EPOLL_MARGIN_S, 0.0)


class PlantServer:
    """The emulated autopilot on its links: clock, routing, setpoint intake, counters.

    Use as an async context manager (it runs in a background task) or ``await serve()``.
    """

    def __init__(self, config: PlantConfig = _DEFAULTS, print_line: Callable[[str], None] | None = None) -> None:
        if not (math.isfinite(config.rate_hz) and 1.0 <= config.rate_hz <= 1.0 / config.dt):
            raise ValueError(
                f"control rate must be 1..{1.0 / config.dt:g} Hz (the physics rate), got {config.rate_hz:g}"
            )
        self.config = config
        self._print = print_line or (lambda line: None)
        self.vehicle = Vehicle(config, self._statustext)
        self.channels: list[Channel] = []
        self._setpoint_channel: Channel | None = None
        self._last_setpoint_wall = -math.inf
        self._next_heartbeat = 0.0
        self._rejected = 0
        self._accepted = 0
        self._stale = 0
        self._forwarded = 0
        self._internal_errors = 0
        self._ignored = 0
        self._last_rejection = ""
        self._last_reject_text_wall = -math.inf
        self._tlog: TlogWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self._stopped = asyncio.Event()

    # ------------------------------------------------------------------ the vehicle, seen from outside

    @property
    def core(self) -> AutopilotCore:
        return self.vehicle.core

    @property
    def modes(self) -> ModeState:
        return self.vehicle.modes

    @property
    def values(self) -> dict[str, float]:
        return self.vehicle.values

    @property
    def fidelity(self) -> Fidelity:
        return self.vehicle.fidelity

    @property
    def extensions(self) -> frozenset[str]:
        return self.vehicle.extensions

    @property
    def landed(self) -> bool:
        """On the ground as the autopilot judges it (see `Vehicle.landed`)."""
        return self.vehicle.landed

    @property
    def stats(self) -> PlantStats:
        return PlantStats(
            self._rejected,
            self._accepted,
            self._stale,
            self._forwarded,
            self._last_rejection,
            self._internal_errors,
            self._ignored,
        )

    @property
    def api_link(self) -> MavlinkLink | None:
        return next((c.link for c in self.channels if c.name == "api"), None)

    @property
    def gcs_link(self) -> MavlinkLink | None:
        return next((c.link for c in self.channels if c.name == "gcs"), None)

    # ------------------------------------------------------------------ lifecycle

    async def open(self) -> None:
        """Open the links (raises LinkUrlError for a bad or busy address)."""
        if self.config.tlog is not None:
            self._tlog = TlogWriter(self.config.tlog)
        self.channels = await streams.open_channels(self.config, self.vehicle, self._tlog)

    async def serve(self) -> None:
        """Run until cancelled: receive on every link and keep the clock."""
        if not self.channels:
            await self.open()
        try:
            async with asyncio.TaskGroup() as group:
                for channel in self.channels:
                    group.create_task(self._receive(channel), name=f"plant-rx-{channel.name}")
                group.create_task(self._clock(), name="plant-clock")
        finally:
            for channel in self.channels:
                await channel.link.close()
            if self._tlog is not None:
                self._tlog.close()
            self._stopped.set()

    async def __aenter__(self) -> PlantServer:
        await self.open()
        self._task = asyncio.get_running_loop().create_task(self.serve(), name="plant")
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass

    async def wait_closed(self) -> None:
        await self._stopped.wait()

    # ------------------------------------------------------------------ clock

    async def _clock(self) -> None:
        loop = asyncio.get_running_loop()
        period = self.core.control_period
        next_tick = loop.time()
        while True:
            if self.config.lockstep:
                # While setpoints come they are the clock: sleep until the stream would count
                # as stopped, not every period (a wake-up per period costs the lockstep loop).
                resume = self._last_setpoint_wall + self.config.lockstep_wait_s
                if loop.time() < resume:
                    await asyncio.sleep(resume - loop.time())
                    next_tick = loop.time()
                    continue
            next_tick += period
            delay = next_tick - loop.time()
            if delay < -5 * period:  # fell behind (a slow machine): carry on, do not burst
                next_tick = loop.time()
                delay = 0.0
            await asyncio.sleep(_epoll_sleep(delay))
            if self.config.lockstep and loop.time() - self._last_setpoint_wall < self.config.lockstep_wait_s:
                continue  # a setpoint came while sleeping: it is the clock again
            self._advance()

    def _advance(self) -> None:
        """One control period of physics, then the estimate, modes and telemetry at the new time.

        Lockstep at px4 fidelity advances to the next estimate (ODOMETRY is what answers a
        setpoint, and PX4 gives one per estimator cycle).
        """
        vehicle = self.vehicle
        while True:
            state = vehicle.step()
            self._send_telemetry(state.t)
            if not (self.config.lockstep and vehicle.fidelity.estimator_timing and not vehicle.new_estimate):
                return

    # ------------------------------------------------------------------ sending

    def _snapshot(self) -> telemetry.Snapshot:
        return streams.snapshot(self.vehicle, self.channels, self._rejected)

    def _send_telemetry(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = max(self._next_heartbeat + _HEARTBEAT_PERIOD_S, now)
            for channel in self.channels:
                channel.link.send(streams.heartbeat(channel.link.mav, self.vehicle))
        every_step = None  # lockstep: ODOMETRY answers each setpoint on the link it came on
        if self.config.lockstep:
            every_step = self._setpoint_channel or next((c for c in self.channels if c.name == "api"), None)
        streams.send_due(self.channels, self.vehicle, every_step, self._snapshot)

    def _statustext(self, severity: int, text: str) -> None:
        self._print(text)
        for channel in self.channels:
            channel.link.send(telemetry.statustext(channel.link.mav, severity, text))

    # ------------------------------------------------------------------ receiving

    async def _receive(self, channel: Channel) -> None:
        async for rx in channel.link.messages():
            try:
                self._on_message(channel, rx)
            except Exception as exc:  # noqa: BLE001 - no frame may take the vehicle down (the fuzz counts these)
                self._internal_errors += 1
                self._statustext(mavlink.MAV_SEVERITY_ERROR, f"Internal error on {rx.msg.get_type()}: {exc!r}")

    def _on_message(self, channel: Channel, rx: Received) -> None:
        msg = rx.msg
        if isinstance(msg, mavlink.MAVLink_unknown):
            self._forward(channel, rx)
            return
        if msg.get_srcSystem() == SYSTEM_ID and msg.get_srcComponent() == COMPONENT_ID:
            return  # our own frame come back round
        target_system = getattr(msg, "target_system", None)
        target_component = getattr(msg, "target_component", None)
        # PX4's rule: forward unless addressed to this autopilot alone.
        if not (target_system == SYSTEM_ID and target_component in (COMPONENT_ID, None)):
            self._forward(channel, rx)
        kind = msg.get_type()
        if kind == "SET_ACTUATOR_CONTROL_TARGET" and TORQUE_EXTENSION not in self.extensions:
            self._ignored += 1  # PX4 >= 1.14 has no handler for it: dropped, silently, as there
            return
        if kind in _SETPOINT_KINDS:
            self._on_setpoint(channel, msg)  # a wrong target is counted as a rejection there
            return
        if target_system not in (None, 0, SYSTEM_ID) or target_component not in (None, 0, COMPONENT_ID):
            return
        handler = self._HANDLERS.get(kind)
        if handler is None:
            return
        try:
            handler(self, channel, msg)
        except Exception as exc:  # noqa: BLE001 - one bad request must not take the vehicle down
            self._internal_errors += 1
            self._statustext(mavlink.MAV_SEVERITY_ERROR, f"Internal error on {kind}: {exc!r}")
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._ack(channel, msg, mavlink.MAV_RESULT_FAILED)

    def _forward(self, source: Channel, rx: Received) -> None:
        for channel in self.channels:
            if channel is not source:
                channel.link.send_raw(rx.raw)
                self._forwarded += 1

    # ------------------------------------------------------------------ setpoints

    def _on_setpoint(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        vehicle = self.vehicle
        try:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                state = vehicle.core.state
                setpoint: Setpoint = position_setpoint_from_mavlink(
                    msg, SYSTEM_ID, COMPONENT_ID, state.position.tolist(), float(state.euler[2])
                )
            elif msg.get_type() == "SET_ATTITUDE_TARGET":
                held = vehicle.offboard_setpoint
                previous = held if isinstance(held, AttitudeSetpoint) else None
                setpoint = attitude_setpoint_from_mavlink(msg, SYSTEM_ID, COMPONENT_ID, previous)
            else:
                setpoint = torque_setpoint_from_mavlink(msg, SYSTEM_ID, COMPONENT_ID)
        except InvalidSetpoint as why:
            self._reject(str(why))
            return
        if not vehicle.takes(setpoint):
            self._ignored += 1
            return
        self._accepted += 1
        vehicle.heard_target()
        if self.config.lockstep and self._is_stale(msg, vehicle.core.state.t):
            # An answer to an older state (two in flight): advancing on it would make the run
            # depend on timing. The answer to the latest state is on its way — and if it never
            # comes (a lost frame), stale answers alone let the clock fall back to real time.
            self._stale += 1
            return
        self._last_setpoint_wall = time.monotonic()
        vehicle.fly(setpoint)
        self._setpoint_channel = channel
        if self.config.lockstep:
            self._advance()

    def _is_stale(self, msg: mavlink.MAVLink_message, now: float) -> bool:
        """Whether a setpoint's stamp names a state before the latest one (0: unstamped)."""
        if msg.get_type() in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
            stamp, resolution = msg.time_boot_ms * 1e-3, 1e-3
        else:
            stamp, resolution = msg.time_usec * 1e-6, 1e-6
        return bool(stamp > 0.0 and stamp < now - 0.5 * self.core.control_period - resolution)

    def _reject(self, reason: str) -> None:
        self._rejected += 1
        self._last_rejection = reason
        wall = time.monotonic()
        if wall - self._last_reject_text_wall >= _REJECT_TEXT_PERIOD_S:
            self._last_reject_text_wall = wall
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Setpoint rejected ({self._rejected}): {reason}")

    # ------------------------------------------------------------------ commands and parameters

    def _ack(self, channel: Channel, msg: mavlink.MAVLink_message, result: int) -> None:
        channel.link.send(
            channel.link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _on_command(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        result = commands.command_result(self.vehicle, channel, msg)
        # PX4 acks a mode command twice (its MAVLink receiver, then its commander)
        for _ in range(self.fidelity.mode_acks if msg.command == mavlink.MAV_CMD_DO_SET_MODE else 1):
            self._ack(channel, msg, result)
        requested = commands.requested_message(msg)
        if requested is not None and result == commands.Result.ACCEPTED:
            streams.send_requested(channel, self.vehicle, requested, self._snapshot)

    def _on_set_mode(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        commands.mode_from_set_mode(self.vehicle, msg)

    def _on_timesync(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulation) clock in ns
            channel.link.send(channel.link.mav.timesync_encode(int(self.core.state.t * 1e9), msg.ts1))

    def _on_param_request_list(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        param_protocol.on_param_request_list(channel.link, self.vehicle, msg)

    def _on_param_request_read(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        param_protocol.on_param_request_read(channel.link, self.vehicle, msg)

    def _on_param_set(self, channel: Channel, msg: mavlink.MAVLink_message) -> None:
        param_protocol.on_param_set(channel.link, self.vehicle, msg)

    _HANDLERS: dict[str, Callable[[PlantServer, Channel, mavlink.MAVLink_message], None]] = {
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_MODE": _on_set_mode,
        "TIMESYNC": _on_timesync,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
    }
