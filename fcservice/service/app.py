"""The flight-control service's shell: the link, the tasks and the wiring; decisions live elsewhere
(`vehicle/`: trust and the autopilot profile; `supervisor`: the law and the guard, the one
switch path; `mission`: the flow, with `fcservice.guidance.phases`; `fcservice.setpoint` and
`fcservice.flightlog`: the setpoint boundary and tick sample shared with the simulator;
`runfiles`, `commands`, `cli`). docs/architecture.md has the map.

Tasks, all named, under one TaskGroup: ``mavlink-rx``, ``control`` (one step per new vehicle
state, so it ticks in the vehicle's time, lockstep or sped up; no state within `_RESEND_AFTER`:
the last setpoint again, which keeps a lockstep plant stepping and a real one in offboard),
``heartbeat``, ``params-out`` (paced lists), ``link-watchdog``, the mission (restarted after a
link loss: 3 s of wall-clock silence, or no heartbeat for 3 s of vehicle and wall time, or the
vehicle's clock starting again) and, with a broker, ``mqtt``. Only ``control`` sends setpoints.
SIGINT/SIGTERM: NAV_LAND; without an answer the stream's end triggers the offboard failsafe.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.cascade import warm_up
from fcservice.control.laws import law_id
from fcservice.control.types import ControlInputError, VehicleState
from fcservice.errors import UserError
from fcservice.flightlog import AUTOPILOT_BASELINE_ID, encode_meta, encode_tick, tick_sample
from fcservice.guidance import phases
from fcservice.service.commands import OUR_IDS, Commander
from fcservice.service.loop_timing import LoopTiming, record_tick
from fcservice.service.mission import (
    FlightAborted,
    Mission,
    NoVehicle,
    OffboardLeft,
    OutputRefused,
    StateLost,
    VehicleLost,
)
from fcservice.service.options import ServiceOptions, initial_store, scenario_of
from fcservice.service.param_server import ParamReply, handle_param_message, param_value_message
from fcservice.service.params import lookup, parameters, save_params
from fcservice.service.runfiles import RunFiles, run_summary
from fcservice.service.statustext import printable, statustext_messages
from fcservice.service.supervisor import Event, GainsRefused, GuardTookOver, LawSwitched, Supervisor
from fcservice.service.vehicle import trust
from fcservice.service.vehicle.profile import AutopilotProfile, NoProfileError, profile_for, profile_named
from fcservice.service.vehicle.status import VehicleStatus
from fcservice.setpoint import command_to_setpoint
from plant.frames import quat_to_euler
from plant.link import LinkUrlError, MavlinkLink, Received
from plant.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from fcservice.service.mqtt import BrokerConfig

__all__ = ["FlightService", "printable", "statustext_messages", "HEARTBEAT_LOSS_S"]

log = logging.getLogger(__name__)

HEARTBEAT_LOSS_S = 3.0
# s wall without a new state: send the last setpoint again, so offboard (≥ 2 Hz) survives a
# slow stream; longer than a lockstep plant's own fallback (0.2 s), so lockstep stays 1:1.
_RESEND_AFTER = 0.3
_MAX_SPOOFERS = 1024  # spoofing addresses remembered (the oldest forgotten first)
#: s of wall time the vehicle may go on talking (heartbeat, other telemetry) without sending a
#: new state while setpoints stream: then the state stream has stopped (`StateLost`). Wall
#: time, as a stopped stream has no vehicle time of its own; measured against the vehicle's
#: other messages, so a stall of the service's own loop (all messages late alike) is no loss.
STATE_LOSS_S = 0.5
_SEVERITY_LEVEL = {mavlink.MAV_SEVERITY_CRITICAL: logging.CRITICAL, mavlink.MAV_SEVERITY_WARNING: logging.WARNING}


class FlightService:
    """The service's shell: owns the link, the run files, the parameters and the tasks."""

    def __init__(self, options: ServiceOptions, run_dir: Path,
                 progress: Callable[[str], None] | None = None) -> None:
        self.options = options
        self.run_dir = run_dir
        self.files = RunFiles(run_dir)
        self.progress = progress or (lambda text: None)
        self.store = initial_store(options)
        self.status = VehicleStatus()
        self.profile: AutopilotProfile | None = None
        self.phase: phases.Phase = phases.Idle()
        self.supervisor: Supervisor | None = None
        self.scenario_name = scenario_of(options, self.store)
        self.scenario: Scenario | None = load_scenario(self.scenario_name) if self.scenario_name else None
        self.mission = Mission(self)
        self.output_enabled = False
        self.timing = LoopTiming(nominal_period=1.0 / int(self.store["FC_RATE_HZ"]))
        self.last_setpoint: Any = None
        self._last_sent_time: float | None = None  # vehicle time of the last setpoint sent (`_report_gap`)
        self.scenario_time: float | None = None
        self.skipped_ticks = 0
        self.events: list[dict[str, Any]] = []
        self.notes: dict[str, str] = {}  # what the vehicle cannot do, for run.json and the report
        self.link: MavlinkLink | None = None
        self.telemetry: Any = None
        self.result: str = "not flown"
        self.lost = False
        self.refused: Counter[str] = Counter()  # frames not obeyed: spoofed, stray COMMAND_ACKs
        self._new_state = asyncio.Event()
        self._losses = 0
        self._losses_seen = 0
        self.commander = Commander(self.status, self.check_link)
        self._acks = self.commander.acks
        # what the mission asks of the vehicle
        self.command, self.command_ok = self.commander.command, self.commander.command_ok
        self.until, self.sim_wait, self.sim_wait_for = (self.commander.until, self.commander.sim_wait,
                                                        self.commander.sim_wait_for)
        self._param_queue = 2 * len(parameters())  # parameter replies waiting: two full lists
        self._param_out: deque[Any] = deque(maxlen=self._param_queue)
        self._param_ready = asyncio.Event()
        self._stop = asyncio.Event()
        self._t0 = 0.0  # vehicle time of scenario time 0
        self._log_until = math.inf  # scenario time after which no FCTICK is written
        self._rate_said = False
        self._state_wall = -math.inf  # wall time of the last new state
        self.state_loss: str | None = None  # why the state stream counts as stopped (StateLost)
        self.offboard_held = False  # the mission confirmed offboard and flies in it
        self.offboard_left: str | None = None  # how the autopilot left offboard by itself (OffboardLeft)
        self._spoofers: dict[trust.Address, None] = {}  # addresses caught spoofing (insertion-ordered set)
        self._statustext_id = 0

    @property
    def tlog(self) -> Any:
        return self.files.tlog

    # ------------------------------------------------------------------ telling the user

    def event(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO, **data: Any) -> None:
        """Something worth telling the user: console, log, run.json, STATUSTEXT and MQTT."""
        self.events.append({"wall_time": time.time(), "sim_time": self.status.state_time, "event": text, **data})
        self.progress(text)
        log.log(_SEVERITY_LEVEL.get(severity, logging.INFO), "%s", text)
        if self.link is not None and not text.startswith("vehicle:"):
            self._statustext_id = self._statustext_id % 65535 + 1
            for message in statustext_messages(text, severity, self._statustext_id):
                self.link.send(message)
        if self.telemetry is not None:
            self.telemetry.status(text)

    def stop(self) -> None:
        """Ask the service to land (or leave the vehicle holding) and exit."""
        self._stop.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def finish(self, result: str) -> None:
        self.result = result

    @property
    def exit_code(self) -> int:
        """0: landed, or stopped on request after flying and left safe; 2: the vehicle cannot
        take what the user asked for; 1: anything else (aborted, nothing flown)."""
        if self.result in ("landed", "stopped"):
            return 0
        return 2 if self.result.startswith("refused:") else 1

    # ------------------------------------------------------------------ main

    def _broker_config(self) -> BrokerConfig | None:
        if not self.options.mqtt_url:
            return None
        from fcservice.service.mqtt import BrokerConfigError, BrokerSecurity, broker_config

        try:
            return broker_config(self.options.mqtt_url, self.options.mqtt_security or BrokerSecurity())
        except BrokerConfigError as exc:
            raise UserError(str(exc)) from None

    async def run(self) -> int:
        """Fly; returns the exit code (`exit_code`)."""
        broker = self._broker_config()
        # Every law's kernels compiled (or loaded from numba's cache) before the link opens, so
        # neither the first tick nor a law switch in flight waits for a compiler.
        self.progress("preparing the control laws (compiled on the first run, then cached) ...")
        started = time.perf_counter()
        await asyncio.to_thread(self._warm_up)
        seconds = time.perf_counter() - started
        tlog = self.files.open_tlog()
        try:
            self.link = self.commander.link = await MavlinkLink.open(self.options.vehicle_url, *OUR_IDS, tlog=tlog,
                                               signing_key=self.options.signing_key)
        except LinkUrlError as exc:
            self.files.discard()
            raise UserError(str(exc)) from None
        handler = logging.FileHandler(self.run_dir / "service.log")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        logging.getLogger("fcservice").addHandler(handler)
        signing = "; MAVLink 2 signing on" if self.options.signing_key is not None else ""
        self.event(f"control laws ready in {seconds:.1f} s; listening on {self.options.vehicle_url}{signing}; "
                   f"run folder {self.run_dir}")
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [group.create_task(self._receive(), name="mavlink-rx"),
                         group.create_task(self._control_loop(), name="control"),
                         group.create_task(self._heartbeat(), name="heartbeat"),
                         group.create_task(self._send_params(), name="params-out"),
                         group.create_task(self._watch_link(), name="link-watchdog")]
                if broker is not None:
                    from fcservice.service.mqtt import Telemetry

                    self.telemetry = Telemetry(broker, self.options.vehicle_name,
                                               rate_hz=float(self.store["FC_TEL_HZ"]), on_event=self.event)
                    tasks.append(group.create_task(self.telemetry.run(), name="mqtt"))
                    self.telemetry.params(dict(self.store.values))
                await self._supervise()
                if self.telemetry is not None:
                    await self.telemetry.close()
                for task in tasks:
                    task.cancel()
        finally:
            await self.link.close()
            logging.getLogger("fcservice").removeHandler(handler)
            handler.close()
            self.files.close_tlog()
            if self.status.system is None:
                self.files.discard()  # the vehicle was never heard: nothing flown, no folder
            else:
                self.files.write(self.summary(), self.store)
        return self.exit_code

    def _warm_up(self) -> None:
        """The laws' kernels and the scenario's reference signals (their kernels compile on
        first use too: a 2–3 s stall at scenario time 0 measured, long enough for PX4's
        offboard-loss failsafe)."""
        warm_up()
        if self.scenario is not None:
            phases.phase_reference(phases.Flying(self.scenario, 0.0), 0.0)

    async def _supervise(self) -> None:
        """Run the mission; restart it after a link loss; on a stop request, leave safely."""
        while True:
            mission = asyncio.create_task(self.mission.run(), name="mission")
            stop = asyncio.create_task(self._stop.wait(), name="stop-request")
            done, _ = await asyncio.wait({mission, stop}, return_when=asyncio.FIRST_COMPLETED)
            if stop in done:
                mission.cancel()
                with contextlib.suppress(asyncio.CancelledError, VehicleLost, FlightAborted):
                    await mission
                await self.mission.leave_safely("stop requested")
                if self.result == "not flown":
                    self.result = "stopped" if self.mission.armed else "stopped before anything was flown"
                return
            stop.cancel()
            try:
                mission.result()
                return
            except VehicleLost:
                self.event("vehicle link lost: output stopped; waiting for the vehicle")
                while self.lost and not self._stop.is_set():
                    await asyncio.sleep(0.05)
                if self._stop.is_set():
                    self.result = "stopped after link loss"
                    return
                self.event("vehicle link back: resuming with a fresh setpoint stream")
            except (FlightAborted, TimeoutError) as exc:
                reason = str(exc) or "a step of the flow timed out"
                kind = "refused" if isinstance(exc, OutputRefused) else \
                    "no vehicle" if isinstance(exc, NoVehicle) else "aborted"
                self.event(f"flight {'refused' if kind == 'refused' else 'aborted'}: {reason}",
                           mavlink.MAV_SEVERITY_CRITICAL)
                self.result = f"{kind}: {reason}"
                if isinstance(exc, OffboardLeft):
                    self.output_enabled = False  # a failsafe or a pilot flies it: no command over theirs
                else:
                    await self.mission.leave_safely("flight aborted")
                return

    def summary(self) -> dict[str, Any]:
        """What run.json holds."""
        return run_summary(self)

    # ------------------------------------------------------------------ receiving

    async def _receive(self) -> None:
        assert self.link is not None
        async for rx in self.link.messages():
            self._dispatch(rx)

    def _signed_enough(self, rx: Received) -> bool:
        """Signed, when we sign (the link lets unsigned heartbeats through, as PX4 does)."""
        return self.link is None or not self.link.signing or bool(rx.raw[2] & mavlink.MAVLINK_IFLAG_SIGNED)

    def _refuse(self, what: str, rx: Received) -> None:
        """Count a frame not obeyed; say so on the 1st, 10th, 100th, … of each kind (bounded output)."""
        self.refused[what] += 1
        count = self.refused[what]
        if count == 10 ** int(math.log10(count)):
            self.event(f"ignored {what} from {rx.addr[0]}:{rx.addr[1]} ({count} so far)")

    def _dispatch(self, rx: Received) -> None:
        msg, kind, now = rx.msg, rx.msg.get_type(), time.monotonic()
        header = msg.get_header()
        ids = (header.srcSystem, header.srcComponent)
        if kind == "HEARTBEAT" and trust.is_autopilot_heartbeat(msg.autopilot, msg.type) and self._signed_enough(rx):
            identity = trust.adopted(self.status.identity, trust.Identity(*ids, rx.addr), self.lost, self._spoofers)
            if identity is not None:
                if self.status.address is not None:
                    self.event(f"vehicle heard from {rx.addr[0]}:{rx.addr[1]} now")
                self.status.adopt(identity)
                self._choose_profile(msg.autopilot)
        known = self.status.identity
        from_vehicle = trust.is_vehicle(known, *ids, rx.addr, self._signed_enough(rx))
        if kind in trust.VEHICLE_MESSAGES and not from_vehicle:
            if trust.claims(known, *ids):
                self._refuse(f"spoofed {kind}", rx)
                if now - max(self.status.heartbeat_wall, self.status.telemetry_wall) < trust.HEARD_RECENTLY_S:
                    self._spoofers[rx.addr] = None  # heard from the vehicle meanwhile: a spoofer
                    if len(self._spoofers) > _MAX_SPOOFERS:
                        del self._spoofers[next(iter(self._spoofers))]
            return
        if kind == "HEARTBEAT":
            self.status.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.status.custom_mode = msg.custom_mode
            if self.offboard_held and self.offboard_left is None and self.profile is not None \
                    and not self.profile.in_offboard(msg.custom_mode):
                self.offboard_left = (f"the vehicle left offboard by itself (custom mode 0x{msg.custom_mode:08x}, "
                                      f"vehicle time {self.status.state_time:.2f} s): the autopilot has it")
            self.status.heartbeat_wall, self.status.heartbeat_sim = now, self.status.state_time
            self.lost = False
            return
        if from_vehicle:
            self.status.telemetry_wall = now
        if self.profile is not None and kind in self.profile.state_messages:
            self._on_state(msg)
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg, rx)
            return
        reply = handle_param_message(self.store, msg, flying=self.supervisor is not None,
                                     vehicle_encoding=self.profile.param_encoding if self.profile else "bytewise")
        if reply is not None:
            self._apply_params(reply)

    def _choose_profile(self, autopilot: int) -> None:
        """The profile of the autopilot HEARTBEAT names (None, said once, when there is none)."""
        if autopilot == self.status.autopilot and self.profile is not None:
            return
        self.status.autopilot = autopilot
        try:
            forced = self.options.autopilot
            self.profile = profile_for(autopilot) if forced == "auto" else profile_named(forced)
            self.profile.position_control = self.options.baseline is not None
        except NoProfileError as exc:
            self.profile, self.notes["autopilot"] = None, str(exc)
            self.event(str(exc), mavlink.MAV_SEVERITY_CRITICAL)

    def _on_state(self, msg: Any) -> None:
        """One of the profile's state messages: a new state once the profile has a whole one."""
        assert self.profile is not None
        try:
            joined = self.profile.state_from(msg)
        except ValueError:
            return  # an invalid state from the vehicle is not flown on
        if joined is None:
            return
        t, state = joined
        if t < self.status.state_time - 0.5:
            # A restarted vehicle: treat it as a loss, so the flow restarts from the top.
            self.event("vehicle clock restarted", sim_time=t)
            self._declare_lost()
            self.status.heartbeat_wall = -math.inf
        if t != self.status.state_time:
            self.status.state, self.status.state_time = state, t
            self._state_wall = time.monotonic()
            self._new_state.set()

    def _on_extended_sys_state(self, msg: Any, rx: Received) -> None:
        self.status.landed_state = msg.landed_state

    def _on_param_value(self, msg: Any, rx: Received) -> None:
        """One of the vehicle's own parameters (the profile reads some before arming)."""
        if self.profile is not None:
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            self.status.params[name.rstrip("\x00")] = self.profile.param_value(msg.param_value, msg.param_type)
            self.status.param_types[name.rstrip("\x00")] = int(msg.param_type)

    def _on_autopilot_version(self, msg: Any, rx: Received) -> None:
        self.status.capabilities = int(msg.capabilities)

    def _on_command_ack(self, msg: Any, rx: Received) -> None:
        if not self.commander.on_ack(msg):
            self._refuse("COMMAND_ACK answering no command of ours", rx)

    def _on_statustext(self, msg: Any, rx: Received) -> None:
        self.event(f"vehicle: {printable(msg.text)}")

    def _on_set_position_target_local_ned(self, msg: Any, rx: Received) -> None:
        self.mission.follow(msg)

    # ------------------------------------------------------------------ parameters

    def _apply_params(self, reply: ParamReply) -> None:
        """A parameter message's answer: the new store, its replies sent, a refusal said."""
        for message in reply.messages:
            if message.get_type() == "STATUSTEXT":  # the reply carries it to the ground station
                text = message.text if isinstance(message.text, str) else message.text.decode(errors="replace")
                self.progress(printable(text))
                log.warning("%s", printable(text))
        self._publish_params(reply.store, reply.messages, reply.changed)

    def _publish_params(self, store: Any, messages: tuple[Any, ...], changed: tuple[str, ...]) -> None:
        """Make `store` current: PARAM_VALUEs out (paced), the file and MQTT kept up to date."""
        self.store = store
        overflow = len(self._param_out) + len(messages) - self._param_queue
        if overflow > 0:  # a list request costs hundreds of replies: never let a flood of them pile up
            self.refused["parameter replies dropped (queue full)"] += overflow
        self._param_out.extend(messages)
        self._param_ready.set()
        if changed:
            self.event("parameters set: " + ", ".join(f"{n}={self.store[n]}" for n in changed[:4])
                       + (" ..." if len(changed) > 4 else ""))
            if self.options.params_file is not None:
                save_params(self.store, self.options.params_file)
            if self.telemetry is not None:
                self.telemetry.params(dict(self.store.values))

    def _on_supervisor_events(self, events: tuple[Event, ...]) -> None:
        for event in events:
            if isinstance(event, LawSwitched) and event.cause == "parameter":
                self.event(f"law switched to {event.law.upper()}", law=event.law)
            elif isinstance(event, GainsRefused):
                self.event(f"gains not applied, {event.law.upper()} flies on: {event.reason}",
                           mavlink.MAV_SEVERITY_WARNING)
            elif isinstance(event, GuardTookOver):
                store = self.store.with_value("FC_CTRL", event.fc_ctrl)
                self._publish_params(store, (param_value_message(lookup("FC_CTRL"), store["FC_CTRL"]),),
                                     ("FC_CTRL",))
                # the last event of the tick: MQTT's status topic holds the latest one
                self.event(f"guard: {event.law.upper()} diverged ({event.verdict.reason}); "
                           f"{event.fallback.upper()} in command", mavlink.MAV_SEVERITY_CRITICAL,
                           guard=event.record())

    # ------------------------------------------------------------------ periodic tasks

    async def _heartbeat(self) -> None:
        assert self.link is not None
        while True:
            self.link.send(self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE))
            await asyncio.sleep(1.0)

    async def _send_params(self) -> None:
        """Parameter replies, paced so a full list does not overflow a UDP receive buffer."""
        assert self.link is not None
        while True:
            await self._param_ready.wait()
            self._param_ready.clear()
            while self._param_out:
                for _ in range(min(20, len(self._param_out))):
                    self.link.send(self._param_out.popleft())
                await asyncio.sleep(0.002)

    async def _watch_link(self) -> None:
        while True:
            await asyncio.sleep(0.25)
            if self.status.system is None or self.lost:
                continue
            now = time.monotonic()
            # Silent for 3 s of wall time, or no heartbeat for 3 s of both vehicle and wall
            # time: a lockstep vehicle slower than real time still beats every vehicle second.
            silent = now - max(self.status.heartbeat_wall, self.status.telemetry_wall)
            no_heartbeat = min(now - self.status.heartbeat_wall, self.status.state_time - self.status.heartbeat_sim)
            if silent > HEARTBEAT_LOSS_S or no_heartbeat > HEARTBEAT_LOSS_S:
                self._declare_lost()
            self._watch_state(now)

    def _watch_state(self, now: float) -> None:
        """While setpoints stream: the vehicle talks on but its states have stopped."""
        if not self.output_enabled or self.status.state is None or self.state_loss is not None:
            return
        talking = max(self.status.heartbeat_wall, self.status.telemetry_wall)
        if talking - self._state_wall > STATE_LOSS_S:
            assert self.profile is not None
            streams = " + ".join(sorted(self.profile.state_messages))
            self.state_loss = (f"the vehicle's {streams} stream stopped at vehicle time "
                               f"{self.status.state_time:.2f} s (nothing for {now - self._state_wall:.1f} s "
                               f"while the vehicle still talks)")

    def _declare_lost(self) -> None:
        self.lost = True
        self._losses += 1  # the mission notices even when the vehicle is already back
        self.output_enabled = False
        self._new_state.set()  # wake the control loop, which then sends nothing

    # ------------------------------------------------------------------ control

    async def _control_loop(self) -> None:
        assert self.link is not None
        while True:
            try:
                async with asyncio.timeout(_RESEND_AFTER):
                    await self._new_state.wait()
            except TimeoutError:
                if self.output_enabled and self.last_setpoint is not None and not self.lost:
                    self.link.send(self.last_setpoint)
                    self._last_sent_time = self.status.state_time
                continue
            self._new_state.clear()
            if not self.output_enabled or self.lost or self.status.state is None:
                continue
            self._tick(self.status.state, self.status.state_time)

    def _tick(self, state: VehicleState, t: float) -> None:
        assert self.link is not None
        profile = self.profile
        assert profile is not None  # output is enabled only once the vehicle's profile is known
        reference = phases.phase_reference(self.phase, t)
        target = self.status.target
        started = time.perf_counter()
        events: tuple[Event, ...] = ()
        command = setpoint = None
        if reference is None or self.supervisor is None:
            yaw = self.phase.yaw if isinstance(self.phase, phases.Idle) else 0.0
            message = profile.idle_message(self.link.mav, int(self.store["FC_OUTPUT"]) == 1, yaw, target, t)
        elif self.options.baseline is not None:
            # the autopilot's own position controller flies the reference (no law runs; the
            # supervisor only marks that the vehicle is being flown)
            message = profile.position_target_message(self.link.mav, reference, target, t)
        else:
            try:
                command, events = self.supervisor.step(t, state, reference, self.store)
            except ControlInputError as exc:
                self.skipped_ticks += 1
                if self.skipped_ticks == 1 or self.skipped_ticks % 1000 == 0:
                    self.event(f"control step skipped ({self.skipped_ticks}): {exc}")
                return
            setpoint = command_to_setpoint(command, self.supervisor.vehicle,
                                           (float(self.store["FC_THR_MIN"]), float(self.store["FC_THR_MAX"])))
            message = profile.setpoint_message(self.link.mav, setpoint, target, t)
        compute_time = time.perf_counter() - started
        if message is not None:  # None: the profile sends nothing now (the autopilot's own take-off flies)
            self._report_gap(t)
            self.link.send(message)
        self._last_sent_time = None if message is None else t
        self.last_setpoint = message
        self.timing = record_tick(self.timing, t, time.monotonic(), compute_time)
        if self.supervisor is not None:
            self._check_state_rate(self.supervisor.controller)
        sample = None
        flown = setpoint is not None or (self.options.baseline is not None and reference is not None
                                         and self.supervisor is not None)
        if flown and self.scenario_time is not None \
                and isinstance(self.phase, (phases.Flying, phases.Hold, phases.Transit)) \
                and t - self._t0 < self._log_until - 1e-9:
            assert self.tlog is not None and self.supervisor is not None and reference is not None
            self.scenario_time = t - self._t0
            sample = tick_sample(self.scenario_time, self.controller_id, state.position,
                                 quat_to_euler(state.quaternion), reference, command,
                                 setpoint is not None and setpoint.clipped, compute_time)
            self.tlog.write(encode_tick(self.link.mav, sample).pack(self.link.mav))
        if self.telemetry is not None:
            self.telemetry.tick(self, state, reference, command, sample)
        if events:
            self._on_supervisor_events(events)

    def _report_gap(self, t: float) -> None:
        """Setpoints resuming after a gap (this process stalled or paused, or the flow restarted
        after a link loss) longer than the vehicle's setpoint-loss time-out: its failsafe flew
        the vehicle meanwhile, which the user is told (the vehicle itself may say nothing:
        ArduCopter's GUID_TIMEOUT sends no STATUSTEXT)."""
        timeout = self.profile.setpoint_timeout if self.profile is not None else None
        if timeout is None or self._last_sent_time is None or t - self._last_sent_time <= timeout:
            return
        assert self.profile is not None
        self.event(f"setpoints stopped for {t - self._last_sent_time:.1f} s of vehicle time "
                   f"(from {self._last_sent_time:.2f} s), longer than the vehicle's setpoint-loss time-out "
                   f"({timeout:g} s): {self.profile.setpoint_failsafe} meanwhile", mavlink.MAV_SEVERITY_WARNING)

    @property
    def controller_id(self) -> int:
        """The FCTICK id of what flies the vehicle now: the law's, or the autopilot's own."""
        if self.options.baseline is not None:
            return AUTOPILOT_BASELINE_ID
        assert self.supervisor is not None
        return law_id(self.supervisor.law)

    @property
    def controller_label(self) -> str:
        """What flies the vehicle now, for the console: "law NNFOBC" or "baseline autopilot"."""
        if self.options.baseline is not None:
            return f"baseline {self.options.baseline} (its own position controller)"
        assert self.supervisor is not None
        return f"law {self.supervisor.law.upper()}"

    def _check_state_rate(self, controller: Any) -> None:
        """Say once per run when the laws' states come slower than FC_RATE_HZ (the controller's
        own judgement, on the states' timestamps; the laws integrate the actual interval)."""
        if self._rate_said or not controller.rate_below_nominal:
            return
        self._rate_said = True
        self.event(f"the vehicle's state comes slower than FC_RATE_HZ = {int(self.store['FC_RATE_HZ'])} Hz "
                   f"({controller.achieved_rate_hz:.0f} Hz, the mean of the latest intervals): the laws fly "
                   f"on the actual interval, with less bandwidth than tuned for", mavlink.MAV_SEVERITY_WARNING)

    # ------------------------------------------------------------------ what the mission uses

    def begin_attempt(self) -> None:
        """A fresh start of the flow (first, or after a link loss)."""
        self._losses_seen = self._losses
        self.output_enabled = False
        self.supervisor = None
        self.scenario_time = None  # scenario time starts again, or not at all once flown
        self.offboard_held, self.offboard_left, self.state_loss = False, None, None

    def restart_timing(self) -> None:
        self.timing = dataclasses.replace(self.timing, nominal_period=1.0 / int(self.store["FC_RATE_HZ"]),
                                          last_state_time=None)

    def start_scenario_time(self, index: int, log_until: float) -> float:
        """Scenario time 0 now (FCMETA into the tlog); returns its vehicle time."""
        assert self.link is not None and self.tlog is not None
        self._t0, self._log_until, self.scenario_time = self.status.state_time, log_until, 0.0
        self.tlog.write(encode_meta(self.link.mav, index, int(self.store["FC_OUTPUT"]),
                                    int(self.store["FC_PRESET"]), float(self.store["FC_RATE_HZ"]))
                        .pack(self.link.mav))
        return self._t0

    def check_link(self) -> None:
        """VehicleLost when the link was lost since this attempt of the flow began; StateLost
        when the vehicle's state stream stopped while setpoints streamed; OffboardLeft when the
        autopilot left offboard by itself."""
        if self.lost or self._losses != self._losses_seen:
            raise VehicleLost()
        if self.state_loss is not None:
            raise StateLost(self.state_loss)
        if self.offboard_left is not None:
            raise OffboardLeft(self.offboard_left)
