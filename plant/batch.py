"""A batch of simulated vehicles stepped together, each with its own parameters and world.

One `BatchPlant` holds R runs of the same scenario at the same clock: per run its own
`VehicleParams` (mass, inertia, arm, thrust and drag coefficients, motor time constant...), its
own world (the scenario plus the run's parameter changes — a rotor's loss of effectiveness is
one — and winds), Dryden turbulence (`plant.batch_wind`), a stuck rotor, and an initial state.
Each control period every active run flies the emulated autopilot's fused inner loop
(`plant.autopilot.core._inner_loop`: rate loop, mixer, `plant.dynamics.step_kernel`) —
the very kernel `AutopilotCore` runs, called once per run from one compiled loop, so a run of
the batch is the same flight as `fcservice sim` with its parameters. Its conditions rows are
`plant.dynamics.condition_table`'s, built for the whole batch by one compiled kernel
(`_fill_conditions`, the same arithmetic in the same order): the scenario's time series
(disturbances, winds) are evaluated once per distinct scenario world, not once per run.

A run that cannot go on (non-finite U4 or state) is reported, restored to its last finite
state and frozen; the others continue. Control-loop latency: per run and period, the first
`delay` physics steps still fly the previous setpoint.

A stuck rotor i (from time t, at the speed it had then) is modelled as rotor i dead
(efficiency 0) plus the thrust and moments of a rotor at that speed, added as an external force
and torque; the force follows the body's z axis, taken at the start of each control period
(zero-order hold), and the stuck rotor's gyroscopic term is left out.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from plant.autopilot.attitude_loop import AttitudeLoopGains, gain_vector
from plant.autopilot.core import _ATTITUDE, _TORQUE, _inner_loop, inner_loop_workspace
from plant.batch_wind import DrydenGusts, DrydenSpec
from plant.dynamics import CONDITION_FIELDS, NEWTON_EULER
from plant.params import VehicleParams
from plant.scenario import InitialState, ParameterChange, Scenario
from plant.simulator import PlantInputError, Simulator

__all__ = ["ATTITUDE_MODE", "BatchPlant", "RunWorld", "StuckRotor", "TORQUE_MODE", "loss_of_effectiveness"]

TORQUE_MODE, ATTITUDE_MODE = _TORQUE, _ATTITUDE   # what a setpoint row means (`BatchPlant.step`)
COMMAND_WIDTH = 11   # torque (3) | attitude (4) | rate feed-forward (3) | thrust_norm
_BLOCK = 1000        # physics steps of world rows built at once (fewer for a large batch)
_BLOCK_ROWS = 250_000   # ... so that a block holds at most this many rows (≈ 46 MB)
_KF, _KM = CONDITION_FIELDS.index("kf1"), CONDITION_FIELDS.index("km1")
_ARM, _INV_MASS = CONDITION_FIELDS.index("arm"), CONDITION_FIELDS.index("inv_mass")
_AX, _TX = CONDITION_FIELDS.index("ax"), CONDITION_FIELDS.index("tx")
#: What a parameter change multiplies, as `_fill_conditions` codes it: mass, ixx..izz, rotor 1..4.
_CHANGE_CODES = {"mass": 0, "ixx": 1, "iyy": 2, "izz": 3}
#: A run's vehicle as `_fill_conditions` reads it (one row per run).
_VEHICLE_COLUMNS = ("thrust_coefficient", "torque_coefficient", "arm_length", "rotor_inertia", "ixx", "iyy",
                    "izz", "mass", "gravity", "drag_coefficient")


@dataclass(frozen=True)
class StuckRotor:
    """Rotor `rotor` (1..4) keeps the speed it has at scenario time `t_from` [s]."""

    rotor: int
    t_from: float


@dataclass(frozen=True)
class RunWorld:
    """What one run of a batch flies in: its vehicle, its scenario (with its own changes and
    winds), turbulence, a stuck rotor, and its initial state (None: the scenario's)."""

    params: VehicleParams
    scenario: Scenario
    gusts: DrydenSpec | None = None
    stuck: StuckRotor | None = None
    initial: InitialState | None = None


def loss_of_effectiveness(scenario: Scenario, rotor: int, loss: float, t_from: float) -> Scenario:
    """`scenario` with rotor `rotor` (1..4) giving (1 − loss) of its thrust from `t_from` [s]."""
    change = ParameterChange(what="rotor_efficiency", factor=1.0 - loss, t_from=t_from, rotor=rotor)
    return dataclasses.replace(scenario, changes=(*scenario.changes, change))


def _constants(params: VehicleParams, dt: float) -> list[float]:
    """`AutopilotCore._constants` of a vehicle (what its inner loop assumes)."""
    return [dt, params.thrust_coefficient, params.torque_coefficient, params.rotor_speed_max,
            params.idle_rotor_speed, params.thrust_max, params.arm_length, *params.inertia.tolist()]


def _vehicle_row(params: VehicleParams) -> list[float]:
    return [*(getattr(params, name) for name in _VEHICLE_COLUMNS), *params.rotor_efficiency,
            1.0 / params.motor_time_constant]


def _change_rows(changes: tuple[ParameterChange, ...]) -> list[list[float]]:
    """A scenario's changes as (code, factor, t_from, t_to) rows, rotor i coded 3 + i."""
    return [[float(_CHANGE_CODES[c.what] if c.what != "rotor_efficiency" else 3 + (c.rotor or 1)),
             c.factor, c.t_from, c.t_to] for c in changes]


@njit(cache=True)
def _fill_conditions(out: np.ndarray, vehicle: np.ndarray, changes: np.ndarray, change_counts: np.ndarray,
                     times: np.ndarray, world: np.ndarray, accel: np.ndarray, force: np.ndarray,
                     torque: np.ndarray) -> None:
    """`condition_table` rows (R, n, fields) of each run at `times` (n,): its vehicle row
    (`_vehicle_row`), its changes (`_change_rows`, the first `change_counts[r]`), and the
    disturbances (n, 6), wind force (n, 3) and torque (n, 3) of its world `world[r]`."""
    factor = np.empty(8)   # mass, inertia (3), rotor efficiency (4)
    for r in range(out.shape[0]):
        v = vehicle[r]
        g = world[r]
        for k in range(times.shape[0]):
            t = times[k]
            for i in range(8):
                factor[i] = 1.0
            for j in range(change_counts[r]):
                code = int(changes[r, j, 0])
                active = t >= 0.0 and t >= changes[r, j, 2] and t < changes[r, j, 3]
                factor[code] = factor[code] * (changes[r, j, 1] if active else 1.0)
            row = out[r, k]
            mass = v[7] * factor[0]
            for i in range(4):
                efficiency = v[10 + i] * factor[4 + i]
                row[i] = v[0] * efficiency
                row[4 + i] = v[1] * efficiency
            row[8], row[9] = v[2], v[3]
            for i in range(3):
                row[10 + i] = v[4 + i] * factor[1 + i]
            row[13] = 1.0 / mass
            row[14] = v[8]
            row[15] = v[9] / mass
            row[16] = v[14]
            for i in range(3):
                row[17 + i] = accel[g, k, i] + force[g, k, i] / mass
                row[20 + i] = row[10 + i] * accel[g, k, 3 + i] + torque[g, k, i]


@njit(cache=True)
def _add_gusts(rows: np.ndarray, velocity: np.ndarray, drag: np.ndarray) -> None:
    """The gusts' force per unit mass into the rows' external acceleration (`gust_force` / m)."""
    for r in range(rows.shape[0]):
        for k in range(rows.shape[1]):
            for i in range(3):
                rows[r, k, _AX + i] += velocity[r, k, i] * drag[r] * rows[r, k, _INV_MASS]


@njit(cache=True)
def _fly(x: np.ndarray, landed: np.ndarray, rows: np.ndarray, first: int, steps: int, done: int,
         late: np.ndarray, constants: np.ndarray, mode: int, previous: np.ndarray, command: np.ndarray,
         gains: np.ndarray, memory: np.ndarray, status: np.ndarray, active: np.ndarray,
         finite: np.ndarray, saturated: np.ndarray, work: np.ndarray) -> None:
    """`steps` inner-loop steps of each active, finite run from row `first` of its rows, `done`
    steps into the control period: those still within its latency `late[r]` under its `previous`
    setpoint row, the rest under `command`. A non-finite U4 clears `finite[r]` and stops the run.
    One workspace `work` (`inner_loop_workspace`) serves every run: nothing is allocated."""
    for r in range(x.shape[0]):
        if not (active[r] and finite[r]):
            continue
        old = min(max(late[r] - done, 0), steps)
        for part in range(2):   # the previous setpoint's steps, then the new one's
            count = old if part == 0 else steps - old
            if count == 0:
                continue
            start = first if part == 0 else first + old
            setpoint = previous[r] if part == 0 else command[r]
            done_landed, _, steps_saturated, _, ok = _inner_loop(
                NEWTON_EULER, x[r], landed[r], False, True, rows[r, start:start + count], count,
                constants[r], mode, setpoint, gains, memory[r], status[r], work)
            landed[r] = done_landed
            saturated[r] += steps_saturated
            if not ok:
                finite[r] = False
                break


class BatchPlant:
    """R vehicles under the emulated autopilot, one control period per `step`.

    Free-flight rig, Newton–Euler model. Like `fcservice sim`, each run starts armed in its
    initial state with its rotors at its hover speed and scenario time 0 at t = 0.
    """

    def __init__(self, runs: list[RunWorld], control_period: float, dt: float = 1e-3,
                 generators: list[np.random.Generator] | None = None,
                 gains: AttitudeLoopGains = AttitudeLoopGains()) -> None:
        if not runs:
            raise PlantInputError("a batch needs at least one run")
        if not (math.isfinite(control_period) and control_period >= dt):
            raise PlantInputError(f"control period must be at least the physics step {dt} s")
        if any(world.scenario.rig != "free" for world in runs):
            raise PlantInputError("a batch flies the free rig only")
        self.runs = runs
        self.dt, self.control_period = float(dt), float(control_period)
        count = len(runs)
        self.x = np.empty((count, 17))
        self.landed = np.zeros(count, dtype=bool)
        for r, world in enumerate(runs):
            # the simulator's own reset: a start at z ≤ 0 rests on the ground, level
            simulator = Simulator(world.params, world.scenario, dt=self.dt)
            simulator.reset(world.initial, rotor_speeds=np.full(4, world.params.hover_rotor_speed))
            self.x[r], self.landed[r] = simulator._x, simulator.landed
        self.memory = np.zeros((count, 7))
        self.status = np.zeros((count, 13))
        self.constants = np.array([_constants(world.params, self.dt) for world in runs])
        self.torque_max = np.array([world.params.torque_max for world in runs])
        self.active = np.ones(count, dtype=bool)
        self.failed = np.zeros(count, dtype=bool)   # stopped: a non-finite U4 or state
        self.saturated_steps = np.zeros(count, dtype=np.int64)
        self._work = inner_loop_workspace(self.x.shape[1])
        self._gains = gain_vector(gains)
        self._step_index = 0
        self._rows = np.empty((count, 0, len(CONDITION_FIELDS)))
        self._rows_from = 0
        self._previous = np.zeros((count, COMMAND_WIDTH))
        self._previous_mode = -1
        self._gusts = DrydenGusts([world.gusts for world in runs],
                                  generators if generators is not None else
                                  [np.random.default_rng(0) for _ in runs], self.dt)
        self._stuck = [r for r, world in enumerate(runs) if world.stuck is not None]
        self._vehicle = np.array([_vehicle_row(world.params) for world in runs])
        changes = [_change_rows(world.scenario.changes) for world in runs]
        self._change_counts = np.array([len(c) for c in changes], dtype=np.int64)
        self._changes = np.zeros((count, max(1, int(self._change_counts.max())), 4))
        for r, rows in enumerate(changes):
            self._changes[r, :len(rows)] = np.reshape(rows, (-1, 4))
        # the runs' distinct worlds (disturbances and winds): their time series are shared
        self._worlds: list[Scenario] = []
        self._world_of = np.empty(count, dtype=np.int64)
        for r, world in enumerate(runs):
            key = (world.scenario.disturbances, world.scenario.winds)
            match = [i for i, s in enumerate(self._worlds) if (s.disturbances, s.winds) == key]
            if not match:
                self._worlds.append(world.scenario)
            self._world_of[r] = match[0] if match else len(self._worlds) - 1
        self._stuck_speed = np.full(count, np.nan)   # latched when the rotor sticks

    @property
    def t(self) -> float:
        return self._step_index * self.dt

    def _world_block(self) -> None:
        block = max(min(_BLOCK, _BLOCK_ROWS // len(self.runs)), 1)
        steps = self._step_index + np.arange(block)
        times = (steps + 0.5) * self.dt - 0.0   # the simulator's midpoint rule, start 0
        accel = np.stack([world.accelerations(times) for world in self._worlds])
        winds = [world.wind(times) for world in self._worlds]
        force, torque = np.stack([w[0] for w in winds]), np.stack([w[1] for w in winds])
        if self._rows.shape[1] != block:
            self._rows = np.empty((len(self.runs), block, len(CONDITION_FIELDS)))
        rows = self._rows
        _fill_conditions(rows, self._vehicle, self._changes, self._change_counts, times, self._world_of,
                         accel, force, torque)
        if self._gusts.any:   # the wind's force per unit mass, as `condition_table` adds F/m
            _add_gusts(rows, self._gusts.block(block), self._gusts.drag)
        self._rows_from = self._step_index

    def _stick(self, first: int, steps: int) -> None:
        """Stuck rotors: latch their speed at their time; add their force and torque to the
        rows of this period (rows of a dead rotor: efficiency 0 from the latch on)."""
        for r in self._stuck:
            stuck = self.runs[r].stuck
            assert stuck is not None
            i = stuck.rotor - 1
            if math.isnan(self._stuck_speed[r]):
                if self.t < stuck.t_from:
                    continue
                self._stuck_speed[r] = self.x[r, 13 + i]
            block = self._rows[r, first:first + steps]
            squared = self._stuck_speed[r] ** 2
            thrust = block[:, _KF + i] * squared
            reaction = block[:, _KM + i] * squared
            moment = np.zeros((len(block), 3))
            arm = block[:, _ARM]
            # rotor positions r1 = (−l, 0, 0), r2 = (0, −l, 0), r3 = (+l, 0, 0), r4 = (0, +l, 0)
            if i == 1:
                moment[:, 0] = -arm * thrust
            elif i == 3:
                moment[:, 0] = arm * thrust
            elif i == 0:
                moment[:, 1] = arm * thrust
            else:
                moment[:, 1] = -arm * thrust
            moment[:, 2] = reaction if i in (0, 2) else -reaction   # 1, 3 clockwise
            qw, qx, qy, qz = self.x[r, 6:10]
            body_z = np.array([2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx),
                               1.0 - 2.0 * (qx * qx + qy * qy)])
            block[:, _AX:_AX + 3] += (thrust * block[:, _INV_MASS])[:, None] * body_z
            block[:, _TX:_TX + 3] += moment
            block[:, _KF + i] = 0.0
            block[:, _KM + i] = 0.0

    def step(self, mode: int, command: np.ndarray, delay_steps: np.ndarray | None = None) -> None:
        """One control period of every active run under its setpoint row of `command` (R, 11):
        torque mode: the torques [N m] at 0..2; attitude mode: the attitude at 3..6 and the rate
        feed-forward at 7..9; the normalised thrust at 10. With `delay_steps` (R,) the first
        that many physics steps of a run still fly its previous setpoint."""
        t = self._step_index * self.dt
        steps = round((t + self.control_period) / self.dt) - round(t / self.dt)
        if mode != ATTITUDE_MODE:
            self.memory[:] = 0.0   # as AutopilotCore: a later attitude setpoint starts clean
        previous = self._previous if self._previous_mode == mode else command
        done = 0
        last = self.x.copy()
        finite = np.ones(len(self.x), dtype=bool)
        late = (np.zeros(len(self.x), dtype=np.int64) if delay_steps is None
                else np.minimum(np.asarray(delay_steps, dtype=np.int64), steps))
        while done < steps:
            index = self._step_index - self._rows_from
            if not 0 <= index < self._rows.shape[1]:
                self._world_block()
                index = 0
            n = min(steps - done, self._rows.shape[1] - index)
            if self._stuck:
                self._stick(index, n)
            _fly(self.x, self.landed, self._rows, index, n, done, late, self.constants, mode, previous,
                 command, self._gains, self.memory, self.status, self.active, finite,
                 self.saturated_steps, self._work)
            done += n
            self._step_index += n
        self._previous, self._previous_mode = command.copy(), mode
        broken = self.active & ~(finite & np.isfinite(self.x).all(axis=1))
        if broken.any():
            self.x[broken] = last[broken]
            self.failed |= broken
            self.active &= ~broken

    def freeze(self, runs: np.ndarray) -> None:
        """Stop stepping `runs` (a boolean mask): their state stays where it is."""
        self.active &= ~runs
