"""The emulated autopilot without its links: the physics, the estimate, the modes and their targets.

Wiring only, like the server around it: the decisions are the pure modules' (`modes`,
`setpoints`, `core`, `params`, `land_detector`, `ardupilot`); this holds their state and feeds
each with the others' output once per control period. What the autopilot says (PX4's and
ArduCopter's STATUSTEXTs) goes to ``say``, which the server broadcasts on every link.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from plant import estimator as estimation
from plant import frames
from plant.autopilot import ardupilot
from plant.autopilot import modes as mode_rules
from plant.autopilot import params as plant_params
from plant.autopilot.attitude_loop import AttitudeLoopGains
from plant.autopilot.config import PlantConfig, initial_values
from plant.autopilot.core import AutopilotCore, Setpoint
from plant.autopilot.fidelity import Fidelity, fidelity_of
from plant.autopilot.land_detector import (
    LandDetectorInputs,
    LandDetectorParams,
    LandDetectorState,
    land_detector_step,
)
from plant.autopilot.modes import LossAction, Mode, ModeState
from plant.autopilot.setpoints import AttitudeSetpoint, PositionSetpoint
from plant.scenario import Scenario, load_scenario, scenario_names
from plant.simulator import PlantState, Simulator

__all__ = ["Say", "Vehicle"]

_TAKEOFF_REACHED_M = 0.1
_RTL_ARRIVED_M = 0.3  # a return this close over its point descends

Say = Callable[[int, str], None]
"""Where the autopilot's words go: (MAV_SEVERITY, text)."""


