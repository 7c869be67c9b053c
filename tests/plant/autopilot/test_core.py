"""plant.autopilot.core: one control period of the vehicle under each kind of setpoint, in process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import frames
from plant.autopilot.core import AttitudeSetpoint, AutopilotCore, PositionSetpoint, TorqueSetpoint
from plant.params import VehicleParams
from plant.scenario import InitialState, load_scenario
from plant.simulator import Simulator

LEVEL = (1.0, 0.0, 0.0, 0.0)


def core_at(z: float, armed: bool = True, rig: str = "free") -> AutopilotCore:
    simulator = Simulator(VehicleParams(), rig=rig)
    simulator.reset(InitialState(position=(0.0, 0.0, z)))
    core = AutopilotCore(simulator)
    core.set_armed(armed)
    return core


def run(core: AutopilotCore, setpoint, seconds: float):
    for _ in range(round(seconds / core.control_period)):
        state = core.step(setpoint)
    return state


def test_level_hover_thrust_holds_the_vehicle() -> None:
    core = core_at(1.0)
    state = run(core, AttitudeSetpoint(LEVEL, core.hover_thrust_norm), 2.0)
    assert np.allclose(state.position, [0.0, 0.0, 1.0], atol=2e-3)
    assert core.status.thrust_norm == pytest.approx(core.hover_thrust_norm)
    assert state.t == pytest.approx(2.0)


def test_a_pure_roll_torque_accelerates_roll_as_l_u_over_ix() -> None:
    core = core_at(5.0, rig="gimbal")
    params = core.simulator.params
    state = run(core, TorqueSetpoint((0.1, 0.0, 0.0), core.hover_thrust_norm), 0.2)
    acceleration = 0.1 * params.torque_max[0] / params.ixx  # l·U_φ / I_x
    # With the 20 ms first-order motor lag the rate trails the ideal a·t by about a·τ_m.
    expected = acceleration * (0.2 - params.motor_time_constant)
    assert state.body_rates[0] == pytest.approx(expected, rel=0.1)
    # Only the gyroscopic couplings (II.2) leak into pitch and yaw.
    assert np.all(np.abs(state.body_rates[1:]) < 0.01 * state.body_rates[0])


def test_the_attitude_loop_tracks_a_tilt_on_the_rig() -> None:
    core = core_at(5.0, rig="gimbal")
    target = frames.euler_to_quat([0.3, -0.2, 0.0]).tolist()
    state = run(core, AttitudeSetpoint(tuple(target), core.hover_thrust_norm), 1.5)
    error = frames.quat_multiply(frames.quat_conjugate(state.quaternion), target)
    assert 2.0 * math.acos(min(abs(error[0]), 1.0)) < math.radians(1.0)
    assert core.status.q_target_nwu_flu == tuple(target)


def test_rates_only_tracks_a_yaw_rate() -> None:
    core = core_at(5.0, rig="gimbal")
    state = run(core, AttitudeSetpoint(LEVEL, core.hover_thrust_norm, (0.0, 0.0, 0.5), rates_only=True), 1.0)
    assert state.body_rates[2] == pytest.approx(0.5, abs=0.02)


def test_disarmed_nothing_turns_and_in_the_air_it_falls() -> None:
    grounded = core_at(0.0, armed=False)
    state = run(grounded, AttitudeSetpoint(LEVEL, 1.0), 0.5)
    assert state.landed and np.all(state.rotor_speeds == 0.0) and state.position[2] == 0.0
    airborne = core_at(10.0, armed=False)
    state = run(airborne, AttitudeSetpoint(LEVEL, 1.0), 0.5)
    assert state.position[2] < 10.0 - 0.5 * 9.81 * 0.5**2 * 0.8


def test_position_hold_idles_on_the_ground_climbs_and_lands() -> None:
    core = core_at(0.0)
    state = run(core, PositionSetpoint((0.0, 0.0, 0.0), 0.0), 1.0)
    assert state.landed
    assert np.allclose(state.rotor_speeds, core.simulator.params.idle_rotor_speed, rtol=1e-3)
    state = run(core, PositionSetpoint((0.5, -0.5, 2.0), 0.3), 8.0)
    assert np.allclose(state.position, [0.5, -0.5, 2.0], atol=0.05)
    assert state.euler[2] == pytest.approx(0.3, abs=0.05)
    state = run(core, PositionSetpoint((0.5, -0.5, 0.0), 0.3, vertical_speed=-0.7), 4.0)
    assert state.landed


def test_the_control_period_cannot_be_shorter_than_the_physics_step() -> None:
    with pytest.raises(ValueError, match="physics step"):
        AutopilotCore(Simulator(VehicleParams()), control_period=1e-4)


def test_a_setpoint_that_gives_a_non_finite_u4_is_refused_before_it_moves_the_vehicle() -> None:
    core = core_at(2.0)
    run(core, TorqueSetpoint((0.0, 0.0, 0.0), core.hover_thrust_norm), 0.1)
    before, status = core.state, core.status
    with pytest.raises(ValueError, match="U4 must be finite"):
        core.step(TorqueSetpoint((math.nan, 0.0, 0.0), core.hover_thrust_norm))
    assert core.state.t == before.t and core.status == status
    np.testing.assert_array_equal(core.state.position, before.position)


@pytest.mark.parametrize("rate_hz", [250.0, 300.0, 333.0])
def test_the_fused_period_is_the_simulator_stepped_through_the_mixer(rate_hz: float) -> None:
    # torque mode: U4 = [thrust·U_z,max, τx/l, τy/l, τz] into Simulator.step_forces each step,
    # in a disturbed world whose blocks of conditions a control period does not divide
    def flying() -> AutopilotCore:
        simulator = Simulator(VehicleParams(), load_scenario("iv-eight"))
        core = AutopilotCore(simulator, control_period=1.0 / rate_hz)
        core.set_armed(True)
        simulator.start_scenario(0.0)
        return core

    core, reference = flying(), flying()
    params = core.simulator.params
    setpoint = TorqueSetpoint((0.05, -0.02, 0.01), 1.1 * core.hover_thrust_norm)
    torque = np.array(setpoint.torque_norm) * params.torque_max
    u4 = [setpoint.thrust_norm * params.thrust_max, torque[0] / params.arm_length,
          torque[1] / params.arm_length, torque[2]]
    for _ in range(round(2.5 * rate_hz)):
        state = core.step(setpoint)
        while reference.simulator.saturation.steps < core.simulator.saturation.steps:
            reference.simulator.step_forces(u4)
    expected = reference.simulator.state
    assert state.t == expected.t > 2.0
    for field in ("position", "velocity", "quaternion", "body_rates", "rotor_speeds"):
        np.testing.assert_array_equal(getattr(state, field), getattr(expected, field))
    assert core.simulator.saturation == reference.simulator.saturation
    assert core.status.u4 == pytest.approx(u4, rel=1e-15)
