"""A batch of simulated vehicles stepped together, each with its own parameters and world.

One `BatchPlant` holds R runs of the same scenario at the same clock: per run its own
`VehicleParams` (mass, inertia, arm, thrust and drag coefficients, motor time constant...), its
own world (the scenario plus the run's parameter changes — a rotor's loss of effectiveness is
one — and winds), Dryden turbulence (`plant.batch_wind`), a stuck rotor, and an initial state.
Each control period every active run flies the emulated autopilot's fused inner loop
(`plant.autopilot.core._inner_loop`: rate loop, mixer, `plant.dynamics.step_kernel`) —
the very kernel `AutopilotCore` runs, called once per run from one compiled loop, so a run of
the batch is the same flight as `fcservice sim` with its parameters — and its conditions rows
come from `plant.simulator._world_table`, the simulator's own.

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
from plant.autopilot.core import _ATTITUDE, _TORQUE, _inner_loop
from plant.batch_wind import DrydenGusts, DrydenSpec, gust_force
from plant.dynamics import CONDITION_FIELDS, NEWTON_EULER
from plant.params import VehicleParams
from plant.scenario import InitialState, ParameterChange, Scenario
from plant.simulator import PlantInputError, Simulator, _world_table

__all__ = ["ATTITUDE_MODE", "BatchPlant", "RunWorld", "StuckRotor", "TORQUE_MODE", "loss_of_effectiveness"]

TORQUE_MODE, ATTITUDE_MODE = _TORQUE, _ATTITUDE   # what a setpoint row means (`BatchPlant.step`)
COMMAND_WIDTH = 11   # torque (3) | attitude (4) | rate feed-forward (3) | thrust_norm
_BLOCK = 1000        # physics steps of world rows built at once (fewer for a large batch)
_BLOCK_ROWS = 1_000_000   # ... so that a block holds at most this many rows (≈ 180 MB)
_KF, _KM = CONDITION_FIELDS.index("kf1"), CONDITION_FIELDS.index("km1")
_ARM, _INV_MASS = CONDITION_FIELDS.index("arm"), CONDITION_FIELDS.index("inv_mass")
_AX, _TX = CONDITION_FIELDS.index("ax"), CONDITION_FIELDS.index("tx")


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


@njit(cache=True)
def _fly(x: np.ndarray, landed: np.ndarray, rows: np.ndarray, first: int, counts: np.ndarray,
         offsets: np.ndarray, constants: np.ndarray, mode: int, command: np.ndarray,
         gains: np.ndarray, memory: np.ndarray, status: np.ndarray, active: np.ndarray,
         finite: np.ndarray, saturated: np.ndarray) -> None:
    """`counts[r]` inner-loop steps of each active run from row `first + offsets[r]` of its rows."""
    for r in range(x.shape[0]):
        if not active[r] or counts[r] == 0:
            continue
        start = first + offsets[r]
        done_landed, _, steps_saturated, _, ok = _inner_loop(
            NEWTON_EULER, x[r], landed[r], False, True, rows[r, start:start + counts[r]],
            counts[r], constants[r], mode, command[r], gains, memory[r], status[r])
        landed[r] = done_landed
        saturated[r] += steps_saturated
        finite[r] = ok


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
        self._stuck_speed = np.full(count, np.nan)   # latched when the rotor sticks

    @property
    def t(self) -> float:
        return self._step_index * self.dt

    def _world_block(self) -> None:
        block = max(min(_BLOCK, _BLOCK_ROWS // len(self.runs)), 1)
        steps = self._step_index + np.arange(block)
        times = (steps + 0.5) * self.dt - 0.0   # the simulator's midpoint rule, start 0
        rows = np.stack([_world_table(world.params, world.scenario, times) for world in self.runs])
        if self._gusts.any:   # the wind's force per unit mass, as `condition_table` adds F/m
            force = gust_force(self._gusts.block(block), self._gusts.drag)
            rows[:, :, _AX:_AX + 3] += force * rows[:, :, _INV_MASS:_INV_MASS + 1]
        self._rows, self._rows_from = rows, self._step_index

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
            # the part of this stretch still under the previous setpoint, then the rest
            old = np.clip(late - done, 0, n)
            _fly(self.x, self.landed, self._rows, index, old, np.zeros_like(old), self.constants,
                 mode, previous, self._gains, self.memory, self.status, self.active, finite,
                 self.saturated_steps)
            _fly(self.x, self.landed, self._rows, index, n - old, old, self.constants, mode,
                 command, self._gains, self.memory, self.status, self.active & finite, finite,
                 self.saturated_steps)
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