class Vehicle:
    """The simulated vehicle and the autopilot's state around it, advanced one control period at a time.

    ``offboard_setpoint`` is the latest target from outside (or ArduCopter's takeoff climb),
    ``hold_target`` where the autopilot's own modes fly to (takeoff, land, hold, return).
    """

    def __init__(self, config: PlantConfig, say: Say) -> None:
        self.config = config
        self.say = say
        self._configured_scenario: Scenario | None = (
            load_scenario(config.scenario) if config.scenario is not None else None
        )
        self.values = initial_values(config)
        # The inner loop's gains before the MC_* values: placed at the configured bandwidth for
        # the vehicle the plant starts with, whose attitude P the MC_ROLL_P/MC_PITCH_P read back.
        self._inner_loop_base = (
            AttitudeLoopGains()
            if config.attitude_bandwidth is None
            else AttitudeLoopGains().with_bandwidth(
                config.attitude_bandwidth, plant_params.vehicle_params(self.values).motor_time_constant
            )
        )
        self.values["MC_ROLL_P"], self.values["MC_PITCH_P"] = self._inner_loop_base.attitude_p[:2]
        if config.rig is None and self._configured_scenario is not None:
            self.values["SIM_RIG"] = plant_params.RIGS.index(self._configured_scenario.rig)
        self.fidelity: Fidelity = fidelity_of(config.autopilot, config.fidelity)
        self.parameters = plant_params.ARDUPILOT_PARAMETERS if self.fidelity.ardupilot else plant_params.PARAMETERS
        self.extensions = self.fidelity.extensions(config.extensions)
        self.modes = ModeState(mode=self.fidelity.boot_mode)
        self.core = self._build_core()
        self._estimator_rng = np.random.default_rng(config.estimator_seed)
        self._estimator: estimation.EstimatorState | None = None
        self.estimate: PlantState | None = None  # the latest estimate (None: the truth is reported)
        self._next_estimate = 0.0
        self.new_estimate = True  # whether the last control period ended an estimator cycle
        self._land = LandDetectorState()
        self._home = (0.0, 0.0)  # where the vehicle armed (north, west): AUTO_RTL returns there
        self.offboard_setpoint: Setpoint | None = None
        self.hold_target: PositionSetpoint | None = None
        self._last_target_t = -math.inf  # ArduCopter's GUID_TIMEOUT: when the last target came [sim s]
        self._resting_since: float | None = None  # ArduCopter's land detector: on the ground since
        self._spool_since: float | None = None  # ArduCopter: positive thrust asked, landed, since

    # ------------------------------------------------------------------ the simulated vehicle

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
        return AutopilotCore(
            simulator,
            control_period=1.0 / self.config.rate_hz,
            gains=plant_params.attitude_gains(self.values, self._inner_loop_base),
        )

    @property
    def landed(self) -> bool:
        """On the ground as the autopilot judges it: PX4's land detector, ArduCopter's (at rest for
        a second), or the physics at rest."""
        if self.fidelity.ardupilot:
            return self._resting_for() >= ardupilot.LAND_COMPLETE_S and not ardupilot.spooled(
                self._spool_since, self.core.state.t
            )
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

    # ------------------------------------------------------------------ one control period

    def step(self) -> PlantState:
        """One control period of physics, then the estimate and the modes at the new time."""
        state = self.core.step(self._physics_setpoint())
        self._estimate_now(state)
        self._update_modes(state.t)
        return state

    def _physics_setpoint(self) -> Setpoint | None:
        if not self.modes.armed:
            return None
        if self.fidelity.ardupilot and self.modes.mode in (Mode.GUIDED, Mode.GUIDED_NOGPS):
            return self._guided_setpoint()
        if self.modes.mode.flies_targets:
            return self.offboard_setpoint
        if self.modes.mode is Mode.STABILIZE:
            return None  # the pilot's throttle: without a radio, none
        return self.hold_target

    def _guided_setpoint(self) -> Setpoint:
        """ArduCopter's GUIDED: the target; an attitude's thrust as raw thrust (GUID_OPTIONS bit 3) or a
        climb-rate demand; after GUID_TIMEOUT without a target (or before the first) level, climb rate 0."""
        state, target = self.core.state, self.offboard_setpoint
        if isinstance(target, PositionSetpoint):
            return target  # a position target is held, timeout or not
        expired = state.t - self._last_target_t > float(self.values["GUID_TIMEOUT"])
        if not isinstance(target, AttitudeSetpoint) or expired:
            level = tuple(frames.euler_to_quat([0.0, 0.0, float(state.euler[2])]).tolist())
            target, climb = AttitudeSetpoint(level, 0.0), 0.0
        elif int(self.values["GUID_OPTIONS"]) & ardupilot.RAW_THRUST_OPTION:
            return self._spooling_up(target)
        else:
            climb = ardupilot.climb_rate_demand(
                target.thrust_norm, float(self.values["WP_SPD_UP"]), float(self.values["WP_SPD_DN"])
            )
        w, x, y, _ = state.quaternion
        thrust = ardupilot.climb_rate_thrust(
            climb, float(state.velocity[2]), 1.0 - 2.0 * (x * x + y * y), float(self.values["MOT_THST_HOVER"])
        )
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

    def _estimate_now(self, state: PlantState) -> None:
        """The estimator's cycle, if one is due (every period without PX4's timing), and the land detector."""
        self.new_estimate = not self.fidelity.estimator_timing or state.t + 1e-9 >= self._next_estimate
        if not self.new_estimate:
            return
        params = self.estimator_params
        self._next_estimate = max(self._next_estimate + params.output_period_s, state.t + 0.5 * params.output_period_s)
        if self.config.estimator_kind == "model":
            if self._estimator is None:
                self._estimator = estimation.estimator_start(params, 1, self._estimator_rng)
            truth = np.concatenate([state.position, state.velocity, state.quaternion, state.body_rates])[None, :]
            self._estimator, rows = estimation.estimator_step(params, self._estimator, truth, self._estimator_rng)
            row = rows[0]
            self.estimate = PlantState(
                state.t, row[0:3], row[3:6], row[6:10], row[10:13], state.rotor_speeds, state.landed
            )
        estimate = self.estimate or state
        if self.fidelity.ardupilot:
            self._resting_since = (
                (self._resting_since if self._resting_since is not None else state.t) if state.landed else None
            )
            if not state.landed or not self.modes.armed:
                self._spool_since = None  # lifted off (or disarmed): the next landing is a landing
        if self.fidelity.land_detector:
            thrust = self.core.status.thrust_norm if self.modes.armed else 0.0
            velocity_ned = tuple(frames.nwu_to_ned(estimate.velocity).tolist())
            rates = tuple(estimate.body_rates.tolist())  # FLU: only the roll/pitch norm counts
            self._land = land_detector_step(
                self._land,
                LandDetectorInputs(state.t, self.modes.armed, thrust, velocity_ned, rates),
                LandDetectorParams(hover_thrust=self.core.hover_thrust_norm),
            )

    # ------------------------------------------------------------------ setpoints from outside

    def takes(self, setpoint: Setpoint) -> bool:
        """Whether the dialect flies this kind of target now (ArduCopter: position targets in GUIDED
        only, and not while landed)."""
        return not (
            self.fidelity.ardupilot
            and isinstance(setpoint, PositionSetpoint)
            and (self.modes.mode is not Mode.GUIDED or self.landed)
        )

    def heard_target(self) -> None:
        """A valid target came: the stream the modes watch, and ArduCopter's GUID_TIMEOUT, are fed."""
        now = self.core.state.t
        self._last_target_t = now
        self.modes = mode_rules.on_setpoint(self.modes, now)

    def fly(self, setpoint: Setpoint) -> None:
        """Make ``setpoint`` the target offboard modes fly."""
        if isinstance(setpoint, AttitudeSetpoint) and self._estimator is not None and not setpoint.rates_only:
            # PX4 tracks the attitude it estimates: the vehicle turns by the heading error
            q = estimation.true_attitude(self._estimator, np.asarray([setpoint.q_nwu_flu]))[0]
            setpoint = replace(setpoint, q_nwu_flu=tuple(q.tolist()))
        self.offboard_setpoint = setpoint

    def take_off_to(self, climb_m: float) -> None:
        """ArduCopter's NAV_TAKEOFF in GUIDED: a position target ``climb_m`` above where it stands."""
        state = self.core.state
        self.offboard_setpoint = PositionSetpoint(
            (float(state.position[0]), float(state.position[1]), float(state.position[2]) + climb_m),
            float(state.euler[2]),
        )

    # ------------------------------------------------------------------ modes

    def apply(self, new: ModeState, outcome: mode_rules.Outcome) -> bool:
        """A mode rule's answer: its words said, its new state taken when accepted; whether accepted."""
        if outcome.text:
            self.say(mavlink.MAV_SEVERITY_INFO if outcome.accepted else mavlink.MAV_SEVERITY_WARNING, outcome.text)
        if outcome.accepted:
            self._set_modes(new)
        return outcome.accepted

    def _enter_mode(self, mode: Mode) -> None:
        """Where the autopilot's own modes fly to, fixed when the mode is entered."""
        state = self.core.state
        yaw = float(state.euler[2])
        x, y, z = (float(v) for v in state.position)
        if mode is Mode.AUTO_TAKEOFF:
            self.hold_target = PositionSetpoint((x, y, z + float(self.values["MIS_TAKEOFF_ALT"])), yaw)
        elif mode is Mode.AUTO_LAND:
            self.hold_target = PositionSetpoint((x, y, z), yaw, -self._land_speed)
        elif mode in (Mode.POSCTL, Mode.AUTO_LOITER):
            self.hold_target = PositionSetpoint((x, y, z), yaw)
        elif mode is Mode.AUTO_RTL:  # back over the arming point at the current height, then down
            self.hold_target = PositionSetpoint((self._home[0], self._home[1], z), yaw)

    @property
    def _land_speed(self) -> float:
        return float(self.values["LAND_SPD_MS" if self.fidelity.ardupilot else "MPC_LAND_SPEED"])

    def _set_modes(self, new: ModeState) -> None:
        old = self.modes
        self.modes = new
        if new.armed != old.armed:
            self.core.set_armed(new.armed)
            if new.armed:
                self._home = (float(self.core.state.position[0]), float(self.core.state.position[1]))
        if new.mode is not old.mode or (new.armed and not old.armed):
            self._enter_mode(new.mode)
        if new.mode is not old.mode and self.fidelity.ardupilot and new.mode.flies_targets:
            self.offboard_setpoint = None  # GUIDED starts afresh: level, climb rate 0 until a target

    def _update_modes(self, now: float) -> None:
        if self.fidelity.ardupilot:
            # ArduCopter has no offboard-loss mode change (GUID_TIMEOUT levels instead); its LAND
            # (an RTL's too) disarms a while after touchdown and stays in its mode
            if (
                self.modes.armed
                and self.modes.mode in (Mode.AUTO_LAND, Mode.AUTO_RTL)
                and self._resting_for() >= ardupilot.LAND_DISARM_S
            ):
                self._set_modes(replace(self.modes, armed=False, failsafe=False))
                self.say(mavlink.MAV_SEVERITY_INFO, "Disarming motors")
        else:
            loss_action = LossAction(int(self.values["COM_OBL_RC_ACT"]))
            if self.fidelity.no_rc and loss_action is LossAction.POSITION:
                loss_action = LossAction.RTL  # position mode needs sticks: PX4 returns instead
            new, text = mode_rules.on_tick(
                self.modes,
                now,
                float(self.values["COM_OF_LOSS_T"]),
                loss_action,
                disarmed_too=self.fidelity.offboard_needs_stream_disarmed,
            )
            self._set_modes(new)
            if text:
                self.say(mavlink.MAV_SEVERITY_CRITICAL, text)
        state = self.core.state
        if self.landed and not self.fidelity.ardupilot:
            new, text = mode_rules.on_landed(self.modes)
            self._set_modes(new)
            if text:
                self.say(mavlink.MAV_SEVERITY_INFO, text)
        target = self.hold_target
        if (
            self.modes.mode is Mode.AUTO_RTL
            and target is not None
            and target.vertical_speed is None
            and math.hypot(state.position[0] - target.position_nwu[0], state.position[1] - target.position_nwu[1])
            < _RTL_ARRIVED_M
        ):
            self.hold_target = PositionSetpoint(target.position_nwu, target.yaw, -self._land_speed)
        if (
            self.modes.mode is Mode.AUTO_TAKEOFF
            and self.hold_target is not None
            and state.position[2] >= self.hold_target.position_nwu[2] - _TAKEOFF_REACHED_M
        ):
            target = self.hold_target
            new, text = mode_rules.on_takeoff_height(self.modes)
            self._set_modes(new)
            self.hold_target = target  # hold the takeoff height, not where it was reached
            self.say(mavlink.MAV_SEVERITY_INFO, text)

    # ------------------------------------------------------------------ parameters and scenario

    def set_parameter(self, name: str, value: float) -> None:
        """Set one parameter, rebuilding the vehicle for a ``rebuild`` one (disarmed only).

        Raises
        ------
        ValueError
            `plant_params.ParamError` for a value refused, or the physics' refusal of a vehicle.
        """
        spec = plant_params.spec_by_name(name)
        if spec.applies == "rebuild" and self.modes.armed:
            raise plant_params.ParamError(f"{name} can only be changed while disarmed")
        new_values = plant_params.set_value(self.values, name, value)
        if spec.applies == "rebuild":
            old = self.values
            self.values = new_values
            try:
                self.core = self._build_core()
            except ValueError:
                self.values = old
                raise
        self.values = new_values
        if name == "SIM_DIST_EN":
            self.core.simulator.disturbances = bool(self.values[name])
        elif name.startswith("MC_"):
            self.core.gains = plant_params.attitude_gains(self.values, self._inner_loop_base)

    def start_scenario(self, index: int) -> bool:
        """Scenario time 0 is now, for catalogue entry ``index`` (−1: the current one); whether started."""
        simulator = self.core.simulator
        name = scenario_names()[index] if index >= 0 else None
        if name is not None and (simulator.scenario is None or simulator.scenario.name != name):
            scenario = load_scenario(name)
            if scenario.rig != simulator.rig:
                self.say(mavlink.MAV_SEVERITY_WARNING, f"Scenario {scenario.name} needs the {scenario.rig} rig")
                return False
            simulator.scenario = scenario
            self.values["SIM_SCENARIO"] = index
        simulator.start_scenario()
        started = simulator.scenario.name if simulator.scenario is not None else "none"
        self.say(mavlink.MAV_SEVERITY_INFO, f"Scenario {started}: time 0")
        return True
