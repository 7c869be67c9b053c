import math

import numpy as np
import pytest

from plant.frames import euler_to_quat
from plant.params import VehicleParams
from plant.scenario import (Disturbance, InitialState, ParameterChange, Scenario, Wind,
                            load_scenario)
from plant.signals import Signal, Term
from plant.simulator import PlantInputError, PlantState, Simulator, world_conditions

P = VehicleParams()
H = P.hover_rotor_speed
ZERO = Signal()


def world(rig="free", position=(0.0, 0.0, 10.0), disturbances=(), winds=(), changes=()):
    return Scenario(name="test", title="test", chapter=0, rig=rig, duration=10.0,
                    initial=InitialState(position=position), references={},
                    disturbances=tuple(disturbances), winds=tuple(winds), changes=tuple(changes))


def flying(scenario=None, **kwargs):
    sim = Simulator(scenario=scenario or world(), **kwargs)
    sim.armed = True
    return sim


def roll_rate_slope(sim, cmd, seconds):
    """Mean roll acceleration over the next `seconds` [rad/s²]."""
    before = sim.state.body_rates[0]
    after = sim.advance(cmd, seconds).body_rates[0]
    return (after - before) / seconds


def test_without_a_scenario_it_starts_disarmed_at_rest_on_the_ground():
    sim = Simulator()
    s = sim.state
    assert isinstance(s, PlantState) and s.t == 0.0 and s.landed and not sim.armed
    np.testing.assert_array_equal(s.position, 0.0)
    np.testing.assert_array_equal(s.rotor_speeds, 0.0)
    np.testing.assert_array_equal(s.quaternion, [1.0, 0.0, 0.0, 0.0])
    assert sim.scenario_time is None and sim.rig == "free" and sim.model == "newton-euler"


def test_a_state_is_read_only_because_its_readers_share_it():
    sim = Simulator()
    with pytest.raises(ValueError):
        sim.state.position[2] = 5.0
    assert sim.state.position[2] == 0.0


def test_a_scenario_start_in_the_air_is_trimmed_at_hover():
    sim = flying(load_scenario("iv-hover"))
    np.testing.assert_allclose(sim.state.position, [0.0, 0.0, 2.0])
    np.testing.assert_allclose(sim.state.rotor_speeds, H)
    end = sim.advance([H] * 4, 2.0)
    np.testing.assert_allclose(end.position, [0.0, 0.0, 2.0], atol=1e-9)
    assert end.t == pytest.approx(2.0) and not end.landed


def test_disarmed_on_the_ground_nothing_moves_whatever_is_commanded():
    sim = Simulator()
    sim.advance([400.0] * 4, 1.0)
    np.testing.assert_array_equal(sim.state.position, 0.0)
    np.testing.assert_array_equal(sim.state.rotor_speeds, 0.0)
    assert sim.state.landed and sim.saturation.saturated_steps == 0


def test_disarmed_in_the_air_it_falls_and_lands():
    sim = Simulator(scenario=world(position=(0.0, 0.0, 3.0)))
    z = [sim.advance([H] * 4, 0.1).position[2] for _ in range(15)]
    assert all(b < a for a, b in zip(z, z[1:6]))   # rotors spin down, it drops
    assert sim.state.landed and sim.state.position[2] == 0.0


def test_armed_it_takes_off_from_the_ground_and_lands_again():
    sim = Simulator(scenario=load_scenario("iv-circle"))   # starts at the origin
    assert sim.state.landed
    sim.armed = True
    sim.advance([P.idle_rotor_speed] * 4, 0.5)
    assert sim.state.landed
    sim.advance([1.2 * H] * 4, 1.0)
    assert not sim.state.landed and sim.state.position[2] > 0.3
    sim.advance([0.7 * H] * 4, 3.0)
    assert sim.state.landed and sim.state.position[2] == 0.0


def test_rotor_limits_clip_the_command_and_count_saturation():
    sim = flying()
    assert sim.rotor_speed_limits == (P.idle_rotor_speed, P.rotor_speed_max)
    sim.advance([500.0, H, H, H], 0.01)
    assert sim.saturation.saturated_steps == 10 and sim.saturation.last_saturated
    sim.step([H] * 4)
    assert sim.saturation.steps == 11 and not sim.saturation.last_saturated
    sim.advance([0.0, H, H, H], 0.5)
    assert sim.state.rotor_speeds[0] == pytest.approx(P.idle_rotor_speed, rel=1e-6)
    assert sim.saturation.saturated_steps == 510
    sim.armed = False
    assert sim.rotor_speed_limits == (0.0, 0.0)


