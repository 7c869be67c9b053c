"""The plant's asyncio shell: the emulated PX4-like autopilot on its two MAVLink links.

Wiring only; decisions live in the pure modules (`modes`, `setpoints`, `core`, `params`,
`telemetry`). Like PX4 SITL the vehicle (system 1, component 1) has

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
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from plant import estimator as estimation
from plant import frames
from plant.autopilot import ardupilot
from plant.autopilot import modes as mode_rules
from plant.autopilot import params as plant_params
from plant.autopilot import telemetry
from plant.autopilot.core import AutopilotCore, Setpoint
from plant.autopilot.fidelity import (
    DEFAULT_FIDELITY,
    EXTENSION_CAPABILITY,
    EXTENSIONS,
    FIDELITIES,
    TORQUE_EXTENSION,
    Fidelity,
    fidelity_of,
)
from plant.autopilot.land_detector import (
    LandDetectorInputs,
    LandDetectorParams,
    LandDetectorState,
    land_detector_step,
)
from plant.autopilot.modes import LossAction, Mode, ModeState
from plant.autopilot.setpoints import (
    AttitudeSetpoint,
    InvalidSetpoint,
    PositionSetpoint,
    attitude_setpoint_from_mavlink,
    position_setpoint_from_mavlink,
    torque_setpoint_from_mavlink,
)
from plant.catalogue import AUTOPILOTS
from plant.link import MavlinkLink, Received, TlogWriter
from plant.scenario import Scenario, load_scenario, scenario_names
from plant.simulator import PlantState, Simulator

__all__ = ["API_DEFAULT", "GCS_DEFAULT", "PlantConfig", "PlantServer", "PlantStats"]

SYSTEM_ID = 1
COMPONENT_ID = 1
API_DEFAULT = "udpout:127.0.0.1:14540?bind=0.0.0.0:14580"
GCS_DEFAULT = "udpout:127.0.0.1:14550?bind=0.0.0.0:18570"
_HEARTBEAT_PERIOD_S = 1.0
_REJECT_TEXT_PERIOD_S = 1.0  # wall clock: rejection STATUSTEXTs are for people
_TAKEOFF_REACHED_M = 0.1
_RTL_ARRIVED_M = 0.3   # a return this close over its point descends
_EPOLL_MARGIN_S = 5e-5  # see _epoll_sleep
# what an offboard program flies with: attitude, torque (the extension) and position targets
_SETPOINT_KINDS = ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET", "SET_POSITION_TARGET_LOCAL_NED")

# Default streams [Hz] per link, PX4-like: the API link ("onboard") fast, the GCS link slower.
_API_RATES = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 10.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}
_GCS_RATES = {
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 5.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}


@dataclass(frozen=True)
class PlantConfig:
    """How to run the plant (the CLI's options)."""

    api: str | None = API_DEFAULT
    gcs: str | None = GCS_DEFAULT
    lockstep: bool = False
    rate_hz: float = 250.0           # control period = 1 / rate_hz
    lockstep_wait_s: float = 0.2     # wall time without a setpoint before real time takes over
    scenario: str | None = None      # catalogue name or a .toml path
    model: str = "newton-euler"
    rig: str | None = None           # default: the scenario's rig, else free
    dt: float = 1e-3
    disturbances: bool = True
    tlog: str | None = None
    signing_key: bytes | None = None  # MAVLink 2 signing on both links (plant.link.load_signing_key)
    api_rx_limit_hz: float | None = 20_000.0  # frames/s per peer; above a lockstep service's pace
    gcs_rx_limit_hz: float | None = 1_000.0   # frames/s per peer; a ground station sends far less
    fidelity: str = DEFAULT_FIDELITY          # "px4": as measured on PX4 SITL; "ideal" (plant.autopilot.fidelity)
    extensions: tuple[str, ...] = ()          # non-PX4 extensions at px4 fidelity ("torque")
    estimator: str | None = None              # "model" or "truth"; None: model at px4 fidelity, else truth
    estimator_seed: int = 0
    autopilot: str = "px4"                    # the dialect: "px4" (at `fidelity`) or "ardupilot" (ArduCopter)

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot {self.autopilot!r} is not one of {', '.join(AUTOPILOTS)}")
        if self.autopilot == "ardupilot" and self.extensions:
            raise ValueError("extensions are PX4-dialect additions; ArduCopter has none")
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"fidelity {self.fidelity!r} is not one of {', '.join(FIDELITIES)}")
        unknown = [name for name in self.extensions if name not in EXTENSIONS]
        if unknown:
            raise ValueError(f"extension {unknown[0]!r} is not one of {', '.join(EXTENSIONS)}")
        if self.estimator is not None and self.estimator not in estimation.ESTIMATORS:
            raise ValueError(f"estimator {self.estimator!r} is not one of {', '.join(estimation.ESTIMATORS)}")

    @property
    def estimator_kind(self) -> str:
        return self.estimator or ("model" if fidelity_of(self.autopilot, self.fidelity).estimator_timing else "truth")


