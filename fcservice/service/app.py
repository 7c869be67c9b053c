"""The flight-control service's shell: the link, the tasks and the wiring; decisions live elsewhere
(`vehicle/`: trust and the autopilot profile; `supervisor`: the law and the guard, the one
switch path; `mission`: the flow, with `fcservice.guidance.phases`; `fcservice.setpoint` and
`fcservice.flightlog`: the setpoint boundary and tick sample shared with the simulator;
`runfiles`, `commands`, `cli`). docs/architecture.md has the map.

Tasks, all named, under one TaskGroup: ``mavlink-rx``, ``control`` (one step per new vehicle
state, so it ticks in the vehicle's time, lockstep or sped up; no state within `control_loop.RESEND_AFTER`:
the last setpoint again, which keeps a lockstep plant stepping and a real one in offboard),
``heartbeat``, ``params-out`` (paced lists), ``link-watchdog``, the mission (restarted after a
link loss: 3 s of wall-clock silence, or no heartbeat for 3 s of vehicle and wall time, or the
vehicle's clock starting again) and, with a broker, ``mqtt``. Only ``control`` sends setpoints.
SIGINT/SIGTERM: NAV_LAND; without an answer the stream's end triggers the offboard failsafe.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.cascade import warm_up
from fcservice.errors import UserError
from fcservice.guidance import phases
from fcservice.service.commands import OUR_IDS, Commander
from fcservice.service.control_loop import ControlLoop
from fcservice.service.loop_timing import LoopTiming
from fcservice.service.mission import Mission
from fcservice.service.options import ServiceOptions, initial_store, scenario_of
from fcservice.service.outcome import FlightAborted, OffboardLeft, StateLost, VehicleLost, ending_of, exit_code
from fcservice.service.param_server import ParamReply, param_value_message
from fcservice.service.params import ParamStore, lookup, parameters, save_params
from fcservice.service.receiver import Receiver
from fcservice.service.runfiles import RunFiles, run_summary
from fcservice.service.statustext import printable, statustext_messages
from fcservice.service.supervisor import Event, GainsRefused, GuardTookOver, LawSwitched, Supervisor
from fcservice.service.vehicle import watchdog
from fcservice.service.vehicle.profile import AutopilotProfile
from fcservice.service.vehicle.status import VehicleStatus
from fcservice.service.vehicle.watchdog import HEARTBEAT_LOSS_S, STATE_LOSS_S
from plant.link import LinkUrlError, MavlinkLink
from plant.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from fcservice.service.mqtt import BrokerConfig, Telemetry

__all__ = ["FlightService", "printable", "statustext_messages", "HEARTBEAT_LOSS_S", "STATE_LOSS_S"]

log = logging.getLogger(__name__)

_SEVERITY_LEVEL = {mavlink.MAV_SEVERITY_CRITICAL: logging.CRITICAL, mavlink.MAV_SEVERITY_WARNING: logging.WARNING}


class FlightService:
    """The service's shell: owns the link, the run files, the parameters and the tasks."""

    def __init__(self, options: ServiceOptions, run_dir: Path, progress: Callable[[str], None] | None = None) -> None:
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
        self.scenario_time: float | None = None
        self.events: list[dict[str, Any]] = []
        self.notes: dict[str, str] = {}  # what the vehicle cannot do, for run.json and the report
        self.link: MavlinkLink | None = None
        self.telemetry: Telemetry | None = None
        self.result: str = "not flown"
        self.lost = False
        self.refused: Counter[str] = Counter()  # frames not obeyed: spoofed, stray COMMAND_ACKs
        self._losses = 0
        self._losses_seen = 0
        self.commander = Commander(self.status, self.check_link)
        self._acks = self.commander.acks
        # what the mission asks of the vehicle
        self.command, self.command_ok = self.commander.command, self.commander.command_ok
        self.until, self.sim_wait, self.sim_wait_for = (
            self.commander.until,
            self.commander.sim_wait,
            self.commander.sim_wait_for,
        )
        self.vehicle_time_until = self.commander.vehicle_time_until
        self._param_queue = 2 * len(parameters())  # parameter replies waiting: two full lists
        self._param_out: deque[Any] = deque(maxlen=self._param_queue)
        self._param_ready = asyncio.Event()
        self._stop = asyncio.Event()
        self._state_wall = -math.inf  # wall time of the last new state
        self.state_loss: str | None = None  # why the state stream counts as stopped (StateLost)
        self.offboard_held = False  # the mission confirmed offboard and flies in it
        self.offboard_left: str | None = None  # how the autopilot left offboard by itself (OffboardLeft)
        self.control = ControlLoop(self)
        self._tick = self.control.tick  # one control step (the robustness tests step it)
        self.receiver = Receiver(self)
        self._dispatch = self.receiver.dispatch  # one frame heard (the robustness tests feed it frames)
        self._statustext_id = 0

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
        """`outcome.exit_code` of the result."""
        return exit_code(self.result)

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
            self.link = self.commander.link = await MavlinkLink.open(
                self.options.vehicle_url, *OUR_IDS, tlog=tlog, signing_key=self.options.signing_key
            )
        except LinkUrlError as exc:
            self.files.discard()
            raise UserError(str(exc)) from None
        self.files.open_log()
        signing = "; MAVLink 2 signing on" if self.options.signing_key is not None else ""
        self.event(
            f"control laws ready in {seconds:.1f} s; listening on {self.options.vehicle_url}{signing}; "
            f"run folder {self.run_dir}"
        )
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [
                    group.create_task(self._receive(), name="mavlink-rx"),
                    group.create_task(self.control.run(), name="control"),
                    group.create_task(self._heartbeat(), name="heartbeat"),
                    group.create_task(self._send_params(), name="params-out"),
                    group.create_task(self._watch_link(), name="link-watchdog"),
                ]
                if broker is not None:
                    from fcservice.service.mqtt import Telemetry

                    self.telemetry = Telemetry(
                        broker, self.options.vehicle_name, rate_hz=float(self.store["FC_TEL_HZ"]), on_event=self.event
                    )
                    tasks.append(group.create_task(self.telemetry.run(), name="mqtt"))
                    self.telemetry.params(dict(self.store.values))
                await self._supervise()
                if self.telemetry is not None:
                    await self.telemetry.close()
                for task in tasks:
                    task.cancel()
        except Exception as exc:  # a task's defect ends the run: said, and kept with its traceback
            self._task_failed(exc)
        finally:
            await self.link.close()
            self.files.close_log()
            self.files.close_tlog()
            if self.status.system is None and not self.result.startswith("failed:"):
                self.files.discard()  # the vehicle was never heard: nothing flown, no folder
            else:
                self.files.write(self.summary(), self.store)
        return self.exit_code

    def _task_failed(self, error: Exception) -> None:
        """An unexpected exception in one of the service's tasks (a defect, not a flight outcome):
        one line on the console and in run.json, the traceback in the run folder's service.log.
        Every task has stopped with it, so has the setpoint stream: the autopilot's offboard-loss
        failsafe takes the vehicle."""
        first: BaseException = error
        while isinstance(first, BaseExceptionGroup):
            first = first.exceptions[0]
        log.error("a service task failed", exc_info=error)
        self.result = f"failed: internal error {type(first).__name__}: {first}"
        self.event(
            f"{self.result} (traceback in {self.run_dir / 'service.log'}); the setpoint stream has stopped, "
            "the autopilot's offboard-loss failsafe has the vehicle",
            mavlink.MAV_SEVERITY_CRITICAL,
        )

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
                await self.mission.landing.leave_safely("stop requested")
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
                ending = ending_of(exc)
                self.event(ending.said, mavlink.MAV_SEVERITY_CRITICAL)
                self.result = ending.result
                if ending.leave_safely:
                    await self.mission.landing.leave_safely("flight aborted")
                else:
                    self.output_enabled = False  # a failsafe or a pilot flies it: no command over theirs
                return

    def summary(self) -> dict[str, Any]:
        """What run.json holds."""
        return run_summary(self)

    # ------------------------------------------------------------------ receiving

    async def _receive(self) -> None:
        assert self.link is not None
        async for rx in self.link.messages():
            self._dispatch(rx)

    def state_arrived(self) -> None:
        """A new vehicle state is in `status`: the control loop ticks on it."""
        self._state_wall = time.monotonic()
        self.control.wake()

    # ------------------------------------------------------------------ parameters

    def _apply_params(self, reply: ParamReply) -> None:
        """A parameter message's answer: the new store, its replies sent, a refusal said."""
        for message in reply.messages:
            if message.get_type() == "STATUSTEXT":  # the reply carries it to the ground station
                text = message.text if isinstance(message.text, str) else message.text.decode(errors="replace")
                self.progress(printable(text))
                log.warning("%s", printable(text))
        self._publish_params(reply.store, reply.messages, reply.changed)

    def _publish_params(self, store: ParamStore, messages: tuple[Any, ...], changed: tuple[str, ...]) -> None:
        """Make `store` current: PARAM_VALUEs out (paced), the file and MQTT kept up to date."""
        self.store = store
        overflow = len(self._param_out) + len(messages) - self._param_queue
        if overflow > 0:  # a list request costs hundreds of replies: never let a flood of them pile up
            self.refused["parameter replies dropped (queue full)"] += overflow
        self._param_out.extend(messages)
        self._param_ready.set()
        if changed:
            self.event(
                "parameters set: "
                + ", ".join(f"{n}={self.store[n]}" for n in changed[:4])
                + (" ..." if len(changed) > 4 else "")
            )
            if self.options.params_file is not None:
                save_params(self.store, self.options.params_file)
            if self.telemetry is not None:
                self.telemetry.params(dict(self.store.values))

    def on_supervisor_events(self, events: tuple[Event, ...]) -> None:
        """What the supervisor did this tick, told (and FC_CTRL made current after a take-over)."""
        for event in events:
            if isinstance(event, LawSwitched) and event.cause == "parameter":
                self.event(f"law switched to {event.law.upper()}", law=event.law)
            elif isinstance(event, GainsRefused):
                self.event(
                    f"gains not applied, {event.law.upper()} flies on: {event.reason}", mavlink.MAV_SEVERITY_WARNING
                )
            elif isinstance(event, GuardTookOver):
                store = self.store.with_value("FC_CTRL", event.fc_ctrl)
                self._publish_params(store, (param_value_message(lookup("FC_CTRL"), store["FC_CTRL"]),), ("FC_CTRL",))
                # the last event of the tick: MQTT's status topic holds the latest one
                self.event(
                    f"guard: {event.law.upper()} diverged ({event.verdict.reason}); "
                    f"{event.fallback.upper()} in command",
                    mavlink.MAV_SEVERITY_CRITICAL,
                    guard=event.record(),
                )

    # ------------------------------------------------------------------ periodic tasks

    async def _heartbeat(self) -> None:
        assert self.link is not None
        while True:
            self.link.send(
                self.link.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
                )
            )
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
            if watchdog.link_lost(self.status, now):
                self._declare_lost()
            # while setpoints stream: the vehicle talks on but its states have stopped
            if self.output_enabled and self.status.state is not None and self.state_loss is None:
                assert self.profile is not None
                self.state_loss = watchdog.state_stopped(
                    self.status, self._state_wall, now, self.profile.state_messages
                )

    def _declare_lost(self) -> None:
        self.lost = True
        self._losses += 1  # the mission notices even when the vehicle is already back
        self.output_enabled = False
        self.control.wake()  # the control loop then sends nothing

    # ------------------------------------------------------------------ what the mission uses

    def begin_attempt(self) -> None:
        """A fresh start of the flow (first, or after a link loss)."""
        self._losses_seen = self._losses
        self.output_enabled = False
        self.supervisor = None
        self.scenario_time = None  # scenario time starts again, or not at all once flown
        self.offboard_held, self.offboard_left, self.state_loss = False, None, None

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