def test_step_forces_mixes_with_the_nominal_mixer_and_counts_its_saturation():
    sim = flying()
    sim.step_forces([P.weight, 0.0, 0.0, 0.0])
    assert not sim.saturation.last_saturated
    np.testing.assert_allclose(sim.state.rotor_speeds, H)
    sim.step_forces([3 * P.thrust_max, 0.0, 0.0, 0.0])
    assert sim.saturation.last_saturated and sim.saturation.saturated_steps == 1
    sim.armed = False
    sim.advance([0.0] * 4, 0.0)
    sim.step_forces([P.weight, 0.0, 0.0, 0.0])
    assert np.all(sim.state.rotor_speeds < H)


def test_advance_keeps_an_absolute_clock():
    sim = flying()
    for _ in range(300):
        sim.advance([H] * 4, 1.0 / 300.0)   # 3.33 physics steps per call
    assert sim.saturation.steps == 1000 and sim.t == pytest.approx(1.0)


@pytest.mark.parametrize("kwargs", [{"model": "euler"}, {"rig": "table"}, {"dt": 0.0},
                                    {"dt": math.nan}, {"dt": 0.5},
                                    {"params": VehicleParams(motor_time_constant=5e-4)}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(PlantInputError) as excinfo:
        Simulator(**kwargs)
    assert isinstance(excinfo.value, ValueError)


@pytest.mark.parametrize("cmd", [[H, H, H], [H, H, H, math.nan], [H, H, H, math.inf],
                                 ["a", H, H, H]])
def test_bad_commands_are_refused_and_the_vehicle_is_unchanged(cmd):
    sim = flying()
    before = sim.state
    with pytest.raises(PlantInputError):
        sim.step(cmd)
    with pytest.raises(PlantInputError):
        sim.advance([H] * 4, -1.0)
    assert sim.state is before and sim.saturation.steps == 0


def test_disturbances_follow_scenario_time_and_nothing_applies_before_it():
    p_roll = Signal((Term("constant", value=6.0, t_from=0.5),))
    sim = flying(world(rig="gimbal", disturbances=[Disturbance(("roll",), p_roll)]))
    sim.advance([H] * 4, 1.0)
    assert sim.state.euler[0] == 0.0          # no scenario yet
    sim.start_scenario()
    assert sim.scenario_time == 0.0
    sim.advance([H] * 4, 0.5)
    assert sim.state.euler[0] == 0.0          # scenario time < 0.5
    sim.advance([H] * 4, 0.5)
    assert sim.scenario_time == pytest.approx(1.0)
    assert sim.state.euler[0] == pytest.approx(0.5 * 6.0 * 0.5**2, rel=1e-9)


def test_disturbances_false_flies_the_nominal_vehicle():
    changes = [ParameterChange("mass", 2.0, t_from=0.0)]
    p_z = [Disturbance(("z",), Signal.constant(-3.0))]
    sim = flying(world(disturbances=p_z, changes=changes), disturbances=False)
    sim.start_scenario()
    sim.advance([H] * 4, 1.0)
    np.testing.assert_allclose(sim.state.position, [0.0, 0.0, 10.0], atol=1e-9)
    assert sim.true_params == P


def test_the_world_can_be_switched_off_and_replaced_in_flight():
    p_z = [Disturbance(("z",), Signal.constant(-3.0))]
    sim = flying(world(disturbances=p_z))
    sim.start_scenario()
    sim.disturbances = False
    sim.advance([H] * 4, 0.5)
    np.testing.assert_allclose(sim.state.velocity, 0.0, atol=1e-9)
    sim.disturbances = True
    end = sim.advance([H] * 4, 0.5)
    assert end.velocity[2] == pytest.approx(-1.5, rel=1e-9)
    sim.scenario = world()                       # calm, and not started yet
    assert sim.scenario_time is None
    np.testing.assert_allclose(sim.advance([H] * 4, 0.5).velocity, end.velocity, atol=1e-9)


def test_a_mass_change_takes_effect_at_its_time():
    sim = flying(world(changes=[ParameterChange("mass", 2.0, t_from=1.0, t_to=2.0)]))
    sim.start_scenario()
    assert sim.true_params.mass == P.mass
    mid = sim.advance([H] * 4, 1.0)
    np.testing.assert_allclose(mid.velocity, 0.0, atol=1e-9)
    sim.advance([H] * 4, 0.5)
    assert sim.true_params.mass == pytest.approx(2 * P.mass)
    end = sim.advance([H] * 4, 0.5)
    assert end.velocity[2] == pytest.approx(-0.5 * P.gravity * 1.0, rel=1e-6)   # g/2 − g
    assert sim.true_params.mass == P.mass
    after = sim.advance([H] * 4, 0.5)
    assert after.velocity[2] == pytest.approx(end.velocity[2], abs=1e-9)   # over again


def test_an_inertia_change_takes_effect_at_its_time():
    speeds = [H, math.sqrt(H * H - 400.0), H, math.sqrt(H * H + 400.0)]   # pure roll torque
    sim = flying(world(rig="gimbal", changes=[ParameterChange("ixx", 2.0, t_from=0.2)]))
    sim.reset(rotor_speeds=speeds)
    sim.start_scenario()
    before = roll_rate_slope(sim, speeds, 0.2)
    after = roll_rate_slope(sim, speeds, 0.2)
    expected = P.arm_length * P.thrust_coefficient * 800.0 / P.ixx
    assert before == pytest.approx(expected, rel=1e-3)
    assert after == pytest.approx(expected / 2.0, rel=1e-3)
    assert sim.true_params.ixx == pytest.approx(2 * P.ixx)


def test_a_rotor_fault_from_the_scenario_rolls_and_yaws_the_vehicle():
    fault = ParameterChange("rotor_efficiency", 0.5, t_from=0.1, rotor=2)
    sim = flying(world(rig="gimbal", changes=[fault]))
    sim.start_scenario()
    assert roll_rate_slope(sim, [H] * 4, 0.1) == 0.0
    sim.step([H] * 4)   # the step at 0.1 s is the first with the fault
    roll = roll_rate_slope(sim, [H] * 4, 0.01)
    assert roll == pytest.approx(P.arm_length * P.thrust_coefficient * 0.5 * H * H / P.ixx,
                                 rel=1e-2)
    assert sim.state.body_rates[2] > 0.0                  # rotor 2 is ccw: +z reaction lost
    assert sim.true_params.rotor_efficiency == (1.0, 0.5, 1.0, 1.0)


def test_wind_pushes_in_the_world_frame():
    gust = Wind(force_world=(Signal.constant(0.65), ZERO, ZERO), torque_body=(ZERO, ZERO, ZERO))
    yawed = InitialState(position=(0.0, 0.0, 10.0), euler=(0.0, 0.0, 1.0))
    sim = flying(world(winds=[gust]))
    sim.reset(yawed)
    sim.start_scenario()
    end = sim.advance([H] * 4, 1.0)
    np.testing.assert_allclose(end.velocity, [1.0, 0.0, 0.0], atol=1e-9)   # F/m = 1 m/s²


def test_world_conditions_are_nominal_before_scenario_time_zero():
    scenario = world(disturbances=[Disturbance(("x",), Signal.constant(1.0))],
                     changes=[ParameterChange("mass", 2.0)])
    rows = world_conditions(P, scenario, np.array([-0.5, 0.5]))
    assert rows[0] == world_conditions(P, None, [0.0])[0]
    assert rows[1] != rows[0]


def test_the_gimbal_rig_holds_position_even_falling():
    sim = Simulator(scenario=load_scenario("iii-step"))
    assert sim.rig == "gimbal" and not sim.state.landed
    start = sim.state.position.copy()
    sim.advance([0.0] * 4, 1.0)   # disarmed: rotors stop
    np.testing.assert_array_equal(sim.state.position, start)
    np.testing.assert_array_equal(sim.state.velocity, 0.0)


def test_reset_on_the_ground_puts_it_below_the_point_level_with_its_yaw():
    sim = Simulator()
    s = sim.reset(InitialState(position=(1.0, 2.0, 3.0), euler=(0.3, 0.2, 1.0)), on_ground=True)
    np.testing.assert_allclose(s.position, [1.0, 2.0, 0.0])
    np.testing.assert_allclose(s.quaternion, euler_to_quat([0.0, 0.0, 1.0]), atol=1e-12)
    assert s.landed


def test_a_run_replays_from_its_state():
    def commands(k):
        return [H + 5 * math.sin(0.01 * k), H, H - 3 * math.cos(0.02 * k), H]

    first = flying()
    for k in range(300):
        first.step(commands(k))
    middle = first.state
    for k in range(300, 600):
        first.step(commands(k))
    second = flying()
    second.reset(middle)
    for k in range(300, 600):
        second.step(commands(k))
    for a, b in zip((first.state.position, first.state.quaternion, first.state.body_rates),
                    (second.state.position, second.state.quaternion, second.state.body_rates)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_the_thesis_model_reports_the_same_kind_of_state():
    sim = flying(load_scenario("iv-hover"), model="thesis")
    sim.reset(InitialState(position=(0.0, 0.0, 2.0), euler=(0.1, -0.2, 0.3)))
    np.testing.assert_allclose(sim.state.euler, [0.1, -0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sim.state.quaternion), 1.0)
    sim.advance([H] * 4, 0.1)
    np.testing.assert_allclose(sim.state.rotor_speeds, H)