@dataclass(frozen=True)
class PlantStats:
    """What the plant counted, for tests and the console."""

    rejected_setpoints: int
    accepted_setpoints: int
    stale_setpoints: int  # lockstep: valid, but answering an older state, so not a clock tick
    forwarded: int
    last_rejection: str
    internal_errors: int = 0  # frames whose handling raised (a bug): reported, never fatal
    ignored_setpoints: int = 0  # torque setpoints without the torque extension: dropped, as PX4 does


@dataclass
class _Channel:
    """One link with its own telemetry intervals (SET_MESSAGE_INTERVAL is per link, as in PX4)."""

    name: str
    link: MavlinkLink
    intervals: dict[int, float]              # message id → period [s, simulation time]
    next_due: dict[int, float] = field(default_factory=dict)


def _epoll_sleep(delay: float) -> float:
    """The asyncio sleep that wakes nearest ``delay`` [s] from now.

    The event loop's epoll rounds every timeout up to a whole millisecond, so sleeping
    ``delay`` wakes 0–1 ms late (0.5 ms on average, the clock's jitter). Asking for the
    nearest whole millisecond, a hair less so the loop's own time before epoll cannot
    round it up once more, wakes within ±0.5 ms instead, at no CPU cost; the next tick's
    deadline is still ``next_tick`` exactly, so nothing drifts.
    """
    return max(round(delay, 3) - _EPOLL_MARGIN_S, 0.0)


def _whole(value: float, unused: int = 0) -> int:
    """A COMMAND_LONG parameter as an integer; NaN (how MAVSDK marks an unused one) is ``unused``."""
    return int(round(value)) if math.isfinite(value) else unused


def _initial_values(config: PlantConfig) -> dict[str, float]:
    values = plant_params.default_values()
    names = scenario_names()
    if config.scenario is not None and config.scenario in names:
        values["SIM_SCENARIO"] = names.index(config.scenario)
    values["SIM_MODEL"] = plant_params.MODELS.index(config.model)
    if config.rig is not None:
        values["SIM_RIG"] = plant_params.RIGS.index(config.rig)
    values["SIM_DT"] = config.dt
    values["SIM_DIST_EN"] = int(config.disturbances)
    return values


