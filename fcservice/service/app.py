"""`fcservice run`: the flight-control service, an asyncio MAVLink client of a PX4-like vehicle.

Flow (interfaces.md): wait for the vehicle's heartbeat → set message intervals → stream
setpoints → OFFBOARD → arm → take off to the scenario's start → hold 2 s → scenario time 0
(COMMAND_LONG MAV_CMD_USER_1 to the plant) → fly the scenario (or hold, following
SET_POSITION_TARGET_LOCAL_NED from a ground station) → land → disarm.

Tasks, all named, under one TaskGroup: ``mavlink-rx`` (dispatch of every received message),
``control`` (one control step per new vehicle state — ODOMETRY — so against a lockstep plant it
ticks in simulation time; a state that does not come within `_RESEND_AFTER` gets the last
setpoint again, which keeps a lockstep plant stepping and a real one in OFFBOARD),
``heartbeat`` (1 Hz), ``params-out`` (paced parameter lists), ``mission`` (the flow above,
restarted after a link loss) and, when a broker is given, ``mqtt``. Nothing but ``control``
sends setpoints, and nothing the others do can delay it beyond one await.

Link loss: nothing from the vehicle for 3 s of wall time, or no heartbeat for 3 s of both
vehicle and wall time (a lockstep vehicle slower than real time still beats every vehicle
second), or its clock starting again (a restarted vehicle) stops output and is reported; when
the heartbeat is back the flow restarts with a fresh setpoint stream before OFFBOARD is
requested again (holding where the vehicle is when it is still flying). A scenario interrupted
by a loss restarts from t = 0 and the flight log keeps the last attempt; a loss after the
scenario only lands. SIGINT/SIGTERM: the autopilot is asked to land (AUTO.LAND); should it not
answer, the end of the setpoint stream triggers its offboard-loss failsafe.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import os
import signal
import sys
import time
from collections import Counter, deque
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.cascade import FlightController, warm_up
from fcservice.control.divergence import Bounds, GuardLimits, GuardState, Verdict, bounds_for, check
from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_id, law_name, preset_gains
from fcservice.control.types import Command, ControlInputError, VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.errors import UserError
from fcservice.evaluation.metrics import jsonable
from fcservice.flightlog import encode_meta, encode_tick
from fcservice.service import phases
from fcservice.service.loop_timing import LoopTiming, record_tick
from fcservice.service.param_server import ParamReply, handle_param_message, param_value_message
from fcservice.service.params import (
    PARAMETERS,
    ParamFileError,
    ParamStore,
    guard_limits,
    load_params,
    lookup,
    save_params,
)
from plant.frames import (
    euler_ned_to_nwu,
    euler_to_quat,
    flu_to_frd,
    frd_to_flu,
    ned_to_nwu,
    quat_nwu_flu_to_ned_frd,
    quat_to_euler,
    quat_to_rotation,
)
if TYPE_CHECKING:
    from fcservice.service.mqtt import BrokerConfig, BrokerSecurity

from plant.link import (
    LinkUrlError,
    MavlinkLink,
    Received,
    SigningKeyError,
    TlogWriter,
    load_signing_key,
    parse_url,
)
from plant.scenario import Scenario, ScenarioError, load_scenario, scenario_index, scenario_names

DEFAULT_VEHICLE_URL = "udpin:0.0.0.0:14540"
SIGNING_KEY_ENV = "FC_SIGNING_KEY_FILE"  # the --signing-key of fcservice run and fcplant when not given
HEARTBEAT_LOSS_S = 3.0
# s wall without a new state: send the last setpoint again, so OFFBOARD (≥ 2 Hz) survives a
# slow stream; longer than a lockstep plant's own fallback (0.2 s), so lockstep stays 1:1.
_RESEND_AFTER = 0.3
_COMMAND_TIMEOUT = 1.0
_COMMAND_RETRIES = 3
_STREAM_BEFORE_OFFBOARD = 1.0  # s of setpoints before OFFBOARD (PX4 wants a live stream)
_SETTLE_BEFORE_SCENARIO = 2.0  # s at the start state before t = 0 (scenarios.md)
_TOUCHDOWN_HOLD = 0.5  # s on the ground before disarming
_PX4_OFFBOARD = 6  # PX4 custom main mode
_FORCE_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even when not landed
#: Streams asked of the vehicle [Hz]; 0: the control rate; −1: off (ODOMETRY carries the pose,
#: so the duplicates only cost decoding time in the loop's process).
_MESSAGE_RATES = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: -1,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: -1,
}
_MAV_CMD_SCENARIO_START = mavlink.MAV_CMD_USER_1
#: What only the vehicle may tell us (anything else may come from a ground station, forwarded).
_VEHICLE_MESSAGES = frozenset({"HEARTBEAT", "ODOMETRY", "COMMAND_ACK", "STATUSTEXT", "EXTENDED_SYS_STATE"})
_MAV_RESULTS = frozenset(mavlink.enums["MAV_RESULT"])
_OUR_IDS = (1, 191)  # the service's system and component (MAV_COMP_ID_ONBOARD_COMPUTER)
_STATUSTEXT_CHUNK = 50  # characters of text in one STATUSTEXT
_STATUSTEXT_MAX_CHUNKS = 20
_MAX_SPOOFERS = 1024  # spoofing addresses remembered (the oldest forgotten first)
_HEARD_RECENTLY_S = 0.5  # s: a claim of the vehicle's ids this close to its own frames is a spoof
_PARAM_QUEUE = 2 * len(PARAMETERS)  # parameter replies waiting to be sent: two full lists


class VehicleLost(Exception):
    """The vehicle's heartbeat stopped; the mission restarts when it is back."""


class FlightAborted(Exception):
    """The vehicle refused a step of the flow (a command NACKed or never acknowledged)."""


@dataclasses.dataclass(frozen=True)
class ServiceOptions:
    """What `fcservice run` was asked to do (validated)."""

    vehicle_url: str = DEFAULT_VEHICLE_URL
    scenario: str | None = None  # None: FC_SCENARIO decides (−1: hold)
    hold: bool = False
    law: str | None = None  # overrides FC_CTRL
    output: str | None = None  # overrides FC_OUTPUT
    preset: str | None = None  # overrides FC_PRESET
    rate_hz: int | None = None  # overrides FC_RATE_HZ
    duration: float | None = None  # scenario seconds to fly (default: the scenario's)
    mqtt_url: str | None = None
    mqtt_security: BrokerSecurity | None = None  # user, password file, TLS files (None: none)
    vehicle_name: str = "1"
    params_file: Path | None = None
    out_dir: Path = Path("runs")
    quiet: bool = False
    signing_key: bytes | None = dataclasses.field(default=None, repr=False)  # MAVLink 2 signing secret


