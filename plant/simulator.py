"""The simulated vehicle: physics state, the scenario's world, the clock and the motor limits.

The physics is the pure function `plant.dynamics.step` ((state, landed) in, (state, landed)
out, under a held command and a conditions row); `world_conditions` turns a scenario into those
rows for any scenario times. `Simulator` is the thin holder around the two: it keeps the state,
the time as a step count, the arming state, when scenario time 0 was, and the counters. Given
the same initial state, scenario start and command sequence it reproduces a run exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from numba import njit

from plant.dynamics import MODELS, NEWTON_EULER, THESIS, condition_table, step_kernel
from plant.frames import euler_to_quat, quat_to_euler
from plant.mixer import mix_into
from plant.params import VehicleParams
from plant.scenario import RIGS, InitialState, Scenario

__all__ = ["PlantInputError", "PlantState", "SaturationCounts", "Simulator", "world_conditions"]

_ROWS_PER_BLOCK = 1000   # scenario world evaluated vectorised, one block of steps at a time


class PlantInputError(ValueError):
    """A command or setting the simulated vehicle cannot take."""


@dataclass(frozen=True)
class PlantState:
    """The vehicle's true state at time t [s] (simulation time since reset).

    World frame NWU, body frame FLU; quaternion Hamilton (w, x, y, z) body→world.
    """

    t: float
    position: np.ndarray       # [m], W
    velocity: np.ndarray       # [m/s], W
    quaternion: np.ndarray     # body→world
    body_rates: np.ndarray     # [rad/s], B
    rotor_speeds: np.ndarray   # Ω_1..Ω_4 [rad/s]
    landed: bool               # resting on the ground (z = 0, thrust below weight)

    @property
    def euler(self) -> np.ndarray:
        """ZYX Euler angles (φ, θ, ψ) [rad]."""
        return quat_to_euler(self.quaternion)


@dataclass(frozen=True)
class SaturationCounts:
    """How often the rotors could not give what was asked, since the last reset."""

    steps: int              # physics steps taken
    saturated_steps: int    # steps whose command was clipped to [Ω_min, Ω_max] (or mixed so)
    last_saturated: bool    # whether the latest step's command was


def world_conditions(
    params: VehicleParams, scenario: Scenario | None, scenario_times: ArrayLike
) -> list[list[float]]:
    """Conditions rows (`plant.dynamics.CONDITION_FIELDS`) at the given scenario times.

    Before scenario time 0 nothing of the scenario applies (the Scenario's own rule).
    """
    return _world_table(params, scenario, scenario_times).tolist()


def _world_table(params: VehicleParams, scenario: Scenario | None,
                 scenario_times: ArrayLike) -> np.ndarray:
    times = np.atleast_1d(np.asarray(scenario_times, dtype=float))
    if scenario is None:
        return condition_table(params, mass_factor=np.ones_like(times))
    accel = scenario.accelerations(times)
    force, torque = scenario.wind(times)
    factors = scenario.multipliers(times)
    return condition_table(
        params,
        mass_factor=factors.mass,
        inertia_factor=factors.inertia,
        efficiency_factor=factors.rotor_efficiency,
        linear_accel=accel[:, :3],
        angular_accel=accel[:, 3:],
        force_world=force,
        torque_body=torque,
    )


class Simulator:
    """The vehicle: `step` / `advance` it under rotor-speed commands (held over each step).

    `model` is "newton-euler" (default) or "thesis"; `rig` is "free" or "gimbal" (position and
    velocity held, attitude free), by default the scenario's rig. `disturbances=False` flies the
    nominal vehicle in a calm world: the scenario's disturbances, winds and parameter changes
    are then all ignored. The vehicle starts disarmed (rotors commanded to 0) in the scenario's
    initial state, or at rest on the ground at the origin without a scenario.
    """

    def __init__(
        self,
        params: VehicleParams = VehicleParams(),
        scenario: Scenario | None = None,
        model: str = "newton-euler",
        rig: str | None = None,
        dt: float = 1e-3,
        disturbances: bool = True,
    ) -> None:
        if model not in MODELS:
            raise PlantInputError(f"model must be one of {', '.join(MODELS)}, not {model!r}")
        rig = rig if rig is not None else (scenario.rig if scenario is not None else "free")
        if rig not in RIGS:
            raise PlantInputError(f"rig must be one of {', '.join(RIGS)}, not {rig!r}")
        if not (math.isfinite(dt) and 0.0 < dt <= 0.01):
            raise PlantInputError(f"physics step dt must be in (0, 0.01] s, got {dt}")
        if model == "newton-euler" and dt > params.motor_time_constant:
            raise PlantInputError(
                f"physics step dt={dt} s must not exceed the motor time constant "
                f"{params.motor_time_constant} s")
        self._params = params
        self._scenario = scenario
        self._model_name = model
        self._rig = rig
        self._dt = float(dt)
        self._disturbances = bool(disturbances)
        self.armed = False   # disarmed, the rotors are commanded to 0
        self._model = MODELS[model]
        self._gimbal = rig == "gimbal"
        self._kind = NEWTON_EULER if model == "newton-euler" else THESIS
        self._nominal_rows = condition_table(params)
        self._nominal = self._nominal_rows[0]
        self._mixer = (params.thrust_coefficient, params.torque_coefficient, params.rotor_speed_max)
        self.reset()

    @property
    def params(self) -> VehicleParams:
        """The nominal parameters (what the autopilot's mixer assumes)."""
        return self._params

    @property
    def scenario(self) -> Scenario | None:
        return self._scenario

    @scenario.setter
    def scenario(self, scenario: Scenario | None) -> None:
        """Another world for this vehicle from the next `start_scenario` (the rig stays)."""
        self._scenario = scenario
        self._scenario_start = None
        self._rows = _NO_ROWS

    @property
    def model(self) -> str:
        return self._model_name

    @property
    def rig(self) -> str:
        return self._rig

    @property
    def dt(self) -> float:
        """Physics step [s]."""
        return self._dt

    @property
    def disturbances(self) -> bool:
        """Whether the scenario's world (disturbances, winds, parameter changes) applies."""
        return self._disturbances

    @disturbances.setter
    def disturbances(self, enabled: bool) -> None:
        self._disturbances = bool(enabled)

    # --- state ----------------------------------------------------------------------------

    def reset(
        self,
        initial: InitialState | PlantState | None = None,
        on_ground: bool = False,
        rotor_speeds: ArrayLike | None = None,
    ) -> PlantState:
        """Put the vehicle in `initial` (default: the scenario's, else the origin) at t = 0.

        With `on_ground` (or a free-flying start at z ≤ 0) it rests on the ground below that
        point, level with its yaw. Rotor speeds default to the hover speed in the air or on the
        rig and to 0 on the ground. Scenario time and the counters start again.
        """
        if initial is None:
            initial = self._scenario.initial if self._scenario is not None else InitialState()
        if isinstance(initial, PlantState):
            position, velocity = initial.position, initial.velocity
            quaternion, body_rates = initial.quaternion, initial.body_rates
            speeds = initial.rotor_speeds if rotor_speeds is None else rotor_speeds
        else:
            position, velocity = initial.position, initial.velocity
            quaternion, body_rates = euler_to_quat(initial.euler), initial.body_rates
            speeds = rotor_speeds
        vectors = [np.asarray(v, dtype=float) for v in (position, velocity, quaternion, body_rates)]
        if not all(np.all(np.isfinite(v)) for v in vectors):
            raise PlantInputError("initial state must be finite")
        grounded = not self._gimbal and (on_ground or float(vectors[0][2]) <= 0.0)
        if speeds is None:
            speeds = np.zeros(4) if grounded else np.full(4, self._params.hover_rotor_speed)
        speeds = np.asarray(speeds, dtype=float)
        if speeds.shape != (4,) or not np.all(np.isfinite(speeds)):
            raise PlantInputError(f"rotor speeds must be 4 finite numbers, got {speeds!r}")
        try:
            self._x = np.array(self._model.pack(*vectors,
                                                np.clip(speeds, 0.0, self._params.rotor_speed_max)))
        except ValueError as exc:
            raise PlantInputError(f"initial state: {exc}") from None
        self._landed = False
        if grounded:
            self._x[2] = 0.0
            self._x[3:6] = [0.0, 0.0, 0.0]
            self._model.level(self._x)
            self._landed = True
        self._step_index = 0
        self._clock = 0.0   # the time the vehicle has been asked to reach [s]
        self._scenario_start: float | None = None
        self._next = np.empty_like(self._x)   # the step writes here, then the two swap
        self._rows = _NO_ROWS
        self._rows_from = 0
        self._saturated_steps = 0
        self._last_saturated = False
        self._state: PlantState | None = None
        return self.state

    @property
    def state(self) -> PlantState:
        """The current true state."""
        if self._state is None:
            position, velocity, quaternion, body_rates, rotors = self._model.unpack(self._x)
            self._state = PlantState(self.t, position, velocity, quaternion, body_rates, rotors,
                                     self._landed)
        return self._state

    @property
    def t(self) -> float:
        """Simulation time since reset [s]."""
        return self._step_index * self._dt

    @property
    def landed(self) -> bool:
        return self._landed

    # --- scenario world -------------------------------------------------------------------

    def start_scenario(self, t0: float | None = None) -> None:
        """Scenario time 0 is simulation time `t0` (default: now); before it nothing applies."""
        start = self.t if t0 is None else float(t0)
        if not math.isfinite(start):
            raise PlantInputError(f"scenario start must be a finite time, got {t0}")
        self._scenario_start = start
        self._rows = _NO_ROWS

    @property
    def scenario_time(self) -> float | None:
        """Time since scenario time 0 [s], or None before `start_scenario`."""
        return None if self._scenario_start is None else self.t - self._scenario_start

    @property
    def true_params(self) -> VehicleParams:
        """The parameters in force now: the nominal ones with the active changes applied."""
        t = self.scenario_time
        if self._scenario is None or t is None or t < 0.0 or not self._disturbances:
            return self._params
        factors = self._scenario.multipliers(t)
        ixx, iyy, izz = factors.inertia
        return self._params.scaled(mass=float(factors.mass), ixx=ixx, iyy=iyy, izz=izz,
                                   rotor_efficiency=factors.rotor_efficiency)

    def _conditions(self) -> np.ndarray:
        if self._scenario_start is None or self._scenario is None or not self._disturbances:
            return self._nominal
        index = self._step_index - self._rows_from
        if not 0 <= index < len(self._rows):
            self._rows_from = self._step_index
            steps = self._step_index + np.arange(_ROWS_PER_BLOCK)
            # held over a step, the world is sampled at the step's midpoint
            times = (steps + 0.5) * self._dt - self._scenario_start
            self._rows = _world_table(self._params, self._scenario, times)
            index = 0
        return self._rows[index]

    # --- rotors and stepping --------------------------------------------------------------

    @property
    def rotor_speed_limits(self) -> tuple[float, float]:
        """(Ω_min, Ω_max) [rad/s]: idle while armed; disarmed the rotors are stopped."""
        if not self.armed:
            return 0.0, 0.0
        return self._params.idle_rotor_speed, self._params.rotor_speed_max

    @property
    def saturation(self) -> SaturationCounts:
        return SaturationCounts(self._step_index, self._saturated_steps, self._last_saturated)

    def step(self, rotor_speed_cmd: ArrayLike) -> None:
        """One physics step of `dt` with the rotor speeds commanded held (zero-order hold).

        The command is clipped to `rotor_speed_limits`, which counts as saturation; while
        disarmed the rotors are commanded to 0 whatever is asked. Read `state` afterwards
        (built on demand: the step itself stays cheap for the 1 kHz inner loop).
        """
        command = _four_finite(rotor_speed_cmd, "rotor speed command")
        self._clock += self._dt
        self._step_clipped(command)

    def step_forces(self, u4: ArrayLike) -> None:
        """One physics step commanding U4 = [U_z, U_φ, U_θ, U_ψ] through the nominal mixer.

        The mixer knows only the nominal parameters (not a rotor's lost efficiency); what it
        cannot give within `rotor_speed_limits` counts as saturation.
        """
        uz, uphi, utheta, upsi = _four_finite(u4, "U4")
        self._clock += self._dt
        if not self.armed:
            self._step_clipped([0.0] * 4)
            return
        kf, km, high = self._mixer
        landed, saturated = _mixed_step(
            self._kind, self._x, self._landed, uz, uphi, utheta, upsi, kf, km, high,
            self._params.idle_rotor_speed, self._conditions(), self._dt, self._gimbal, self._next)
        self._stepped(landed, saturated)

    def advance(self, rotor_speed_cmd: ArrayLike, duration: float) -> PlantState:
        """Step with one held command for `duration`, to the nearest whole physics step.

        The requested time is kept exactly and the steps are rounded on it, so repeated calls
        with a control period that is not a multiple of dt (e.g. 300 Hz) do not drift.
        """
        if not (math.isfinite(duration) and duration >= 0.0):
            raise PlantInputError(f"duration must be a finite time ≥ 0, got {duration}")
        command = _four_finite(rotor_speed_cmd, "rotor speed command")
        self._clock += duration
        target = round(self._clock / self._dt)
        while self._step_index < target:
            self._step_clipped(command)
        return self.state

    def _step_clipped(self, command: list[float]) -> None:
        low, high = self.rotor_speed_limits
        c1, c2, c3, c4 = command
        landed, clipped = _clipped_step(self._kind, self._x, self._landed, c1, c2, c3, c4, low,
                                        high, self._conditions(), self._dt, self._gimbal,
                                        self._next)
        self._stepped(landed, self.armed and clipped)

    def _physics_block(self, steps: int) -> tuple[np.ndarray, int]:
        """(conditions rows, n) for the next n ≤ `steps` physics steps: one row per step, n
        smaller at the end of a block of the scenario's world; one row for all `steps` while
        the world is held nominal.

        For `plant.autopilot.core`, whose fused control period steps `_x` in place with
        `plant.dynamics.step_kernel` and reports back through `_advanced`.
        """
        if self._scenario_start is None or self._scenario is None or not self._disturbances:
            return self._nominal_rows, steps
        index = self._step_index - self._rows_from
        if not 0 <= index < len(self._rows):
            self._conditions()   # starts the block at this step
            index = 0
        rows = self._rows[index:index + steps]
        return rows, len(rows)

    def _advanced(self, steps: int, landed: bool, saturated_steps: int,
                  last_saturated: bool) -> None:
        """`steps` physics steps were taken in `_x` (see `_physics_block`)."""
        for _ in range(steps):
            self._clock += self._dt   # summed step by step, as `step_forces` does
        self._landed = landed
        self._step_index += steps
        self._saturated_steps += saturated_steps
        if steps:
            self._last_saturated = last_saturated
        self._state = None

    def _stepped(self, landed: bool, saturated: bool) -> None:
        self._x, self._next = self._next, self._x
        self._landed = landed
        self._step_index += 1
        self._saturated_steps += saturated
        self._last_saturated = saturated
        self._state = None


_NO_ROWS = np.empty((0, 0))


@njit(cache=True)
def _clipped_step(kind: int, x: np.ndarray, landed: bool, c1: float, c2: float, c3: float,
                  c4: float, low: float, high: float, c: np.ndarray, dt: float, gimbal: bool,
                  new: np.ndarray) -> tuple[bool, bool]:
    """One physics step into `new` under the command clipped to [low, high]: (landed, clipped)."""
    command = np.empty(4)
    command[0], command[1], command[2], command[3] = c1, c2, c3, c4
    clipped = False
    for i in range(4):
        value = low if low > command[i] else command[i]   # Python's max/min
        value = high if high < value else value
        clipped = clipped or value != command[i]
        command[i] = value
    return step_kernel(kind, x, landed, command, c, dt, gimbal, new), clipped


@njit(cache=True)
def _mixed_step(kind: int, x: np.ndarray, landed: bool, uz: float, uphi: float, utheta: float,
                upsi: float, kf: float, km: float, high: float, low: float, c: np.ndarray,
                dt: float, gimbal: bool, new: np.ndarray) -> tuple[bool, bool]:
    """One physics step into `new` under U4 through the nominal mixer: (landed, saturated)."""
    omega = np.empty(4)
    saturated = mix_into(uz, uphi, utheta, upsi, kf, km, high, low, omega)
    return step_kernel(kind, x, landed, omega, c, dt, gimbal, new), saturated


def _four_finite(values: ArrayLike, what: str) -> list[float]:
    # map() rather than comprehensions: this runs every 1 ms physics step
    try:
        numbers = list(map(float, values.tolist() if isinstance(values, np.ndarray)
                           else values))  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise PlantInputError(f"{what} must be 4 numbers, got {values!r}") from None
    if len(numbers) != 4:
        raise PlantInputError(f"{what} needs 4 values, got {len(numbers)}")
    if not all(map(math.isfinite, numbers)):
        raise PlantInputError(f"{what} must be finite, got {numbers}")
    return numbers

