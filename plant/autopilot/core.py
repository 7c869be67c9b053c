"""The emulated autopilot's pure core: one control period of the vehicle under a setpoint.

``AutopilotCore`` is what sits between a setpoint and the physics, with no I/O and no clock of
its own: the MAVLink shell (:mod:`plant.autopilot.server`) calls it once per control period,
and ``fcservice.evaluation`` calls exactly the same object in process, so a MAVLink run and an
in-process run differ only by transport.

Per physics step (``simulator.dt``, 1 ms by default) inside a control period:

- :class:`AttitudeSetpoint` (attitude mode): attitude P → rate setpoint → rate PID → torque
  (:mod:`plant.autopilot.attitude_loop`), U_z = thrust_norm · U_z,max;
- :class:`TorqueSetpoint` (torque mode): τ = torque_norm ∘ τ_max, U_z = thrust_norm · U_z,max;
- :class:`PositionSetpoint`: the autopilot's own position control (its modes, position
  targets; :mod:`plant.autopilot.position_hold`) evaluated once per control period, then as
  attitude mode; on the ground with nothing to climb to it idles;
- ``None``: no command (rotors idle when armed, stopped when not);

then U4 = [U_z, τx/l, τy/l, τz] (II.17) through the mixer into ``Simulator.step_forces``.

Example::

    core = AutopilotCore(Simulator(VehicleParams()), control_period=1 / 250)
    core.set_armed(True)
    hover = AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), core.hover_thrust_norm)
    for _ in range(250):
        state = core.step(hover)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

import numpy as np
from numba import njit

from plant import frames
from plant.autopilot.attitude_loop import (
    AttitudeLoopGains,
    clip_symmetric,
    gain_vector,
    rate_loop_kernel,
    rate_setpoint_kernel,
)
from plant.dynamics import NEWTON_EULER, STEP_WORK_ROWS, step_kernel_into
from plant.frames import euler_to_quat_row
from plant.mixer import mix_into
from plant.autopilot.position_hold import PositionHoldGains, position_hold_setpoint
from plant.autopilot.setpoints import AttitudeSetpoint, PositionSetpoint, TorqueSetpoint
from plant.simulator import PlantInputError, PlantState, Simulator

__all__ = [
    "AttitudeSetpoint",
    "AutopilotCore",
    "InnerLoopStatus",
    "PositionSetpoint",
    "Setpoint",
    "TorqueSetpoint",
]

Setpoint = Union[AttitudeSetpoint, TorqueSetpoint, PositionSetpoint]

_LEVEL = (1.0, 0.0, 0.0, 0.0)
_CLIMB_MARGIN_M = 0.05  # a held point this little above the ground does not lift off


@dataclass(frozen=True)
class InnerLoopStatus:
    """What the inner loop did in the last physics step (ATTITUDE_TARGET, saturation telemetry).

    Attributes
    ----------
    q_target_nwu_flu
        The attitude being tracked (the current one in torque mode).
    rate_setpoint
        Body-rate setpoint FLU [rad/s] (zero in torque mode).
    thrust_norm
        Commanded U_z / U_z,max.
    u4
        [U_z, U_φ, U_θ, U_ψ] commanded to the mixer [N, N, N, N m].
    saturated
        Whether the rotors could not give ``u4``.
    """

    q_target_nwu_flu: tuple[float, float, float, float] = _LEVEL
    rate_setpoint: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust_norm: float = 0.0
    u4: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    saturated: bool = False


class AutopilotCore:
    """The autopilot between setpoints and :class:`plant.simulator.Simulator`.

    Parameters
    ----------
    simulator
        The vehicle; the core owns its arming and commands it through ``step_forces``. The
        inner loop assumes ``simulator.params`` (the nominal vehicle), never the parameters a
        scenario changes — like a real autopilot.
    control_period
        Duration of one :meth:`step` [s] (the offboard setpoint period, 1/250 s by default).
    gains, hold_gains
        Inner-loop and position-hold gains.
    """

    def __init__(
        self,
        simulator: Simulator,
        control_period: float = 1.0 / 250.0,
        gains: AttitudeLoopGains = AttitudeLoopGains(),
        hold_gains: PositionHoldGains = PositionHoldGains(),
    ) -> None:
        if not (math.isfinite(control_period) and control_period >= simulator.dt):
            raise ValueError(
                f"control period must be at least the physics step {simulator.dt} s, got {control_period}")
        self.simulator = simulator
        self.control_period = float(control_period)
        self.gains = gains
        self.hold_gains = hold_gains
        self._status: InnerLoopStatus | None = InnerLoopStatus()
        # q target (4), rate setpoint (3), thrust, U4 (4), saturated: the last step's status
        self._status_values = np.array([*_LEVEL, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        self._rate_memory = np.zeros(7)   # the rate PID's state (`rate_loop_kernel`)
        self._command = np.zeros(11)      # the held setpoint as `_inner_loop` takes it
        self._packed_gains: AttitudeLoopGains | None = None
        self._gain_vector = gain_vector(gains)
        self._work = inner_loop_workspace(simulator._x.shape[0])   # `_inner_loop`'s, reused
        # The nominal vehicle's constants, read once: the inner loop runs at the physics rate.
        params = simulator.params
        self._torque_max = tuple(params.torque_max.tolist())
        self._constants = np.array([simulator.dt, params.thrust_coefficient, params.torque_coefficient,
                                    params.rotor_speed_max, params.idle_rotor_speed,
                                    params.thrust_max, params.arm_length, *params.inertia], dtype=float)

    # ------------------------------------------------------------------ vehicle values

    @property
    def state(self) -> PlantState:
        return self.simulator.state

    @property
    def armed(self) -> bool:
        return self.simulator.armed

    def set_armed(self, armed: bool) -> None:
        """Arm (rotors idle at least) or disarm (rotors stopped); the rate loop starts afresh."""
        self.simulator.armed = bool(armed)
        self._rate_memory[:] = 0.0

    @property
    def hover_thrust_norm(self) -> float:
        """The normalised thrust that carries the nominal vehicle: m g / U_z,max."""
        params = self.simulator.params
        return params.weight / params.thrust_max

    # ------------------------------------------------------------------ stepping

    @property
    def status(self) -> InnerLoopStatus:
        """What the inner loop did in the last physics step (built on demand)."""
        if self._status is None:
            v = self._status_values.tolist()
            self._status = InnerLoopStatus((v[0], v[1], v[2], v[3]), (v[4], v[5], v[6]), v[7],
                                           (v[8], v[9], v[10], v[11]), bool(v[12]))
        return self._status

    def step(self, setpoint: Setpoint | None) -> PlantState:
        """Advance one control period under ``setpoint`` and return the new state."""
        simulator = self.simulator
        if isinstance(setpoint, PositionSetpoint):
            setpoint = self._hold(setpoint)
        if not isinstance(setpoint, AttitudeSetpoint):
            self._rate_memory[:] = 0.0  # a later attitude setpoint starts from a clean loop
        dt, t = simulator.dt, simulator.t
        steps = round((t + self.control_period) / dt) - round(t / dt)
        if steps <= 0:
            return simulator.state
        if self._packed_gains is not self.gains:
            self._gain_vector, self._packed_gains = gain_vector(self.gains), self.gains
        command = self._command
        if isinstance(setpoint, TorqueSetpoint):
            mode = _TORQUE
            (n1, n2, n3), (m1, m2, m3) = setpoint.torque_norm, self._torque_max
            command[0], command[1], command[2] = n1 * m1, n2 * m2, n3 * m3
            command[10] = setpoint.thrust_norm
        elif isinstance(setpoint, AttitudeSetpoint):
            mode = _RATES if setpoint.rates_only else _ATTITUDE
            command[3:7] = setpoint.q_nwu_flu
            command[7:10] = setpoint.body_rates_ff
            command[10] = setpoint.thrust_norm
        else:
            mode = _IDLE
            command[0] = command[1] = command[2] = command[10] = 0.0
        while steps > 0:
            rows, n = simulator._physics_block(steps)
            landed, done, saturated, last, finite = _inner_loop(
                simulator._kind, simulator._x, simulator.landed, simulator._gimbal,
                simulator.armed, rows, n, self._constants, mode, command, self._gain_vector,
                self._rate_memory, self._status_values, self._work)
            simulator._advanced(done, landed, saturated, last)
            self._status = None
            if not finite:
                raise PlantInputError(f"U4 must be finite, from setpoint {setpoint!r}")
            steps -= n
        return simulator.state

    def _hold(self, setpoint: PositionSetpoint) -> AttitudeSetpoint:
        state = self.simulator.state
        climb = setpoint.vertical_speed if setpoint.vertical_speed is not None else setpoint.velocity_nwu[2]
        climbing = climb > 0.0 or setpoint.acceleration_nwu[2] > 0.0
        above = setpoint.held[2] and setpoint.position_nwu[2] > state.position[2] + _CLIMB_MARGIN_M
        if state.landed and not (climbing or above):
            return AttitudeSetpoint(frames.euler_to_quat([0.0, 0.0, setpoint.yaw]).tolist(), 0.0)
        return position_hold_setpoint(state.position, state.velocity, setpoint, self.simulator.params, self.hold_gains)


_IDLE, _TORQUE, _ATTITUDE, _RATES = 0, 1, 2, 3   # what `_inner_loop` does with its command


#: Rows of the workspace `_inner_loop` takes (`inner_loop_workspace`): `step_kernel_into`'s, the
#: next state, the attitude (0..3), rates (4..6), rate setpoint (7..9) and torque (10..12), the
#: rotor command (0..3).
_INNER_WORK_ROWS = STEP_WORK_ROWS + 3


def inner_loop_workspace(state_size: int) -> np.ndarray:
    """A workspace for `_inner_loop` of a state of `state_size` floats (reused call after call)."""
    return np.empty((_INNER_WORK_ROWS, state_size))


@njit(cache=True)
def _inner_loop(kind: int, x: np.ndarray, landed: bool, gimbal: bool, armed: bool,
                rows: np.ndarray, steps: int, constants: np.ndarray, mode: int,
                command: np.ndarray, gains: np.ndarray, memory: np.ndarray,
                status: np.ndarray, work: np.ndarray) -> tuple[bool, int, int, bool, bool]:
    """`steps` physics steps of the inner loop under one setpoint, `x` stepped in place.

    `constants` are the nominal vehicle's (`AutopilotCore._constants`). `command`: the torque
    (3) in torque mode, the attitude (4) and rate feed-forward (3) at 3..9, the normalised
    thrust at 10; `memory` is the rate PID's (`rate_loop_kernel`). Per step: the torque
    (attitude P → rate PID in attitude mode), U4 = [U_z, τx/l, τy/l, τz] (II.17), the nominal mixer, the
    physics. `status` gets the last step's `InnerLoopStatus` fields. `work` is the caller's
    (`inner_loop_workspace`; what it holds before does not matter), so a call allocates nothing.
    Returns (landed, steps taken, saturated steps, last saturated, U4 finite); a non-finite U4
    stops before its step.
    """
    dt, kf, km, high = constants[0], constants[1], constants[2], constants[3]
    idle, thrust_max, arm = constants[4], constants[5], constants[6]
    inertia = constants[7:10]
    thrust = command[10]
    scratch = work[STEP_WORK_ROWS]
    loop = work[STEP_WORK_ROWS + 1]
    attitude, rates, rate_sp, torque = loop[0:4], loop[4:7], loop[7:10], loop[10:13]
    omega = work[STEP_WORK_ROWS + 2, 0:4]
    rate_sp[:] = 0.0
    torque[:] = 0.0
    saturated_steps = 0
    saturated = False
    rotor = x.shape[0] - 4
    held = rows.shape[0] == 1   # one row for every step (`Simulator._physics_block`)
    for i in range(steps):
        c = rows[0] if held else rows[i]
        if kind == NEWTON_EULER:
            attitude[0], attitude[1], attitude[2], attitude[3] = x[6], x[7], x[8], x[9]
        else:
            attitude[0], attitude[1], attitude[2], attitude[3] = euler_to_quat_row(x[6], x[7], x[8])
        rates[0], rates[1], rates[2] = x[rotor - 3], x[rotor - 2], x[rotor - 1]
        if mode == _TORQUE:
            torque[0], torque[1], torque[2] = command[0], command[1], command[2]
        elif mode == _ATTITUDE or mode == _RATES:
            if mode == _RATES:
                for axis in range(3):
                    rate_sp[axis] = clip_symmetric(command[7 + axis], gains[3 + axis])
            else:
                rate_setpoint_kernel(attitude, command[3:7], command[7:10], gains, rate_sp)
            if landed:
                # On the ground nothing turns: an integrator would only wind up (PX4 resets it too).
                memory[:] = 0.0
            rate_loop_kernel(memory, rates, rate_sp, inertia, gains, dt, torque)
        uz, uphi, utheta, upsi = thrust * thrust_max, torque[0] / arm, torque[1] / arm, torque[2]
        if not (math.isfinite(uz) and math.isfinite(uphi) and math.isfinite(utheta)
                and math.isfinite(upsi)):
            return landed, i, saturated_steps, saturated, False
        status[8], status[9], status[10], status[11] = uz, uphi, utheta, upsi
        if armed:
            saturated = mix_into(uz, uphi, utheta, upsi, kf, km, high, idle, omega)
        else:   # disarmed, the rotors are commanded to 0
            omega[:] = 0.0
            saturated = False
        landed = step_kernel_into(kind, x, landed, omega, c, dt, gimbal, scratch, work)
        x[:] = scratch
        saturated_steps += saturated
        if mode == _ATTITUDE or mode == _RATES:
            status[0:4] = command[3:7]
        else:
            status[0:4] = attitude
        status[4:7] = rate_sp
        status[7] = thrust
        status[12] = saturated
    return landed, steps, saturated_steps, saturated, True