#: The law a diverging one hands the vehicle to (never guarded itself: there is nothing behind it).
FALLBACK_LAW = "pid"


@dataclasses.dataclass
class GuardWatch:
    """The divergence detector's shell state (written only by the control loop): the store and
    controller configuration it is armed for, its limits and bounds from them, the detector's
    state, the last command it found good, and every fallback it made (for run.json)."""

    store: ParamStore | None = None
    limits: GuardLimits | None = None
    config: Any = None
    bounds: Bounds | None = None
    state: GuardState = dataclasses.field(default_factory=GuardState)
    good_u: np.ndarray | None = None
    fallbacks: list[dict[str, Any]] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class VehicleStatus:
    """What the vehicle last told us (mutable shell state, written only by mavlink-rx)."""

    system: int | None = None
    component: int | None = None
    armed: bool = False
    custom_mode: int = 0
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    heartbeat_wall: float = -math.inf
    heartbeat_sim: float = -math.inf
    telemetry_wall: float = -math.inf
    state: VehicleState | None = None
    state_time: float = -math.inf  # simulation time of `state` [s]
    address: tuple[str, int] | None = None  # where the vehicle's heartbeats come from

    @property
    def offboard(self) -> bool:
        return (self.custom_mode >> 16) & 0xFF == _PX4_OFFBOARD


def printable(text: str) -> str:
    """Received text made safe to log and publish: what is not printable (control characters,
    terminal escapes, a byte pymavlink could not decode) becomes U+FFFD."""
    return "".join(char if char.isprintable() else "\ufffd" for char in text)


def statustext_messages(text: str, severity: int, chunk_id: int) -> list[Any]:
    """The STATUSTEXT messages of `text` (ASCII, anything else becomes '?').

    Up to 50 characters: one message, id 0. Longer (cut at 1000): chunks of 50 with id
    `chunk_id` (1..65535) and chunk_seq 0, 1, …; the last holds fewer than 50 characters — an
    empty one follows a text that fills its chunks — because a NUL ends a long STATUSTEXT
    (MAVLink common.xml).
    """
    data = text.encode("ascii", "replace")[: _STATUSTEXT_CHUNK * _STATUSTEXT_MAX_CHUNKS]
    if len(data) <= _STATUSTEXT_CHUNK:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[k:k + _STATUSTEXT_CHUNK] for k in range(0, len(data), _STATUSTEXT_CHUNK)]
    if len(chunks[-1]) == _STATUSTEXT_CHUNK:
        chunks.append(b"")
    return [mavlink.MAVLink_statustext_message(severity, chunk, chunk_id, seq) for seq, chunk in enumerate(chunks)]


