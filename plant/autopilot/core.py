"""The emulated autopilot's pure core: one control period of the vehicle under a setpoint.

``AutopilotCore`` is what sits between a setpoint and the physics, with no I/O and no clock of
its own: the MAVLink shell (:mod:`plant.autopilot.server`) calls it once per control period,
and ``fcservice.evaluation`` calls exactly the same object in process, so a MAVLink run and an
in-process run differ only by transport.

Per physics step (``simulator.dt``, 1 ms by default) inside a control period:

- :class:`AttitudeSetpoint` (attitude mode): attitude P → rate setpoint → rate PID → torque
  (:mod:`plant.autopilot.attitude_loop`), U_z = thrust_norm · U_z,max;
- :class:`TorqueSetpoint` (torque mode): τ = torque_norm ∘ τ_max, U_z = thrust_norm · U_z,max;
- :class:`PositionSetpoint`: the autopilot's own position hold
  (:mod:`plant.autopilot.position_hold`) evaluated once per control period, then as attitude
  mode; on the ground with nothing to climb to it idles;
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

from plant import frames
from plant.autopilot.attitude_loop import (
    AttitudeLoopGains,
    RateLoopState,
    attitude_rate_setpoint,
    rate_loop_step,
)
from plant.autopilot.position_hold import PositionHoldGains, position_hold_setpoint
from plant.autopilot.setpoints import AttitudeSetpoint, PositionSetpoint, TorqueSetpoint
from plant.simulator import PlantState, Simulator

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
        self.status = InnerLoopStatus()
        self._rate_state = RateLoopState()
        # The nominal vehicle's constants, read once: the inner loop runs at the physics rate.
        self._inertia = tuple(simulator.params.inertia.tolist())
        self._torque_max = tuple(simulator.params.torque_max.tolist())
        self._thrust_max = simulator.params.thrust_max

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
        self._rate_state = RateLoopState()

    @property
    def hover_thrust_norm(self) -> float:
        """The normalised thrust that carries the nominal vehicle: m g / U_z,max."""
        params = self.simulator.params
        return params.weight / params.thrust_max

    # ------------------------------------------------------------------ stepping

    def step(self, setpoint: Setpoint | None) -> PlantState:
        """Advance one control period under ``setpoint`` and return the new state."""
        simulator = self.simulator
        if isinstance(setpoint, PositionSetpoint):
            setpoint = self._hold(setpoint)
        if not isinstance(setpoint, AttitudeSetpoint):
            self._rate_state = RateLoopState()  # a later attitude setpoint starts from a clean loop
        target = round((simulator.t + self.control_period) / simulator.dt)
        while round(simulator.t / simulator.dt) < target:
            self._physics_step(setpoint)
        return simulator.state

    def _hold(self, setpoint: PositionSetpoint) -> AttitudeSetpoint:
        state = self.simulator.state
        climbing = setpoint.vertical_speed is not None and setpoint.vertical_speed > 0.0
        above = setpoint.position_nwu[2] > state.position[2] + _CLIMB_MARGIN_M
        if state.landed and not (climbing or above):
            return AttitudeSetpoint(frames.euler_to_quat([0.0, 0.0, setpoint.yaw]).tolist(), 0.0)  # type: ignore[arg-type]
        return position_hold_setpoint(state.position, state.velocity, setpoint, self.simulator.params, self.hold_gains)

    def _physics_step(self, setpoint: AttitudeSetpoint | TorqueSetpoint | None) -> None:
        simulator = self.simulator
        params = simulator.params
        state = simulator.state
        quaternion = state.quaternion.tolist()  # Python floats: numpy scalars are slower here
        rate_sp = (0.0, 0.0, 0.0)
        if setpoint is None:
            torque, thrust = (0.0, 0.0, 0.0), 0.0
        elif isinstance(setpoint, TorqueSetpoint):
            torque = tuple(n * m for n, m in zip(setpoint.torque_norm, self._torque_max))
            thrust = setpoint.thrust_norm
        else:
            if setpoint.rates_only:
                rate_sp = tuple(min(max(r, -m), m) for r, m in zip(setpoint.body_rates_ff, self.gains.rate_max))
            else:
                rate_sp = attitude_rate_setpoint(quaternion, setpoint.q_nwu_flu, setpoint.body_rates_ff, self.gains)
            if state.landed:
                # On the ground nothing turns: an integrator would only wind up (PX4 resets it too).
                self._rate_state = RateLoopState()
            self._rate_state, torque = rate_loop_step(
                self._rate_state, state.body_rates.tolist(), rate_sp, self._inertia, self.gains, simulator.dt)
            thrust = setpoint.thrust_norm
        u4 = (thrust * self._thrust_max, torque[0] / params.arm_length, torque[1] / params.arm_length, torque[2])
        simulator.step_forces(u4)
        tracked = setpoint.q_nwu_flu if isinstance(setpoint, AttitudeSetpoint) else tuple(quaternion)
        self.status = InnerLoopStatus(tracked, rate_sp, thrust, u4, simulator.saturation.last_saturated)  # type: ignore[arg-type]