class PlantServer:
    """The emulated autopilot: links, clock, modes, commands, parameters, telemetry.

    Use as an async context manager (it runs in a background task) or ``await serve()``.
    """

    def __init__(self, config: PlantConfig = PlantConfig(), print_line: Callable[[str], None] | None = None) -> None:
        if not (math.isfinite(config.rate_hz) and 1.0 <= config.rate_hz <= 1.0 / config.dt):
            raise ValueError(f"control rate must be 1..{1.0 / config.dt:g} Hz (the physics rate), got {config.rate_hz:g}")
        self.config = config
        self._print = print_line or (lambda line: None)
        self._configured_scenario: Scenario | None = (
            load_scenario(config.scenario) if config.scenario is not None else None)
        self.values = _initial_values(config)
        if config.rig is None and self._configured_scenario is not None:
            self.values["SIM_RIG"] = plant_params.RIGS.index(self._configured_scenario.rig)
        self.fidelity: Fidelity = fidelity_of(config.autopilot, config.fidelity)
        self.parameters = plant_params.ARDUPILOT_PARAMETERS if self.fidelity.ardupilot else plant_params.PARAMETERS
        self.extensions = self.fidelity.extensions(config.extensions)
        self.modes = ModeState(mode=self.fidelity.boot_mode)
        self.core = self._build_core()
        self._estimator_rng = np.random.default_rng(config.estimator_seed)
        self._estimator: estimation.EstimatorState | None = None
        self._estimate: PlantState | None = None   # the latest estimate (None: the truth is reported)
        self._next_estimate = 0.0
        self._new_estimate = True
        self._land = LandDetectorState()
        self._home: tuple[float, ...] = (0.0, 0.0, 0.0)   # where the vehicle armed: AUTO_RTL returns there
        self.channels: list[_Channel] = []
        self._offboard_setpoint: Setpoint | None = None
        self._hold_target: PositionSetpoint | None = None
        self._setpoint_channel: _Channel | None = None
        self._last_setpoint_wall = -math.inf
        self._last_target_t = -math.inf    # ArduCopter's GUID_TIMEOUT: when the last target came [sim s]
        self._resting_since: float | None = None   # ArduCopter's land detector: on the ground since
        self._spool_since: float | None = None     # ArduCopter: positive thrust asked, landed, since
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

    # ------------------------------------------------------------------ the vehicle

    def _scenario(self) -> Scenario | None:
        index = int(self.values["SIM_SCENARIO"])
        return load_scenario(scenario_names()[index]) if index >= 0 else self._configured_scenario

    def _build_core(self) -> AutopilotCore:
        """A fresh vehicle from the parameters, resting on the ground below its scenario's start."""
        simulator = Simulator(
            plant_params.vehicle_params(self.values),
            scenario=self._scenario(),
            model=plant_params.MODELS[int(self.values["SIM_MODEL"])],
            rig=plant_params.RIGS[int(self.values["SIM_RIG"])],
            dt=float(self.values["SIM_DT"]),
            disturbances=bool(self.values["SIM_DIST_EN"]),
        )
        simulator.reset(on_ground=True)
        return AutopilotCore(simulator, control_period=1.0 / self.config.rate_hz,
                             gains=plant_params.attitude_gains(self.values))

    @property
    def stats(self) -> PlantStats:
        return PlantStats(self._rejected, self._accepted, self._stale, self._forwarded, self._last_rejection,
                          self._internal_errors, self._ignored)

    @property
    def landed(self) -> bool:
        """On the ground as the autopilot judges it: PX4's land detector, ArduCopter's (at rest for
        a second), or the physics at rest."""
        if self.fidelity.ardupilot:
            return self._resting_for() >= ardupilot.LAND_COMPLETE_S \
                and not ardupilot.spooled(self._spool_since, self.core.state.t)
        return self._land.landed if self.fidelity.land_detector else self.core.state.landed

    def _resting_for(self) -> float:
        return 0.0 if self._resting_since is None else self.core.state.t - self._resting_since

    @property
    def estimator_params(self) -> estimation.EstimatorParams:
        """PX4's estimator cycle (EKF2_PREDICT_US on SIH's IMU), or one per control period without it."""
        if not self.fidelity.estimator_timing:
            period = self.core.control_period
            return estimation.EstimatorParams(imu_period_s=period, predict_period_s=period)
        return estimation.EstimatorParams(predict_period_s=float(self.values["EKF2_PREDICT_US"]) * 1e-6)

    @property
    def api_link(self) -> MavlinkLink | None:
        return next((c.link for c in self.channels if c.name == "api"), None)

    @property
    def gcs_link(self) -> MavlinkLink | None:
        return next((c.link for c in self.channels if c.name == "gcs"), None)

    # ------------------------------------------------------------------ lifecycle

    async def open(self) -> None:
        """Open the links (raises LinkUrlError for a bad or busy address)."""
        config = self.config
        if config.tlog is not None:
            self._tlog = TlogWriter(config.tlog)
        api_rates, gcs_rates = ({}, {}) if self.fidelity.ardupilot else (_API_RATES, _GCS_RATES)  # ArduCopter: none
        links = (("api", config.api, api_rates, config.api_rx_limit_hz),
                 ("gcs", config.gcs, gcs_rates, config.gcs_rx_limit_hz))
        streams: dict[tuple[int, int, int], int] = {}  # one replay memory for both links
        for link_id, (name, url, rates, limit) in enumerate(links):  # the link id signs: API 0, GCS 1
            if url is None:
                continue
            link = await MavlinkLink.open(url, system=SYSTEM_ID, component=COMPONENT_ID, tlog=self._tlog,
                                          signing_key=config.signing_key, signing_link_id=link_id,
                                          signing_streams=streams, rx_rate_limit=limit)
            self.channels.append(_Channel(name, link, {k: 1.0 / hz for k, hz in rates.items()}))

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

    def _physics_setpoint(self) -> Setpoint | None:
        if not self.modes.armed:
            return None
        if self.fidelity.ardupilot and self.modes.mode in (Mode.GUIDED, Mode.GUIDED_NOGPS):
            return self._guided_setpoint()
        if self.modes.mode.flies_targets:
            return self._offboard_setpoint
        if self.modes.mode is Mode.STABILIZE:
            return None   # the pilot's throttle: without a radio, none
        return self._hold_target

    def _guided_setpoint(self) -> Setpoint:
        """ArduCopter's GUIDED: the target; an attitude's thrust as raw thrust (GUID_OPTIONS bit 3) or a
        climb-rate demand; after GUID_TIMEOUT without a target (or before the first) level, climb rate 0."""
        state, target = self.core.state, self._offboard_setpoint
        if isinstance(target, PositionSetpoint):
            return target   # a position target is held, timeout or not
        expired = state.t - self._last_target_t > float(self.values["GUID_TIMEOUT"])
        if not isinstance(target, AttitudeSetpoint) or expired:
            level = tuple(frames.euler_to_quat([0.0, 0.0, float(state.euler[2])]).tolist())
            target, climb = AttitudeSetpoint(level, 0.0), 0.0  # type: ignore[arg-type]
        elif int(self.values["GUID_OPTIONS"]) & ardupilot.RAW_THRUST_OPTION:
            return self._spooling_up(target)
        else:
            climb = ardupilot.climb_rate_demand(target.thrust_norm, float(self.values["WP_SPD_UP"]),
                                                float(self.values["WP_SPD_DN"]))
        w, x, y, _ = state.quaternion
        thrust = ardupilot.climb_rate_thrust(climb, float(state.velocity[2]), 1.0 - 2.0 * (x * x + y * y),
                                             float(self.values["MOT_THST_HOVER"]))
        return replace(target, thrust_norm=thrust)

    def _spooling_up(self, target: AttitudeSetpoint) -> AttitudeSetpoint:
        """ArduCopter's spool-up: landed, a positive raw thrust first spools the motors up with
        the throttle at zero (`ardupilot.spooled`); a zero thrust on the ground ends it."""
        now = self.core.state.t
        if target.thrust_norm <= 0.0:
            if self._resting_for() > 0.0:
                self._spool_since = None
            return target
        if self._spool_since is None and self._resting_for() > 0.0:
            self._spool_since = now
        if self._spool_since is not None and not ardupilot.spooled(self._spool_since, now):
            return replace(target, thrust_norm=0.0)
        return target

    def _advance(self) -> None:
        """One control period of physics, then the estimate, modes and telemetry at the new time.

        Lockstep at px4 fidelity advances to the next estimate (ODOMETRY is what answers a
        setpoint, and PX4 gives one per estimator cycle).
        """
        while True:
            state = self.core.step(self._physics_setpoint())
            self._estimate_now(state)
            self._update_modes(state.t)
            self._send_telemetry(state.t)
            if not (self.config.lockstep and self.fidelity.estimator_timing and not self._new_estimate):
                return

    def _estimate_now(self, state: PlantState) -> None:
        """The estimator's cycle, if one is due (every period without PX4's timing), and the land detector."""
        self._new_estimate = not self.fidelity.estimator_timing or state.t + 1e-9 >= self._next_estimate
        if not self._new_estimate:
            return
        params = self.estimator_params
        self._next_estimate = max(self._next_estimate + params.output_period_s, state.t + 0.5 * params.output_period_s)
        if self.config.estimator_kind == "model":
            if self._estimator is None:
                self._estimator = estimation.estimator_start(params, 1, self._estimator_rng)
            truth = np.concatenate([state.position, state.velocity, state.quaternion, state.body_rates])[None, :]
            self._estimator, rows = estimation.estimator_step(params, self._estimator, truth, self._estimator_rng)
            row = rows[0]
            self._estimate = PlantState(state.t, row[0:3], row[3:6], row[6:10], row[10:13], state.rotor_speeds,
                                        state.landed)
        estimate = self._estimate or state
        if self.fidelity.ardupilot:
            self._resting_since = (self._resting_since if self._resting_since is not None else state.t) \
                if state.landed else None
            if not state.landed or not self.modes.armed:
                self._spool_since = None  # lifted off (or disarmed): the next landing is a landing
        if self.fidelity.land_detector:
            thrust = self.core.status.thrust_norm if self.modes.armed else 0.0
            velocity_ned = tuple(frames.nwu_to_ned(estimate.velocity).tolist())
            rates = tuple(estimate.body_rates.tolist())   # FLU: only the roll/pitch norm counts
            self._land = land_detector_step(
                self._land, LandDetectorInputs(state.t, self.modes.armed, thrust, velocity_ned, rates),  # type: ignore[arg-type]
                LandDetectorParams(hover_thrust=self.core.hover_thrust_norm))

    # ------------------------------------------------------------------ modes

    def _enter_mode(self, mode: Mode) -> None:
        """Where the autopilot's own modes fly to, fixed when the mode is entered."""
        state = self.core.state
        yaw = float(state.euler[2])
        position = tuple(float(v) for v in state.position)
        if mode is Mode.AUTO_TAKEOFF:
            target = (position[0], position[1], position[2] + float(self.values["MIS_TAKEOFF_ALT"]))
            self._hold_target = PositionSetpoint(target, yaw)  # type: ignore[arg-type]
        elif mode is Mode.AUTO_LAND:
            self._hold_target = PositionSetpoint(position, yaw, -self._land_speed)  # type: ignore[arg-type]
        elif mode in (Mode.POSCTL, Mode.AUTO_LOITER):
            self._hold_target = PositionSetpoint(position, yaw)  # type: ignore[arg-type]
        elif mode is Mode.AUTO_RTL:   # back over the arming point at the current height, then down
            self._hold_target = PositionSetpoint((self._home[0], self._home[1], position[2]), yaw)  # type: ignore[arg-type]

    @property
    def _land_speed(self) -> float:
        return float(self.values["LAND_SPD_MS" if self.fidelity.ardupilot else "MPC_LAND_SPEED"])

    def _set_modes(self, new: ModeState) -> None:
        old = self.modes
        self.modes = new
        if new.armed != old.armed:
            self.core.set_armed(new.armed)
            if new.armed:
                self._home = tuple(float(v) for v in self.core.state.position)
        if new.mode is not old.mode or (new.armed and not old.armed):
            self._enter_mode(new.mode)
        if new.mode is not old.mode and self.fidelity.ardupilot and new.mode.flies_targets:
            self._offboard_setpoint = None   # GUIDED starts afresh: level, climb rate 0 until a target

    def _update_modes(self, now: float) -> None:
        if self.fidelity.ardupilot:
            # ArduCopter has no offboard-loss mode change (GUID_TIMEOUT levels instead); its LAND
            # (an RTL's too) disarms a while after touchdown and stays in its mode
            if (self.modes.armed and self.modes.mode in (Mode.AUTO_LAND, Mode.AUTO_RTL)
                    and self._resting_for() >= ardupilot.LAND_DISARM_S):
                self._set_modes(replace(self.modes, armed=False, failsafe=False))
                self._statustext(mavlink.MAV_SEVERITY_INFO, "Disarming motors")
        else:
            loss_action = LossAction(int(self.values["COM_OBL_RC_ACT"]))
            if self.fidelity.no_rc and loss_action is LossAction.POSITION:
                loss_action = LossAction.RTL   # position mode needs sticks: PX4 returns instead
            new, text = mode_rules.on_tick(self.modes, now, float(self.values["COM_OF_LOSS_T"]), loss_action,
                                           disarmed_too=self.fidelity.offboard_needs_stream_disarmed)
            self._set_modes(new)
            if text:
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, text)
        state = self.core.state
        if self.landed and not self.fidelity.ardupilot:
            new, text = mode_rules.on_landed(self.modes)
            self._set_modes(new)
            if text:
                self._statustext(mavlink.MAV_SEVERITY_INFO, text)
        target = self._hold_target
        if (self.modes.mode is Mode.AUTO_RTL and target is not None and target.vertical_speed is None
                and math.hypot(state.position[0] - target.position_nwu[0], state.position[1] - target.position_nwu[1])
                < _RTL_ARRIVED_M):
            self._hold_target = PositionSetpoint(target.position_nwu, target.yaw, -self._land_speed)
        if (self.modes.mode is Mode.AUTO_TAKEOFF and self._hold_target is not None
                and state.position[2] >= self._hold_target.position_nwu[2] - _TAKEOFF_REACHED_M):
            target = self._hold_target
            new, text = mode_rules.on_takeoff_height(self.modes)
            self._set_modes(new)
            self._hold_target = target  # hold the takeoff height, not where it was reached
            self._statustext(mavlink.MAV_SEVERITY_INFO, text)

    # ------------------------------------------------------------------ sending

    def _snapshot(self) -> telemetry.Snapshot:
        stats = [c.link.stats for c in self.channels]
        return telemetry.Snapshot(
            state=self.core.state, inner=self.core.status, modes=self.modes, landed=self.landed,
            estimate=self._estimate or self.core.state, odometry_velocity_ned=self.fidelity.odometry_velocity_ned,
            rejected_setpoints=self._rejected,
            saturated_steps=self.core.simulator.saturation.saturated_steps,
            rx_bad_bytes=sum(s.rx_bad_bytes for s in stats),
            rx_dropped=sum(s.rx_dropped for s in stats),
        )

    def _send_telemetry(self, now: float) -> None:
        snapshot: telemetry.Snapshot | None = None
        if now >= self._next_heartbeat:
            self._next_heartbeat = max(self._next_heartbeat + _HEARTBEAT_PERIOD_S, now)
            for channel in self.channels:
                channel.link.send(self._heartbeat(channel.link.mav))
        for channel in self.channels:
            every_step = self.config.lockstep and (
                channel is self._setpoint_channel or (self._setpoint_channel is None and channel.name == "api"))
            for message_id, interval in channel.intervals.items():
                due = channel.next_due.get(message_id, 0.0)
                odometry = message_id == mavlink.MAVLINK_MSG_ID_ODOMETRY
                if odometry and not self._new_estimate:
                    continue   # PX4 sends ODOMETRY only with a new estimate
                if message_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED and self.fidelity.ardupilot \
                        and now < float(self.values["SIM_EKF_READY_S"]):
                    continue   # ArduCopter: no local position before the EKF has one
                odometry_now = every_step and odometry
                if not odometry_now and (interval <= 0.0 or now + 1e-9 < due):
                    continue
                if not odometry_now:
                    channel.next_due[message_id] = due + interval if due + interval > now else now + interval
                snapshot = snapshot or self._snapshot()
                channel.link.send(telemetry.ENCODERS[message_id](channel.link.mav, snapshot))

    def _heartbeat(self, mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
        if self.fidelity.ardupilot:
            return telemetry.copter_heartbeat(mav, self.modes, self.landed)
        return telemetry.heartbeat(mav, self.modes, self.fidelity.no_rc)

    def _statustext(self, severity: int, text: str) -> None:
        self._print(text)
        for channel in self.channels:
            channel.link.send(telemetry.statustext(channel.link.mav, severity, text))

    # ------------------------------------------------------------------ receiving

    async def _receive(self, channel: _Channel) -> None:
        async for rx in channel.link.messages():
            try:
                self._on_message(channel, rx)
            except Exception as exc:  # noqa: BLE001 - no frame may take the vehicle down (the fuzz counts these)
                self._internal_errors += 1
                self._statustext(mavlink.MAV_SEVERITY_ERROR, f"Internal error on {rx.msg.get_type()}: {exc!r}")

    def _on_message(self, channel: _Channel, rx: Received) -> None:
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
            self._ignored += 1   # PX4 >= 1.14 has no handler for it: dropped, silently, as there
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

    def _forward(self, source: _Channel, rx: Received) -> None:
        for channel in self.channels:
            if channel is not source:
                channel.link.send_raw(rx.raw)
                self._forwarded += 1

    # ------------------------------------------------------------------ setpoints

    def _on_setpoint(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        try:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                state = self.core.state
                setpoint: Setpoint = position_setpoint_from_mavlink(
                    msg, SYSTEM_ID, COMPONENT_ID, state.position.tolist(), float(state.euler[2]))
            elif msg.get_type() == "SET_ATTITUDE_TARGET":
                previous = self._offboard_setpoint if isinstance(self._offboard_setpoint, AttitudeSetpoint) else None
                setpoint = attitude_setpoint_from_mavlink(msg, SYSTEM_ID, COMPONENT_ID, previous)
            else:
                setpoint = torque_setpoint_from_mavlink(msg, SYSTEM_ID, COMPONENT_ID)
        except InvalidSetpoint as why:
            self._reject(str(why))
            return
        now = self.core.state.t
        if self.fidelity.ardupilot and isinstance(setpoint, PositionSetpoint) \
                and (self.modes.mode is not Mode.GUIDED or self.landed):
            self._ignored += 1   # ArduCopter: position targets in GUIDED only, and not while landed
            return
        self._accepted += 1
        self._last_target_t = now
        self.modes = mode_rules.on_setpoint(self.modes, now)
        if self.config.lockstep and self._is_stale(msg, now):
            # An answer to an older state (two in flight): advancing on it would make the run
            # depend on timing. The answer to the latest state is on its way — and if it never
            # comes (a lost frame), stale answers alone let the clock fall back to real time.
            self._stale += 1
            return
        self._last_setpoint_wall = time.monotonic()
        if isinstance(setpoint, AttitudeSetpoint) and self._estimator is not None and not setpoint.rates_only:
            # PX4 tracks the attitude it estimates: the vehicle turns by the heading error
            q = estimation.true_attitude(self._estimator, np.asarray([setpoint.q_nwu_flu]))[0]
            setpoint = replace(setpoint, q_nwu_flu=tuple(q.tolist()))
        self._offboard_setpoint = setpoint
        self._setpoint_channel = channel
        if self.config.lockstep:
            self._advance()

    def _is_stale(self, msg: mavlink.MAVLink_message, now: float) -> bool:
        """Whether a setpoint's stamp names a state before the latest one (0: unstamped)."""
        if msg.get_type() in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
            stamp, resolution = msg.time_boot_ms * 1e-3, 1e-3
        else:
            stamp, resolution = msg.time_usec * 1e-6, 1e-6
        return stamp > 0.0 and stamp < now - 0.5 * self.core.control_period - resolution

    def _reject(self, reason: str) -> None:
        self._rejected += 1
        self._last_rejection = reason
        wall = time.monotonic()
        if wall - self._last_reject_text_wall >= _REJECT_TEXT_PERIOD_S:
            self._last_reject_text_wall = wall
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Setpoint rejected ({self._rejected}): {reason}")

    # ------------------------------------------------------------------ commands

    def _ack(self, channel: _Channel, msg: mavlink.MAVLink_message, result: int) -> None:
        channel.link.send(channel.link.mav.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_command(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        result = self._copter_command_result(msg) if self.fidelity.ardupilot else None
        if result is None:
            result = self._command_result(channel, msg)
        # PX4 acks a mode command twice (its MAVLink receiver, then its commander)
        for _ in range(self.fidelity.mode_acks if msg.command == mavlink.MAV_CMD_DO_SET_MODE else 1):
            self._ack(channel, msg, result)
        if msg.command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) \
                and result == mavlink.MAV_RESULT_ACCEPTED:
            self._send_requested(channel, _whole(msg.param1, -1) if msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                                 else mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _outcome(self, new: ModeState, outcome: mode_rules.Outcome, refused: int) -> int:
        if outcome.text:
            self._statustext(mavlink.MAV_SEVERITY_INFO if outcome.accepted else mavlink.MAV_SEVERITY_WARNING,
                             outcome.text)
        if not outcome.accepted:
            return refused
        self._set_modes(new)
        return mavlink.MAV_RESULT_ACCEPTED

    def _request_mode(self, mode: Mode | None) -> int:
        if mode is None:
            return mavlink.MAV_RESULT_DENIED  # a mode the plant does not fly
        new, outcome = mode_rules.request_mode(self.modes, mode, self.core.state.t,
                                               self.fidelity.offboard_needs_stream_disarmed)
        return self._outcome(new, outcome, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)

    def _copter_command_result(self, msg: mavlink.MAVLink_message) -> int | None:
        """ArduCopter's answer where it differs from PX4's (None: the same handling)."""
        command, now = msg.command, self.core.state.t
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            mode, text = ardupilot.copter_mode(_whole(msg.param2, -1))
            if mode is None:
                self._statustext(mavlink.MAV_SEVERITY_WARNING, text)
                return mavlink.MAV_RESULT_FAILED
            return self._request_mode(mode)
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and _whole(msg.param1) == 1 and not self.modes.armed \
                and not ardupilot.arming_ready(now, int(self.values["ARMING_SKIPCHK"]) == -1,
                                               float(self.values["SIM_EKF_READY_S"])):
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, ardupilot.ARM_NOT_READY_TEXT)
            return mavlink.MAV_RESULT_FAILED
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:   # GUIDED, armed, on the ground: climb by param7
            if self.modes.mode is not Mode.GUIDED or not self.modes.armed or not self.landed:
                return mavlink.MAV_RESULT_FAILED
            state = self.core.state
            self._offboard_setpoint = PositionSetpoint(
                (float(state.position[0]), float(state.position[1]), float(state.position[2]) + max(msg.param7, 0.5)),
                float(state.euler[2]))
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and _whole(msg.param1, -1) == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            self._statustext(mavlink.MAV_SEVERITY_INFO, ardupilot.NO_SUCH_STREAM_TEXT.format(mavlink.MAVLINK_MSG_ID_ODOMETRY))
            return mavlink.MAV_RESULT_DENIED
        return None

    def _command_result(self, channel: _Channel, msg: mavlink.MAVLink_message) -> int:
        command = msg.command
        now = self.core.state.t
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            px4 = self.fidelity.name == "px4"
            new, outcome = mode_rules.request_arm(
                self.modes, _whole(msg.param1) == 1, _whole(msg.param2) == mode_rules.FORCE_DISARM_MAGIC,
                self.landed, now, mode_rules.ARM_DENIED_PX4 if px4 else mode_rules.ARM_DENIED_NO_STREAM)
            return self._outcome(new, outcome, self.fidelity.refused_result)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not _whole(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_DENIED
            main, sub = _whole(msg.param2) & 0xFF, _whole(msg.param3) & 0xFF
            return self._request_mode(mode_rules.decode_custom_mode((main << 16) | (sub << 24)))
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.landed:
                return mavlink.MAV_RESULT_DENIED
            return self._request_mode(Mode.AUTO_TAKEOFF)
        if command == mavlink.MAV_CMD_NAV_LAND:
            if not self.modes.armed:
                return mavlink.MAV_RESULT_DENIED
            return self._request_mode(Mode.AUTO_LAND)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(channel, _whole(msg.param1, -1), msg.param2)
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            wanted = _whole(msg.param1, -1)
            known = wanted in telemetry.ENCODERS or wanted in (
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mavlink.MAVLINK_MSG_ID_HEARTBEAT)
            return mavlink.MAV_RESULT_ACCEPTED if known else mavlink.MAV_RESULT_DENIED
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_USER_1 and TORQUE_EXTENSION in self.extensions:
            return self._start_scenario(msg.param1)
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _set_interval(self, channel: _Channel, message_id: int, interval_us: float) -> int:
        if message_id not in telemetry.ENCODERS or not math.isfinite(interval_us):
            return mavlink.MAV_RESULT_DENIED
        if interval_us == 0:   # the default rate: none on ArduCopter
            defaults = {} if self.fidelity.ardupilot else _API_RATES if channel.name == "api" else _GCS_RATES
            channel.intervals[message_id] = 1.0 / defaults[message_id] if message_id in defaults else 0.0
        elif interval_us < 0:
            channel.intervals[message_id] = 0.0  # −1: stop the stream
        else:
            channel.intervals[message_id] = interval_us * 1e-6
        channel.next_due[message_id] = self.core.state.t
        return mavlink.MAV_RESULT_ACCEPTED

    def _send_requested(self, channel: _Channel, message_id: int) -> None:
        mav = channel.link.mav
        if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            capabilities = self.fidelity.capabilities
            if TORQUE_EXTENSION in self.extensions:
                capabilities |= EXTENSION_CAPABILITY
            channel.link.send(telemetry.autopilot_version(mav, self.fidelity.version, capabilities))
        elif message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            channel.link.send(self._heartbeat(mav))
        else:
            channel.link.send(telemetry.ENCODERS[message_id](mav, self._snapshot()))

    def _start_scenario(self, index_value: float) -> int:
        """MAV_CMD_USER_1: scenario time 0 is now; param1 the catalogue index (−1: keep)."""
        names = scenario_names()
        index = _whole(index_value, -2)
        if not -1 <= index < len(names):
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Scenario index {index_value:g} is not in 0..{len(names) - 1}")
            return mavlink.MAV_RESULT_DENIED
        simulator = self.core.simulator
        if index >= 0 and (simulator.scenario is None or simulator.scenario.name != names[index]):
            scenario = load_scenario(names[index])
            if scenario.rig != simulator.rig:
                self._statustext(mavlink.MAV_SEVERITY_WARNING,
                                 f"Scenario {scenario.name} needs the {scenario.rig} rig")
                return mavlink.MAV_RESULT_DENIED
            simulator.scenario = scenario
            self.values["SIM_SCENARIO"] = index
        simulator.start_scenario()
        name = simulator.scenario.name if simulator.scenario is not None else "none"
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"Scenario {name}: time 0")
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:   # no ack, on either autopilot
            self._request_mode(ardupilot.copter_mode(msg.custom_mode)[0] if self.fidelity.ardupilot
                               else mode_rules.decode_custom_mode(msg.custom_mode))

    def _on_timesync(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 == 0:  # a request: answer with our (simulation) clock in ns
            channel.link.send(channel.link.mav.timesync_encode(int(self.core.state.t * 1e9), msg.ts1))

    # ------------------------------------------------------------------ parameters

    def _param_value(self, channel: _Channel, index: int) -> None:
        spec = self.parameters[index]
        value = plant_params.encode_param_value(spec, self.values[spec.name], bytewise=not self.fidelity.ardupilot)
        channel.link.send(channel.link.mav.param_value_encode(
            spec.name.encode(), value, spec.mav_type, len(self.parameters), index))

    def _param_error(self, channel: _Channel, msg: mavlink.MAVLink_message, name: str, index: int, error: int) -> None:
        channel.link.send(channel.link.mav.param_error_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode()[:16], index, error))

    @staticmethod
    def _param_name(raw: bytes | str) -> str:
        return (raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw).rstrip("\x00")

    def _on_param_request_list(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        for index in range(len(self.parameters)):
            self._param_value(channel, index)

    def _on_param_request_read(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        names = [spec.name for spec in self.parameters]
        name = self._param_name(msg.param_id)
        if 0 <= msg.param_index < len(names):
            self._param_value(channel, msg.param_index)
        elif msg.param_index < 0 and name in names:
            self._param_value(channel, names.index(name))
        else:
            self._param_error(channel, msg, name, msg.param_index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def _on_param_set(self, channel: _Channel, msg: mavlink.MAVLink_message) -> None:
        names = [spec.name for spec in self.parameters]
        name = self._param_name(msg.param_id)
        if name not in names:
            self._param_error(channel, msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {name}")
            return
        index = names.index(name)
        spec = self.parameters[index]
        try:
            if spec.applies == "rebuild" and self.modes.armed:
                raise plant_params.ParamError(f"{name} can only be changed while disarmed")
            new_values = plant_params.set_value(self.values, name, msg.param_value)
            if spec.applies == "rebuild":
                self._rebuild(new_values)
        except ValueError as why:  # ParamError, or a vehicle the physics refuses
            error = (mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED if self.modes.armed and spec.applies == "rebuild"
                     else mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            self._param_value(channel, index)
            self._param_error(channel, msg, name, index, error)
            self._statustext(mavlink.MAV_SEVERITY_WARNING, str(why))
            return
        self.values = new_values
        self._apply_live(spec.name)
        self._param_value(channel, index)

    def _rebuild(self, new_values: dict[str, float]) -> None:
        old = self.values
        self.values = new_values
        try:
            self.core = self._build_core()
        except ValueError:
            self.values = old
            raise

    def _apply_live(self, name: str) -> None:
        if name == "SIM_DIST_EN":
            self.core.simulator.disturbances = bool(self.values[name])
        elif name.startswith("MC_"):
            self.core.gains = plant_params.attitude_gains(self.values)

    _HANDLERS: dict[str, Callable[[PlantServer, _Channel, mavlink.MAVLink_message], None]] = {
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_MODE": _on_set_mode,
        "TIMESYNC": _on_timesync,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
    }