def odometry_to_state(msg: Any) -> VehicleState:
    """ODOMETRY (NED/FRD) → VehicleState (NWU/FLU), through plant.frames only."""
    q_ned_frd = np.asarray(msg.q, dtype=float)
    velocity = np.array([msg.vx, msg.vy, msg.vz])
    if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
        velocity = quat_to_rotation(q_ned_frd) @ velocity  # body FRD → NED
    return VehicleState(
        position=ned_to_nwu([msg.x, msg.y, msg.z]),
        velocity=ned_to_nwu(velocity),
        quaternion=quat_nwu_flu_to_ned_frd(q_ned_frd),
        body_rates=frd_to_flu([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
    )


def encode_setpoint(mav: Any, command: Command, vehicle: NominalVehicle,
                    thrust_limits: tuple[float, float], target: tuple[int, int],
                    time_s: float) -> tuple[Any, bool]:
    """The MAVLink setpoint of a command (NWU/FLU → NED/FRD through plant.frames) and whether
    anything was clipped (II.29's tilt or thrust clips, or the normalised thrust limits).

    Attitude output: SET_ATTITUDE_TARGET, body rates as feed-forward, thrust U_z / U_z,max.
    Torque output: SET_ACTUATOR_CONTROL_TARGET group 0, torques / the vehicle's maximum torques.
    """
    thrust_wanted = float(command.thrust) / vehicle.thrust_max
    thrust = min(max(thrust_wanted, thrust_limits[0]), thrust_limits[1])
    diag = command.diagnostics
    clipped = bool(diag.tilt_clipped.any() or diag.thrust_clipped.any()
                   or abs(thrust - thrust_wanted) > 1e-9)
    if command.torque is not None:
        torque_norm = np.clip(flu_to_frd(command.torque) / vehicle.torque_max, -1.0, 1.0)
        controls = [*torque_norm.tolist(), thrust, 0.0, 0.0, 0.0, 0.0]
        return mav.set_actuator_control_target_encode(int(time_s * 1e6), 0, *target, controls), clipped
    q = quat_nwu_flu_to_ned_frd(command.attitude)
    rates = flu_to_frd(command.body_rates)
    return mav.set_attitude_target_encode(
        int(time_s * 1e3), *target, 0, q.tolist(), *rates.tolist(), thrust), clipped


class FlightService:
    """The service's shell: owns the link, the tlog, the parameters and the tasks."""

    def __init__(self, options: ServiceOptions, run_dir: Path,
                 progress: Callable[[str], None] | None = None) -> None:
        self.options = options
        self.run_dir = run_dir
        self.progress = progress or (lambda text: None)
        self.store = self._initial_store(options)
        self.vehicle = NominalVehicle()
        self.status = VehicleStatus()
        self.phase: phases.Phase = phases.Idle()
        self.controller: FlightController | None = None
        self.scenario_name = options.scenario or (
            scenario_names()[int(self.store["FC_SCENARIO"])] if int(self.store["FC_SCENARIO"]) >= 0 else None)
        self.scenario: Scenario | None = load_scenario(self.scenario_name) if self.scenario_name else None
        self.output_enabled = False
        self.timing = LoopTiming(nominal_period=1.0 / int(self.store["FC_RATE_HZ"]))
        self.last_setpoint: Any = None
        self.scenario_time: float | None = None
        self.skipped_ticks = 0
        self.events: list[dict[str, Any]] = []
        self.link: MavlinkLink | None = None
        self.tlog: TlogWriter | None = None
        self.telemetry: Any = None
        self._new_state = asyncio.Event()
        self._lost = False
        self._losses = 0
        self._losses_seen = 0
        self._acks: dict[int, asyncio.Future[int]] = {}
        self._param_out: deque[Any] = deque(maxlen=_PARAM_QUEUE)
        self._param_ready = asyncio.Event()
        self._stop = asyncio.Event()
        self.result: str = "not flown"
        self._t0 = 0.0  # simulation time of scenario time 0
        self._log_until = math.inf  # scenario time after which no FCTICK is written
        self._flown = False  # the scenario (or hold) is complete: only landing is left
        self._controller_store: ParamStore | None = None
        self._controller_built_from: tuple[Any, ...] = ()
        self._follow_target: phases.Hold | None = None
        self.guard = GuardWatch()
        self.refused: Counter[str] = Counter()  # frames not obeyed: spoofed, stray COMMAND_ACKs
        self._spoofers: dict[tuple[str, int], None] = {}  # addresses caught spoofing (insertion-ordered set)
        self._statustext_id = 0

    # ------------------------------------------------------------------ setup

    @staticmethod
    def _initial_store(options: ServiceOptions) -> ParamStore:
        store = load_params(options.params_file) if options.params_file else ParamStore.defaults()
        overrides: dict[str, int] = {}
        if options.preset is not None:
            overrides["FC_PRESET"] = PRESETS.index(options.preset)
        if options.law is not None:
            overrides["FC_CTRL"] = law_id(options.law)
        if options.output is not None:
            overrides["FC_OUTPUT"] = ("attitude", "torque").index(options.output)
        if options.rate_hz is not None:
            overrides["FC_RATE_HZ"] = int(options.rate_hz)
        if options.scenario in scenario_names():
            overrides["FC_SCENARIO"] = scenario_index(options.scenario)
        elif options.hold or options.scenario is not None:  # --hold, or a scenario file
            overrides["FC_SCENARIO"] = -1
        return store.with_values(overrides)

    def event(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO, **data: Any) -> None:
        """Something worth telling the user (and the run folder); `severity`: its STATUSTEXT's."""
        self.events.append({"wall_time": time.time(), "sim_time": self.status.state_time,
                            "event": text, **data})
        self.progress(text)
        if self.link is not None and not text.startswith("vehicle:"):
            self._statustext_id = self._statustext_id % 65535 + 1
            for message in statustext_messages(text, severity, self._statustext_id):
                self.link.send(message)
        if self.telemetry is not None:
            self.telemetry.status(text)

    def stop(self) -> None:
        """Ask the service to land (or leave the vehicle holding) and exit."""
        self._stop.set()

    # ------------------------------------------------------------------ main

    def _broker_config(self) -> BrokerConfig | None:
        """The MQTT connection settings, the password read (None: no broker); UserError for a bad option."""
        if not self.options.mqtt_url:
            return None
        from fcservice.service.mqtt import BrokerConfigError, BrokerSecurity, broker_config

        try:
            return broker_config(self.options.mqtt_url, self.options.mqtt_security or BrokerSecurity())
        except BrokerConfigError as exc:
            raise UserError(str(exc)) from None

    async def run(self) -> int:
        """Fly; returns the exit code (0: landed, or stopped on request and left safe; 1: aborted)."""
        broker = self._broker_config()
        # Every law's kernels compiled (or loaded from numba's cache) before the link opens, so
        # neither the first tick nor a law switch in flight waits for a compiler.
        self.progress("preparing the control laws (compiled on the first run, then cached) ...")
        started = time.perf_counter()
        await asyncio.to_thread(warm_up)
        seconds = time.perf_counter() - started
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.tlog = TlogWriter(self.run_dir / "flight.tlog")
        try:
            self.link = await MavlinkLink.open(self.options.vehicle_url, *_OUR_IDS,
                                               tlog=self.tlog, signing_key=self.options.signing_key)
        except LinkUrlError as exc:
            self.tlog.close()
            raise UserError(str(exc)) from None
        signing = "; MAVLink 2 signing on" if self.options.signing_key is not None else ""
        self.event(f"control laws ready in {seconds:.1f} s; listening on {self.options.vehicle_url}{signing}; "
                   f"run folder {self.run_dir}")
        try:
            async with asyncio.TaskGroup() as group:
                tasks = [
                    group.create_task(self._receive(), name="mavlink-rx"),
                    group.create_task(self._control_loop(), name="control"),
                    group.create_task(self._heartbeat(), name="heartbeat"),
                    group.create_task(self._send_params(), name="params-out"),
                    group.create_task(self._watch_link(), name="link-watchdog"),
                ]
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
            self.tlog.close()
            self._write_run_files()
        return 0 if self.result in ("landed", "stopped") else 1

    async def _supervise(self) -> None:
        """Run the mission; restart it after a link loss; on a stop request, leave safely."""
        while True:
            mission = asyncio.create_task(self._mission(), name="mission")
            stop = asyncio.create_task(self._stop.wait(), name="stop-request")
            done, _ = await asyncio.wait({mission, stop}, return_when=asyncio.FIRST_COMPLETED)
            if stop in done:
                mission.cancel()
                with contextlib.suppress(asyncio.CancelledError, VehicleLost, FlightAborted):
                    await mission
                await self._leave_safely()
                return
            stop.cancel()
            try:
                mission.result()
                return
            except VehicleLost:
                self.event("vehicle link lost: output stopped; waiting for the vehicle")
                while self._lost and not self._stop.is_set():
                    await asyncio.sleep(0.05)
                if self._stop.is_set():
                    self.result = "stopped after link loss"
                    return
                self.event("vehicle link back: resuming with a fresh setpoint stream")
            except (FlightAborted, TimeoutError) as exc:
                reason = str(exc) or "a step of the flow timed out"
                self.event(f"flight aborted: {reason}")
                self.result = f"aborted: {reason}"
                await self._leave_safely()
                return

    async def _leave_safely(self) -> None:
        """Stopped mid-flight: ask the autopilot to land; if it does not answer, stopping the
        setpoint stream makes it run its offboard-loss failsafe (hold, or land)."""
        airborne = self.status.armed and not self._on_ground()
        if airborne and not self._lost:
            with contextlib.suppress(FlightAborted, VehicleLost):
                await self._command(mavlink.MAV_CMD_NAV_LAND, retries=1)
                self.event("stop requested: the autopilot is landing")
        self.output_enabled = False
        if self.result == "not flown":
            self.result = "stopped"

    # ------------------------------------------------------------------ tasks

    async def _receive(self) -> None:
        assert self.link is not None
        async for rx in self.link.messages():
            self._dispatch(rx)

    def _signed_enough(self, rx: Received) -> bool:
        """Signed, when we sign (the link lets unsigned heartbeats through, as PX4 does)."""
        return self.link is None or not self.link.signing or bool(rx.raw[2] & mavlink.MAVLINK_IFLAG_SIGNED)

    def _claims_vehicle(self, rx: Received) -> bool:
        header = rx.msg.get_header()
        return self.status.system is not None and (header.srcSystem, header.srcComponent) == (
            self.status.system, self.status.component)

    def _is_vehicle(self, rx: Received) -> bool:
        """From the vehicle: its system and component, from the address its heartbeats come
        from and, with signing, signed. Anyone can write the ids; the address and the
        signature are what a spoofer on another port or without the key cannot fake."""
        return self._claims_vehicle(rx) and rx.addr == self.status.address and self._signed_enough(rx)

    def _adopt_vehicle(self, rx: Received) -> None:
        """The first autopilot heartbeat names the vehicle and its address; after a link loss
        its heartbeat may come from a new address (a restarted vehicle, a new container), but
        never from one caught spoofing it before."""
        msg = rx.msg
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or not self._signed_enough(rx) \
                or msg.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
            return
        if self.status.system is None or (self._lost and self._claims_vehicle(rx) and rx.addr != self.status.address
                                          and rx.addr not in self._spoofers):
            if self.status.address is not None:
                self.event(f"vehicle heard from {rx.addr[0]}:{rx.addr[1]} now")
            header = msg.get_header()
            self.status.system, self.status.component = header.srcSystem, header.srcComponent
            self.status.address = rx.addr

    def _refuse(self, what: str, rx: Received) -> None:
        """Count a frame not obeyed; say so on the 1st, 10th, 100th, … of each kind (bounded output)."""
        self.refused[what] += 1
        count = self.refused[what]
        if count == 10 ** int(math.log10(count)):
            self.event(f"ignored {what} from {rx.addr[0]}:{rx.addr[1]} ({count} so far)")

    def _dispatch(self, rx: Received) -> None:
        msg = rx.msg
        kind = msg.get_type()
        now = time.monotonic()
        if kind == "HEARTBEAT":
            self._adopt_vehicle(rx)
        if kind in _VEHICLE_MESSAGES and not self._is_vehicle(rx):
            if self._claims_vehicle(rx):
                self._refuse(f"spoofed {kind}", rx)
                if now - max(self.status.heartbeat_wall, self.status.telemetry_wall) < _HEARD_RECENTLY_S:
                    # Heard from the vehicle meanwhile: a spoofer, not the vehicle restarting elsewhere.
                    self._spoofers[rx.addr] = None
                    if len(self._spoofers) > _MAX_SPOOFERS:
                        del self._spoofers[next(iter(self._spoofers))]
            return
        if kind == "HEARTBEAT":
            self.status.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.status.custom_mode = msg.custom_mode
            self.status.heartbeat_wall = now
            self.status.heartbeat_sim = self.status.state_time
            self._lost = False
            return
        if self._is_vehicle(rx):
            self.status.telemetry_wall = now
        if kind == "ODOMETRY":
            t = msg.time_usec * 1e-6
            if t < self.status.state_time - 0.5:
                # A restarted vehicle: treat it as a loss, so the flow restarts from the top.
                self.event("vehicle clock restarted", sim_time=t)
                self._declare_lost()
                self.status.heartbeat_wall = -math.inf
            if t != self.status.state_time:
                try:
                    self.status.state = odometry_to_state(msg)
                except ValueError:
                    return  # an invalid state from the vehicle is not flown on
                self.status.state_time = t
                self._new_state.set()
            return
        if kind == "EXTENDED_SYS_STATE":
            self.status.landed_state = msg.landed_state
            return
        if kind == "COMMAND_ACK":
            future = self._acks.get(msg.command)
            if future is None or future.done() or msg.result not in _MAV_RESULTS \
                    or msg.target_system not in (0, _OUR_IDS[0]) or msg.target_component not in (0, _OUR_IDS[1]):
                self._refuse("COMMAND_ACK answering no command of ours", rx)
            else:
                future.set_result(msg.result)
            return
        if kind == "STATUSTEXT":
            self.event(f"vehicle: {printable(msg.text)}")
            return
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._follow(msg)
            return
        reply = handle_param_message(self.store, msg, flying=self.controller is not None)
        if reply is not None:
            self._apply_params(reply)

    def _apply_params(self, reply: Any) -> None:
        self.store = reply.store
        overflow = len(self._param_out) + len(reply.messages) - _PARAM_QUEUE
        if overflow > 0:  # a list request costs 376 replies: never let a flood of them pile up
            self.refused["parameter replies dropped (queue full)"] += overflow
        self._param_out.extend(reply.messages)
        self._param_ready.set()
        if reply.changed:
            self.event("parameters set: " + ", ".join(f"{n}={self.store[n]}" for n in reply.changed[:4])
                       + (" ..." if len(reply.changed) > 4 else ""))
            if self.options.params_file is not None:
                save_params(self.store, self.options.params_file)
            if self.telemetry is not None:
                self.telemetry.params(dict(self.store.values))

    def _follow(self, msg: Any) -> None:
        """A ground station's position target (LOCAL_NED) becomes the hold target: the vehicle
        moves there along a transit from the current reference (hold mode, once holding)."""
        holding = self.scenario is None and self.scenario_time is not None \
            and isinstance(self.phase, (phases.Hold, phases.Transit))
        if not holding or msg.target_component not in (0, 191) \
                or msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        now = self.status.state_time
        current = phases.phase_reference(self.phase, now)
        position = np.asarray(current.position, dtype=float)
        if not msg.type_mask & 0b111:  # position not ignored
            position = ned_to_nwu([msg.x, msg.y, msg.z])
        yaw = float(current.yaw)
        if not msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
            if not math.isfinite(msg.yaw):
                return
            yaw = float(euler_ned_to_nwu([0.0, 0.0, msg.yaw])[2])
        if np.all(np.isfinite(position)) and math.isfinite(yaw):
            position[2] = max(position[2], 0.3)  # never a target in the ground
            target = phases.Hold(tuple(map(float, position)), yaw)
            if target == self._follow_target:
                return  # a ground station streams its target: the same one changes nothing
            self.phase = phases.transit(current.position, position, yaw, now)
            self._follow_target = target

    async def _heartbeat(self) -> None:
        assert self.link is not None
        while True:
            self.link.send(self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                mavlink.MAV_STATE_ACTIVE))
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
            if self.status.system is None or self._lost:
                continue
            now = time.monotonic()
            # Silent for 3 s of wall time, or no heartbeat for 3 s of both vehicle and wall
            # time: a lockstep vehicle slower than real time still beats every vehicle second.
            silent = now - max(self.status.heartbeat_wall, self.status.telemetry_wall)
            no_heartbeat = min(now - self.status.heartbeat_wall,
                               self.status.state_time - self.status.heartbeat_sim)
            if silent > HEARTBEAT_LOSS_S or no_heartbeat > HEARTBEAT_LOSS_S:
                self._declare_lost()

    def _declare_lost(self) -> None:
        self._lost = True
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
                if self.output_enabled and self.last_setpoint is not None and not self._lost:
                    self.link.send(self.last_setpoint)
                continue
            self._new_state.clear()
            if not self.output_enabled or self._lost or self.status.state is None:
                continue
            self._tick(self.status.state, self.status.state_time)

    def _position(self) -> np.ndarray:
        assert self.status.state is not None
        return np.asarray(self.status.state.position, dtype=float)

    def _yaw(self) -> float:
        assert self.status.state is not None
        return float(quat_to_euler(self.status.state.quaternion)[2])

    def _controller_for_store(self) -> FlightController:
        law = law_name(int(self.store["FC_CTRL"]))
        preset = PRESETS[int(self.store["FC_PRESET"])]
        output = "torque" if self.scenario is not None and self.scenario.rig == "gimbal" else (
            "attitude", "torque")[int(self.store["FC_OUTPUT"])]
        self._controller_store = self.store
        self._controller_built_from = self._controller_key()
        self.vehicle = dataclasses.replace(NominalVehicle(), tilt_max=math.radians(float(self.store["FC_TILT_MAX"])))
        return FlightController(
            law=law, output=output, rate_hz=float(self.store["FC_RATE_HZ"]), vehicle=self.vehicle,
            gains=self.store.gains(law, preset_gains(law, preset)),
        )

    def _controller_key(self) -> tuple[Any, ...]:
        """What the controller was built from: law, preset and that law's gain values."""
        law = law_name(int(self.store["FC_CTRL"]))
        gains = tuple(self.store[p.name] for p in PARAMETERS if p.law == law)
        return (law, int(self.store["FC_PRESET"]), gains)

    def _follow_parameters(self, controller: FlightController) -> None:
        """A changed FC_CTRL or gain switches the law at this step, bumplessly."""
        if self.store is self._controller_store:
            return
        self._controller_store = self.store
        key = self._controller_key()
        if key == self._controller_built_from:
            return
        self._controller_built_from = key
        law = key[0]
        if law != controller.law:
            self.event(f"law switched to {law.upper()}", law=law)
        controller.switch(law, gains=self.store.gains(law, preset_gains(law, PRESETS[key[1]])))

    def _tick(self, state: VehicleState, t: float) -> None:
        assert self.link is not None
        reference = phases.phase_reference(self.phase, t)
        started = time.perf_counter()
        if reference is None or self.controller is None:
            setpoint, command, clipped = self._idle_setpoint(), None, False
        else:
            try:
                self._follow_parameters(self.controller)
            except ValueError as exc:  # GainError: values each in range, together refused by the law
                self.event(f"gains not applied, {self.controller.law.upper()} flies on: {exc}",
                           mavlink.MAV_SEVERITY_WARNING)
            try:
                command = self._guarded(t, state, reference, self.controller.update(t, state, reference))
            except ControlInputError as exc:
                self.skipped_ticks += 1
                if self.skipped_ticks == 1 or self.skipped_ticks % 1000 == 0:
                    self.event(f"control step skipped ({self.skipped_ticks}): {exc}")
                return
            setpoint, clipped = self._setpoint(command)
        compute_time = time.perf_counter() - started
        self.link.send(setpoint)
        self.last_setpoint = setpoint
        self.timing = record_tick(self.timing, t, time.monotonic(), compute_time)
        if command is not None and self.scenario_time is not None \
                and isinstance(self.phase, (phases.Flying, phases.Hold, phases.Transit)) \
                and t - self._t0 < self._log_until - 1e-9:
            self._log_tick(t, state, reference, command, clipped, compute_time)
        if self.telemetry is not None:
            self.telemetry.tick(self, state, reference, command)

    def _guarded(self, t: float, state: VehicleState, reference: Any, command: Command) -> Command:
        """The command to fly: this tick's, or, when the divergence detector finds the law
        diverging, the fallback law's (`_fall_back`). The detector re-arms whenever the
        controller's configuration changes (a switch, new gains, a new controller)."""
        assert self.controller is not None
        guard = self.guard
        if guard.store is not self.store:
            guard.store, guard.limits = self.store, guard_limits(self.store)
        if guard.limits is None or self.controller.law == FALLBACK_LAW:
            return command
        if guard.config is not self.controller.config:
            guard.config = self.controller.config
            guard.bounds = bounds_for(guard.config.vehicle, guard.config.gains)
            guard.state, guard.good_u = GuardState(), None
        assert guard.bounds is not None
        guard.state, verdict = check(guard.limits, guard.bounds, guard.state, t, state, command,
                                     None if reference.is_attitude_only else reference.position)
        if verdict is None:
            if guard.state.quiet:
                guard.good_u = command.u
            return command
        return self._fall_back(verdict, t, state, reference)

    def _fall_back(self, verdict: Verdict, t: float, state: VehicleState, reference: Any) -> Command:
        """Hand the vehicle to FALLBACK_LAW at once — a cross-fade would keep mixing in the
        diverging law — starting from the last good command; FC_CTRL follows (PARAM_VALUE to
        every peer, the parameter file, MQTT), the event goes out as STATUSTEXT and on MQTT."""
        assert self.controller is not None
        diverged = self.controller.law
        preset = PRESETS[int(self.store["FC_PRESET"])]
        self.controller.switch(FALLBACK_LAW, gains=self.store.gains(FALLBACK_LAW, preset_gains(FALLBACK_LAW, preset)),
                               immediate=True, previous_u=self.guard.good_u)
        store = self.store.with_value("FC_CTRL", law_id(FALLBACK_LAW))
        self._apply_params(ParamReply(store, (param_value_message(lookup("FC_CTRL"), store["FC_CTRL"]),),
                                      ("FC_CTRL",)))
        self._controller_store, self._controller_built_from = self.store, self._controller_key()
        record = {**dataclasses.asdict(verdict), "law": diverged, "fallback": FALLBACK_LAW}
        self.guard.fallbacks.append(record)
        # the last event of the tick: MQTT's status topic holds the latest one
        self.event(f"guard: {diverged.upper()} diverged ({verdict.reason}); {FALLBACK_LAW.upper()} in command",
                   mavlink.MAV_SEVERITY_CRITICAL, guard=record)
        return self.controller.update(t, state, reference)

    def _log_tick(self, t: float, state: VehicleState, reference: Any, command: Command,
                  clipped: bool, compute_time: float) -> None:
        assert self.link is not None and self.tlog is not None
        t_scenario = t - self._t0
        self.scenario_time = t_scenario
        euler = quat_to_euler(state.quaternion)
        y = np.concatenate((state.position, euler))
        y_ref = np.concatenate((reference.position, command.attitude_reference)) \
            if not reference.is_attitude_only else np.concatenate((np.full(3, np.nan), reference.attitude))
        u = np.asarray(command.u, dtype=float).copy()
        if command.torque is None:
            u[3:] = np.nan  # the vehicle's own attitude loop computed these
        if reference.is_attitude_only:
            u[:3] = np.nan
        law = law_id(self.controller.law) if self.controller is not None else -1
        self.tlog.write(encode_tick(self.link.mav, t_scenario, law, y, y_ref, u, clipped,
                                    compute_time).pack(self.link.mav))

    def _idle_setpoint(self) -> Any:
        assert self.link is not None
        if int(self.store["FC_OUTPUT"]) == 1:
            return self.link.mav.set_actuator_control_target_encode(
                int(self.status.state_time * 1e6), 0, self.status.system or 1, self.status.component or 1,
                [0.0] * 8)
        yaw = self.phase.yaw if isinstance(self.phase, phases.Idle) else 0.0
        q = quat_nwu_flu_to_ned_frd(euler_to_quat([0.0, 0.0, yaw]))
        return self.link.mav.set_attitude_target_encode(
            int(self.status.state_time * 1e3), self.status.system or 1, self.status.component or 1,
            0b111, q.tolist(), 0.0, 0.0, 0.0, 0.0)

    def _setpoint(self, command: Command) -> tuple[Any, bool]:
        assert self.link is not None
        return encode_setpoint(
            self.link.mav, command, self.vehicle,
            (float(self.store["FC_THR_MIN"]), float(self.store["FC_THR_MAX"])),
            (self.status.system or 1, self.status.component or 1), self.status.state_time)

    # ------------------------------------------------------------------ mission

    async def _command(self, command: int, *params: float, retries: int = _COMMAND_RETRIES) -> int:
        """COMMAND_LONG to the vehicle; the MAV_RESULT, or FlightAborted when never acknowledged."""
        assert self.link is not None
        padded = [*map(float, params), *([0.0] * (7 - len(params)))]
        for attempt in range(retries):
            future: asyncio.Future[int] = asyncio.get_running_loop().create_future()
            self._acks[command] = future
            self.link.send(self.link.mav.command_long_encode(
                self.status.system or 1, self.status.component or 1, command, attempt, *padded))
            try:
                async with asyncio.timeout(_COMMAND_TIMEOUT):
                    result = await future
            except TimeoutError:
                self._check_link()
                continue
            finally:
                self._acks.pop(command, None)
            if result == mavlink.MAV_RESULT_IN_PROGRESS:
                continue
            return result
        raise FlightAborted(f"command {command} never acknowledged")

    async def _command_ok(self, what: str, command: int, *params: float) -> None:
        result = await self._command(command, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise FlightAborted(f"{what} refused by the vehicle (MAV_RESULT {result})")

    def _check_link(self) -> None:
        if self._lost or self._losses != self._losses_seen:
            raise VehicleLost()

    async def _until(self, condition: Callable[[], bool], timeout: float | None) -> None:
        """Wait (wall clock ≤ timeout; None: no limit) until condition() holds; VehicleLost
        when the link goes meanwhile."""
        async with asyncio.timeout(timeout):
            while not condition():
                self._check_link()
                await asyncio.sleep(0.005)
        self._check_link()

    async def _sim_wait(self, seconds: float, timeout: float) -> None:
        """Wait `seconds` of vehicle time (fast in lockstep), at most `timeout` wall seconds."""
        start = self.status.state_time
        await self._until(lambda: self.status.state_time - start >= seconds, timeout)

    def _on_ground(self) -> bool:
        if self.status.landed_state in (mavlink.MAV_LANDED_STATE_ON_GROUND,):
            return True
        if self.status.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
            return False
        return self.status.state is None or float(self.status.state.position[2]) < 0.15

    async def _mission(self) -> None:
        """The flow of one attempt (restarted from the top after a link loss)."""
        self._losses_seen = self._losses
        self.output_enabled = False
        self.controller = None
        self.scenario_time = None  # scenario time starts again, or not at all once flown
        # waiting for a vehicle has no deadline: a service may start long before its vehicle
        await self._until(lambda: self.status.system is not None and not self._lost, timeout=None)
        self.event(f"vehicle {self.status.system}/{self.status.component} found")
        rate = int(self.store["FC_RATE_HZ"])
        for message_id, hz in _MESSAGE_RATES.items():
            await self._command_ok("message interval", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                   message_id, 1e6 / (hz or rate) if hz >= 0 else -1)
        await self._until(lambda: self.status.state is not None, timeout=10.0)
        self.timing = dataclasses.replace(self.timing, nominal_period=1.0 / rate, last_state_time=None)

        gimbal = self.scenario is not None and self.scenario.rig == "gimbal"
        if self._flown and (gimbal or self._on_ground()) and not self.status.armed:
            self.result = "landed"  # the loss came after the flight: nothing is left to do
            return
        if self._on_ground() and not gimbal:
            self.phase = phases.Idle(self._yaw())
        else:  # still flying after a link loss (or on the rig): hold where it is
            self.controller = self._controller_for_store()
            self.phase = phases.Hold(None if gimbal else tuple(self._position()), 0.0 if gimbal else self._yaw())
        self.output_enabled = True
        await self._sim_wait(_STREAM_BEFORE_OFFBOARD, timeout=10.0)
        await self._command_ok("OFFBOARD", mavlink.MAV_CMD_DO_SET_MODE,
                               mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _PX4_OFFBOARD)
        self.event("OFFBOARD")
        if not self.status.armed:
            await self._command_ok("arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.event("armed")

        if self._flown:
            pass  # the loss came after the scenario: land from where it holds
        elif gimbal:
            self.phase = phases.Hold(None, 0.0)
        else:
            start, yaw = self._start_pose()
            if self.controller is None:
                self.controller = self._controller_for_store()
            self.phase = phases.transit(self._position(), start, yaw, self.status.state_time)
            self.event("taking off" if self._on_ground() else "going to the start")
            await self._until(lambda: phases.transit_done(self.phase, self.status.state_time)
                              or not isinstance(self.phase, phases.Transit), timeout=120.0)
            self.phase = phases.Hold(tuple(start), yaw)
        if not self._flown:
            await self._sim_wait(_SETTLE_BEFORE_SCENARIO, timeout=60.0)
            if self.scenario is None:
                await self._hold_until_stopped()
            else:
                await self._fly_scenario()
            self._flown = True
        if not gimbal:
            await self._land()
        # On the test stand the vehicle never "lands": disarm it as an operator would, forced.
        await self._command_ok("disarming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                               _FORCE_DISARM if gimbal else 0)
        self.output_enabled = False
        self.event("disarmed")
        self.result = "landed"

    def _start_pose(self) -> tuple[np.ndarray, float]:
        if self.scenario is None:
            position = self._position()
            position[2] = float(self.store["FC_HOLD_ALT"])
            return position, self._yaw()
        return np.asarray(self.scenario.initial.position, dtype=float), float(self.scenario.initial.euler[2])

    def _start_scenario_time(self, index: int) -> None:
        assert self.link is not None and self.tlog is not None
        self._t0 = self.status.state_time
        self.scenario_time = 0.0
        self.tlog.write(encode_meta(self.link.mav, index, int(self.store["FC_OUTPUT"]),
                                    int(self.store["FC_PRESET"]), float(self.store["FC_RATE_HZ"]))
                        .pack(self.link.mav))

    async def _fly_scenario(self) -> None:
        assert self.scenario is not None
        index = scenario_index(self.scenario_name) if self.scenario_name in scenario_names() else -1
        duration = self.options.duration if self.options.duration is not None else self.scenario.duration
        self._start_scenario_time(index)
        self._log_until = duration  # the log ends at the duration asked, to the tick
        self.phase = phases.Flying(self.scenario, self._t0)
        ack = asyncio.create_task(self._command(_MAV_CMD_SCENARIO_START, index, retries=1),
                                  name="scenario-start")
        self.event(f"scenario {self.scenario.name}: t = 0", scenario=self.scenario.name)
        last_report = 0.0
        async with asyncio.timeout(max(60.0, 20 * duration)):
            while self.status.state_time - self._t0 < duration:
                self._check_link()
                if self._stop.is_set():
                    break
                t = self.status.state_time - self._t0
                if t - last_report >= 5.0:
                    last_report = t
                    self.progress(f"  t = {t:5.1f} / {duration:g} s  law {self.controller.law.upper()}")
                await asyncio.sleep(0.01)
        with contextlib.suppress(FlightAborted, VehicleLost):
            result = await ack
            if result != mavlink.MAV_RESULT_ACCEPTED:
                self.event(f"the vehicle did not accept the scenario start (MAV_RESULT {result})")
        self.event(f"scenario done at t = {self.status.state_time - self._t0:.2f} s")

    async def _hold_until_stopped(self) -> None:
        self._start_scenario_time(-1)
        self._log_until = self.options.duration if self.options.duration is not None else math.inf
        self.event("holding; a ground station may send SET_POSITION_TARGET_LOCAL_NED")
        duration = self.options.duration if self.options.duration is not None else math.inf
        while self.status.state_time - self._t0 < duration and not self._stop.is_set():
            self._check_link()
            if isinstance(self.phase, phases.Transit) and self._follow_target is not None \
                    and phases.transit_done(self.phase, self.status.state_time):
                self.phase = self._follow_target
            await asyncio.sleep(0.01)

    async def _land(self) -> None:
        self.event("landing")
        self.phase = phases.Descend(tuple(self._position()), self._yaw(), self.status.state_time)
        touchdown: list[float] = []

        def landed() -> bool:
            state = self.status.state
            grounded = state is not None and float(state.position[2]) < 0.05 and abs(float(state.velocity[2])) < 0.2
            if not grounded:
                touchdown.clear()
                return False
            touchdown.append(self.status.state_time)
            return touchdown[-1] - touchdown[0] >= _TOUCHDOWN_HOLD
        await self._until(landed, timeout=120.0)
        self.phase = phases.Idle(self._yaw())
        self.controller = None
        await self._sim_wait(0.2, timeout=5.0)

    # ------------------------------------------------------------------ run folder

    def _write_run_files(self) -> None:
        summary = {
            "result": self.result,
            "vehicle": self.options.vehicle_url,
            "scenario": self.scenario_name,
            "law": law_name(int(self.store["FC_CTRL"])),
            "output": ("attitude", "torque")[int(self.store["FC_OUTPUT"])],
            "preset": PRESETS[int(self.store["FC_PRESET"])],
            "rate_hz": int(self.store["FC_RATE_HZ"]),
            "timing": self.timing.summary(),
            "link": dataclasses.asdict(self.link.stats) if self.link is not None else None,
            "signing": self.options.signing_key is not None,
            "refused": dict(self.refused),
            "telemetry": self.telemetry.counters() if self.telemetry is not None else None,
            "guard_fallbacks": self.guard.fallbacks,
            "events": self.events,
        }
        (self.run_dir / "run.json").write_text(json.dumps(jsonable(summary), indent=1, default=str))
        save_params(self.store, self.run_dir / "params.json")


def evaluate_run(run_dir: Path, report: bool = True) -> tuple[dict[str, Any], Path | None]:
    """metrics.json (and, when asked, the report with its plots) of a run folder, from its
    tlog (fcservice.evaluation)."""
    from fcservice.evaluation.metrics import compute_metrics
    from fcservice.evaluation.report import RUN_FILE, metrics_document, write_report
    from fcservice.flightlog import read_flight_log

    log = read_flight_log(run_dir / "flight.tlog")
    metrics = compute_metrics(log)
    run_file = run_dir / RUN_FILE
    settings = json.loads(run_file.read_text()) if run_file.is_file() else {}
    report_path = write_report(run_dir, log, metrics, params=settings) if report else None
    payload = metrics_document(log, metrics)
    (run_dir / "metrics.json").write_text(json.dumps(payload, indent=1))
    return payload, report_path


# ---------------------------------------------------------------------- CLI


def run_folder(out_dir: Path, scenario: str | None, law: str) -> Path:
    """A new folder per flight: OUT/<UTC time>-<scenario|hold>-<law>."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    return Path(out_dir) / f"{stamp}-{scenario or 'hold'}-{law}"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicle", default=DEFAULT_VEHICLE_URL, metavar="URL",
                        help="MAVLink link to the vehicle: udpin:HOST:PORT (default "
                             f"{DEFAULT_VEHICLE_URL}), udpout:HOST:PORT or tcp:HOST:PORT")
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--scenario", metavar="S", help=f"scenario to fly: {', '.join(scenario_names())}")
    what.add_argument("--hold", action="store_true",
                      help="take off and hold (following SET_POSITION_TARGET_LOCAL_NED) until stopped")
    parser.add_argument("--law", type=str.lower, metavar="L", help=f"control law (FC_CTRL): {', '.join(LAWS)}")
    parser.add_argument("--output", choices=("attitude", "torque"), help="setpoint type (FC_OUTPUT)")
    parser.add_argument("--preset", choices=PRESETS, help="gain preset (FC_PRESET)")
    parser.add_argument("--rate", type=int, metavar="HZ", help="control rate (FC_RATE_HZ)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="scenario seconds to fly (default: the whole scenario; hold: until stopped)")
    parser.add_argument("--mqtt", metavar="URL",
                        help="MQTT broker for telemetry: mqtt://HOST[:PORT] (1883), mqtts://HOST[:PORT] (TLS, 8883)")
    parser.add_argument("--mqtt-user", metavar="NAME", help="MQTT user name")
    parser.add_argument("--mqtt-password-file", type=Path, metavar="FILE",
                        help="file holding the MQTT password (default: the FCS_MQTT_PASSWORD environment variable)")
    parser.add_argument("--mqtt-ca", type=Path, metavar="FILE",
                        help="mqtts: PEM CA certificate(s) to trust for the broker (default: the system's)")
    parser.add_argument("--mqtt-cert", type=Path, metavar="FILE", help="mqtts: client certificate (PEM)")
    parser.add_argument("--mqtt-key", type=Path, metavar="FILE", help="mqtts: the client certificate's key (PEM)")
    parser.add_argument("--name", default="1", help="vehicle name in the MQTT topics fcs/<name>/…")
    parser.add_argument("--params", type=Path, metavar="FILE", help="JSON parameter file, kept up to date")
    parser.add_argument("--out", type=Path, default=Path("runs"), metavar="DIR", help="where run folders go")
    parser.add_argument("--quiet", action="store_true", help="print only the result")
    parser.add_argument("--signing-key", type=Path, metavar="FILE", default=os.environ.get(SIGNING_KEY_ENV) or None,
                        help="MAVLink 2 signing: the 32-byte secret as 64 hex characters; frames are then "
                             "signed, and unsigned or badly signed ones (but heartbeats) refused "
                             f"(default: ${SIGNING_KEY_ENV}, if set)")


def signing_key_from_args(args: argparse.Namespace) -> bytes | None:
    """The key of ``--signing-key FILE`` (None without it); UserError (one line) for a bad file."""
    if args.signing_key is None:
        return None
    try:
        return load_signing_key(args.signing_key)
    except SigningKeyError as exc:
        raise UserError(str(exc)) from None


def mqtt_security_from_args(args: argparse.Namespace) -> BrokerSecurity | None:
    """The ``--mqtt-*`` options, checked against ``--mqtt`` (password read, TLS files loaded)."""
    given = [f"--{name.replace('_', '-')}" for name in ("mqtt_user", "mqtt_password_file", "mqtt_ca", "mqtt_cert",
                                                         "mqtt_key") if getattr(args, name) is not None]
    if args.mqtt is None:
        if given:
            raise UserError(f"{', '.join(given)}: needs a broker (--mqtt URL)")
        return None
    from fcservice.service.mqtt import BrokerConfigError, BrokerSecurity, broker_config

    security = BrokerSecurity(args.mqtt_user, args.mqtt_password_file, args.mqtt_ca, args.mqtt_cert, args.mqtt_key)
    try:
        broker_config(args.mqtt, security)
    except BrokerConfigError as exc:
        raise UserError(str(exc)) from None
    return security


def options_from_args(args: argparse.Namespace) -> ServiceOptions:
    """Validated options; UserError (one line) for anything a user got wrong."""
    try:
        parse_url(args.vehicle)
    except LinkUrlError as exc:
        raise UserError(str(exc)) from None
    if args.scenario is not None:
        try:
            load_scenario(args.scenario)
        except ScenarioError as exc:
            raise UserError(str(exc)) from None
    mqtt_security = mqtt_security_from_args(args)
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 s, got {args.duration}")
    signing_key = signing_key_from_args(args)
    if args.law is not None and args.law not in LAWS:
        raise UserError(f"unknown law {args.law!r}; choose one of {', '.join(LAWS)}")
    options = ServiceOptions(
        vehicle_url=args.vehicle, scenario=args.scenario, law=args.law, output=args.output,
        hold=args.hold, preset=args.preset, rate_hz=args.rate, duration=args.duration, mqtt_url=args.mqtt,
        mqtt_security=mqtt_security, vehicle_name=args.name, params_file=args.params, out_dir=args.out,
        quiet=args.quiet, signing_key=signing_key,
    )
    try:
        FlightService._initial_store(options)
    except (ParamFileError, UnknownLawError, ValueError) as exc:
        raise UserError(str(exc)) from None
    return options


class StopSignals:
    """SIGINT and SIGTERM for the whole life of a command (enter it first, in the main thread).

    While a service is attached a signal asks it to stop (land, or leave the vehicle safe); one
    that comes before is kept for the service to stop at once, one after it has flown is
    ignored: the run folder and the metrics are always written, the exit is always clean.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: list[int] = []
        self._stop: Callable[[], object] | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.received.append(signum)
        if self._stop is not None:
            self._stop()

    def attach(self, service: FlightService) -> None:
        """Route signals to `service` (from inside its event loop) until :meth:`detach`."""
        loop = asyncio.get_running_loop()
        # A Python signal handler runs between two bytecodes of the loop's thread: hand the
        # stop to the loop, which also wakes it.
        self._stop = lambda: loop.call_soon_threadsafe(service.stop)
        if self.received:
            service.stop()

    def detach(self) -> None:
        self._stop = None


async def fly(options: ServiceOptions, run_dir: Path, progress: Callable[[str], None] | None = None,
              on_start: Callable[[FlightService], None] | None = None,
              signals: StopSignals | None = None) -> int:
    """Run one service until it has flown (or is stopped by SIGINT/SIGTERM).

    `signals`: the command's own :class:`StopSignals` (installed for its whole life); without,
    they are installed for the flight only.
    """
    service = FlightService(options, run_dir, progress)
    with contextlib.ExitStack() as stack:
        if signals is None:
            signals = stack.enter_context(StopSignals())
        signals.attach(service)
        stack.callback(signals.detach)
        if on_start is not None:
            on_start(service)
        return await service.run()


def run(args: argparse.Namespace) -> int:
    with StopSignals() as signals:
        return _run(args, signals)


def _run(args: argparse.Namespace, signals: StopSignals) -> int:
    options = options_from_args(args)
    store = FlightService._initial_store(options)
    scenario = options.scenario or (
        scenario_names()[int(store["FC_SCENARIO"])] if int(store["FC_SCENARIO"]) >= 0 else None)
    run_dir = run_folder(options.out_dir, scenario and Path(scenario).stem, law_name(int(store["FC_CTRL"])))
    progress = None if options.quiet else (lambda text: print(text, flush=True))
    code = asyncio.run(fly(options, run_dir, progress, signals=signals))
    summary = json.loads((run_dir / "run.json").read_text())
    if summary["scenario"] is not None:
        try:
            metrics, _ = evaluate_run(run_dir, report=False)  # plots: `fcservice report RUN`
        except ValueError as exc:
            print(f"no metrics: {exc}", file=sys.stderr)
        else:
            print("  ".join(f"{key} {metrics[key]:.4f}" for key in ("rmse_position", "rmse_rotation")
                            if isinstance(metrics.get(key), float)), flush=True)
    print(f"{summary['result']}; run folder {run_dir}")
    return code
