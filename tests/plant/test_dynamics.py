import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.dynamics import (
    CONDITION_FIELDS,
    MODELS,
    NEWTON_EULER,
    STEP_WORK_ROWS,
    THESIS,
    condition_rows,
    conditions,
    rk4,
    step,
    step_kernel_into,
)
from plant.frames import quat_to_euler, quat_to_rotation
from plant.mixer import rotor_speeds_to_forces
from plant.params import VehicleParams

P = VehicleParams()
H = P.hover_rotor_speed
NE, TH = MODELS["newton-euler"], MODELS["thesis"]
BOTH = pytest.mark.parametrize("model", [NE, TH], ids=lambda m: m.name)


def at(model, position=(0.0, 0.0, 2.0), velocity=(0.0, 0.0, 0.0), quaternion=(1.0, 0.0, 0.0, 0.0),
       rates=(0.0, 0.0, 0.0), rotors=(H, H, H, H)):
    return model.pack(position, velocity, quaternion, rates, rotors)


def run(model, x, cmd, c, seconds, dt=1e-3, gimbal=False, landed=False):
    for _ in range(round(seconds / dt)):
        x, landed = step(model, x, landed, cmd, c, dt, gimbal)
    return x, landed


def accelerations(model, x, cmd, c):
    """(linear acceleration in W, angular acceleration) of the state derivative."""
    assert list(x[model.rotor_index:]) == list(cmd)   # rotors already at the command
    dx = model.derivative(x[:model.rotor_index], cmd, c)
    rates = slice(10, 13) if model is NE else slice(9, 12)
    return np.array(dx[3:6]), np.array(dx[rates])


def pure_roll_speeds(s):
    """Rotor speeds with U_φ = k_f·2s, no pitch or yaw torque and hover thrust."""
    return [H, math.sqrt(H * H - s), H, math.sqrt(H * H + s)]


@BOTH
def test_hover_speed_holds_position_and_attitude(model):
    x, landed = run(model, at(model), [H] * 4, conditions(P), 5.0)
    position, velocity, quaternion, rates, rotors = model.unpack(x)
    np.testing.assert_allclose(position, [0.0, 0.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(velocity, 0.0, atol=1e-9)
    np.testing.assert_allclose(quaternion, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rates, 0.0, atol=1e-12)
    assert not landed


@BOTH
def test_free_fall_with_rotors_off(model):
    x, _ = run(model, at(model, position=(1.0, 2.0, 10.0), rotors=(0, 0, 0, 0)), [0.0] * 4,
               conditions(P), 1.0)
    position, velocity, *_ = model.unpack(x)
    np.testing.assert_allclose(position, [1.0, 2.0, 10.0 - 0.5 * P.gravity], atol=1e-9)
    np.testing.assert_allclose(velocity, [0.0, 0.0, -P.gravity], atol=1e-9)


@BOTH
def test_a_pure_roll_torque_gives_l_u_phi_over_ix(model):
    speeds = pure_roll_speeds(800.0)
    u = rotor_speeds_to_forces(speeds, P)
    np.testing.assert_allclose(u[[0, 2, 3]], [P.weight, 0.0, 0.0], atol=1e-12)
    expected = P.arm_length * u[1] / P.ixx
    linear, angular = accelerations(model, at(model, rotors=speeds), speeds, conditions(P))
    np.testing.assert_allclose(angular, [expected, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(linear, 0.0, atol=1e-12)
    # integrated on the rig: φ = ½ φ̈ t² while the other axes stay still
    x, _ = run(model, at(model, rotors=speeds), speeds, conditions(P), 0.3, gimbal=True)
    euler = quat_to_euler(model.unpack(x)[2])
    assert euler[0] == pytest.approx(0.5 * expected * 0.3**2, rel=1e-6)
    np.testing.assert_allclose(euler[1:], 0.0, atol=1e-6)


@BOTH
def test_gyroscopic_coupling_has_the_sign_of_ii_2(model):
    # rotors 2 and 4 (ccw) faster than 1 and 3: Ω_r > 0; no rotor torque about x or y
    speeds = [150.0, 250.0, 150.0, 250.0]
    omega_r = -150.0 + 250.0 - 150.0 + 250.0
    p, q, r = 0.4, -0.7, 0.0
    x = at(model, rates=(p, q, r), rotors=speeds)
    _, angular = accelerations(model, x, speeds, conditions(P))
    # J ω̇ = … − ω × [0, 0, J_r Ω_r]: the x row is −q·J_r Ω_r, the y row +p·J_r Ω_r
    iy_iz, iz_ix = (P.iyy - P.izz) * q * r, (P.izz - P.ixx) * r * p
    assert angular[0] == pytest.approx((iy_iz - q * P.rotor_inertia * omega_r) / P.ixx, rel=1e-12)
    assert angular[1] == pytest.approx((iz_ix + p * P.rotor_inertia * omega_r) / P.iyy, rel=1e-12)


def test_gyroscopic_term_conserves_total_angular_momentum():
    # With no external torque, body and rotors together keep their angular momentum in W;
    # the opposite sign of the gyroscopic term would not. k_M is made negligible so that the
    # unequal rotors give no yaw torque.
    params = VehicleParams(torque_coefficient=1e-15)
    speeds = [150.0, 250.0, 150.0, 250.0]
    h_rotor = np.array([0.0, 0.0, params.rotor_inertia * 200.0])
    x0 = at(NE, rates=(1.0, 0.5, 0.2), rotors=speeds)

    def momentum_world(x):
        _, _, quaternion, rates, _ = NE.unpack(x)
        return quat_to_rotation(quaternion) @ (params.inertia * rates + h_rotor)

    x, _ = run(NE, x0, speeds, conditions(params), 2.0, gimbal=True)
    start, end = momentum_world(x0), momentum_world(x)
    np.testing.assert_allclose(end, start, atol=1e-7 * np.linalg.norm(start))
    assert np.linalg.norm(NE.unpack(x)[3] - NE.unpack(x0)[3]) > 0.1   # it did precess


def _small_manoeuvre(model, amplitude, params, seconds=3.0, dt=1e-3):
    x = at(model)
    c = conditions(params)
    angles, positions = [], []
    for k in range(round(seconds / dt)):
        t = k * dt
        d = amplitude * np.array([math.cos(4 * t), math.cos(5 * t + 1), math.cos(3 * t + 2)])
        cmd = [H + d[1] + d[2], H - d[0] - d[2], H - d[1] + d[2], H + d[0] - d[2]]
        x, _ = step(model, x, False, cmd, c, dt)
        position, _, quaternion, *_ = model.unpack(x)
        angles.append(quat_to_euler(quaternion))
        positions.append(position)
    return np.array(angles), np.array(positions)


def test_the_two_models_agree_for_small_angles():
    # A fast motor, so that the lag the thesis model does not have is negligible.
    params = VehicleParams(motor_time_constant=1e-3)
    diffs = {}
    for amplitude in (0.2, 0.1):
        ne_angles, ne_pos = _small_manoeuvre(NE, amplitude, params)
        th_angles, th_pos = _small_manoeuvre(TH, amplitude, params)
        diffs[amplitude] = (np.abs(ne_angles - th_angles).max(), np.abs(ne_pos - th_pos).max())
        if amplitude == 0.2:
            assert np.abs(ne_angles).max() > 0.05            # the manoeuvre is not trivial
            assert diffs[amplitude][0] < 0.03 * np.abs(ne_angles).max()
            assert diffs[amplitude][1] < 0.01 * np.abs(ne_pos - [0, 0, 2]).max()
    # they differ only in second order: half the amplitude, a quarter of the difference
    assert diffs[0.1][0] < 0.35 * diffs[0.2][0]
    assert diffs[0.1][1] < 0.4 * diffs[0.2][1]


@BOTH
def test_additive_disturbances_are_exactly_accelerations(model):
    c = conditions(P, mass_factor=1.7, inertia_factor=(1.3, 1.2, 1.1),
                   linear_accel=(0.5, -1.0, 2.0), angular_accel=(6.0, -3.0, 1.5))
    hover = math.sqrt(1.7) * H   # the heavier vehicle's hover speed
    linear, angular = accelerations(model, at(model, rotors=[hover] * 4), [hover] * 4, c)
    np.testing.assert_allclose(linear, [0.5, -1.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(angular, [6.0, -3.0, 1.5], atol=1e-9)


@BOTH
def test_wind_is_a_world_force_and_a_body_torque(model):
    tilted = (math.cos(0.25), 0.0, 0.0, math.sin(0.25))   # yawed 0.5 rad
    c = conditions(P, force_world=(0.65, 0.0, 0.0), torque_body=(0.0075, 0.0, 0.0))
    linear, angular = accelerations(model, at(model, quaternion=tilted), [H] * 4, c)
    np.testing.assert_allclose(linear, [1.0, 0.0, 0.0], atol=1e-9)      # F/m along x_W
    np.testing.assert_allclose(angular, [1.0, 0.0, 0.0], atol=1e-9)     # τ/I_x about x_B


@BOTH
def test_a_rotor_efficiency_fault_gives_the_expected_torque(model):
    c = conditions(P, efficiency_factor=(1.0, 0.5, 1.0, 1.0))
    linear, angular = accelerations(model, at(model), [H] * 4, c)
    lost = 0.5 * H * H   # rotor 2 (at −y, ccw) gives half its thrust and half its reaction
    np.testing.assert_allclose(
        angular,
        [P.arm_length * P.thrust_coefficient * lost / P.ixx, 0.0, P.torque_coefficient * lost / P.izz],
        rtol=1e-12, atol=1e-12)
    assert linear[2] == pytest.approx(-P.thrust_coefficient * lost / P.mass)


@BOTH
def test_linear_drag_opposes_the_velocity(model):
    c = conditions(VehicleParams(drag_coefficient=0.13))
    linear, _ = accelerations(model, at(model, velocity=(2.0, -1.0, 0.5)), [H] * 4, c)
    np.testing.assert_allclose(linear, -0.13 / P.mass * np.array([2.0, -1.0, 0.5]), atol=1e-12)


def test_motor_lag_is_first_order_with_tau_m():
    x = at(NE, rotors=[H] * 4)
    x, _ = run(NE, x, [H + 100.0] * 4, conditions(P), P.motor_time_constant)
    rotors = NE.unpack(x)[4]
    np.testing.assert_allclose(rotors, H + 100.0 * (1 - math.exp(-1.0)), rtol=1e-6)


def test_thesis_rotors_follow_the_command_at_once():
    x, _ = step(TH, at(TH), False, [300.0, 200.0, 300.0, 200.0], conditions(P), 1e-3)
    np.testing.assert_array_equal(TH.unpack(x)[4], [300.0, 200.0, 300.0, 200.0])


def test_quaternion_stays_unit_under_fast_rotation():
    x, _ = run(NE, at(NE, rates=(20.0, -15.0, 8.0)), [H] * 4, conditions(P), 2.0, gimbal=True)
    assert np.linalg.norm(NE.unpack(x)[2]) == pytest.approx(1.0, abs=1e-14)


def test_rk4_is_fourth_order():
    def decay(x, cmd, c):
        return [-x[0]]
    errors = [abs(rk4(decay, [1.0], ([], [], []), [], h)[0] - math.exp(-h)) for h in (0.1, 0.05)]
    assert 25.0 < errors[0] / errors[1] < 40.0   # local error O(h⁵): ratio ≈ 32


@BOTH
def test_the_gimbal_rig_keeps_position_and_velocity(model):
    speeds = pure_roll_speeds(2000.0)
    x0 = at(model, position=(1.0, -2.0, 0.5), velocity=(0.0, 0.0, 0.0), rotors=[0.0] * 4)
    x, landed = run(model, x0, speeds, conditions(P), 1.0, gimbal=True)
    position, velocity, quaternion, *_ = model.unpack(x)
    np.testing.assert_array_equal(position, [1.0, -2.0, 0.5])
    np.testing.assert_array_equal(velocity, 0.0)
    assert abs(quat_to_euler(quaternion)[0]) > 0.1 and not landed


@BOTH
def test_falling_onto_the_ground_stops_there_level(model):
    x = at(model, position=(0.3, 0.4, 1.0), velocity=(1.0, 0.0, 0.0), rotors=[0.0] * 4,
           rates=(0.5, 0.0, 0.0))
    landed, lowest = False, math.inf
    for _ in range(1500):
        x, landed = step(model, x, landed, [0.0] * 4, conditions(P), 1e-3)
        lowest = min(lowest, x[2])
    assert lowest >= 0.0 and landed
    position, velocity, quaternion, rates, _ = model.unpack(x)
    assert position[2] == 0.0 and position[0] > 0.3   # it slid while falling, not after
    np.testing.assert_array_equal(velocity, 0.0)
    np.testing.assert_allclose(quat_to_euler(quaternion)[:2], 0.0, atol=1e-15)
    np.testing.assert_array_equal(rates, 0.0)
    still = run(model, x, [0.0] * 4, conditions(P, linear_accel=(1.0, 0.0, 0.0)), 1.0,
                landed=True)[0]
    np.testing.assert_array_equal(model.unpack(still)[0], position)   # no drift on the ground


@BOTH
def test_on_the_ground_below_weight_it_rests_and_above_it_lifts_off(model):
    ground = at(model, position=(0.0, 0.0, 0.0), rotors=[0.0] * 4)
    x, landed = run(model, ground, [0.95 * H] * 4, conditions(P), 1.0, landed=True)
    assert landed and x[2] == 0.0
    tilt = pure_roll_speeds(3000.0)   # a roll torque while resting does not tip it
    x, landed = run(model, x, [0.9 * v for v in tilt], conditions(P), 0.5, landed=True)
    assert landed and quat_to_euler(model.unpack(x)[2])[0] == 0.0
    x, landed = run(model, x, [1.1 * H] * 4, conditions(P), 1.0, landed=True)
    assert not landed and x[2] > 0.1


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    model=st.sampled_from([NE, TH]),
    position=st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    velocity=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    quaternion=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: sum(v * v for v in q) > 1e-3),
    rates=st.lists(st.floats(-30, 30), min_size=3, max_size=3),
    rotors=st.lists(st.floats(0, 400), min_size=4, max_size=4),
    cmd=st.lists(st.floats(0, 400), min_size=4, max_size=4),
    accel=st.lists(st.floats(-20, 20), min_size=6, max_size=6),
    factors=st.lists(st.floats(0.2, 5.0), min_size=4, max_size=4),
    gimbal=st.booleans(),
)
def test_no_nan_or_inf_for_any_finite_bounded_input(model, position, velocity, quaternion, rates,
                                                    rotors, cmd, accel, factors, gimbal):
    c = conditions(P, mass_factor=factors[0], inertia_factor=factors[1:],
                   efficiency_factor=(1.0, factors[1] / 5.0, 1.0, 1.0),
                   linear_accel=accel[:3], angular_accel=accel[3:],
                   force_world=accel[3:], torque_body=[a / 100 for a in accel[:3]])
    x = model.pack(position, velocity, quaternion, rates, rotors)
    landed = False
    for _ in range(30):
        x, landed = step(model, x, landed, cmd, c, 1e-3, gimbal)
    assert all(math.isfinite(v) for v in x)
    assert gimbal or x[2] >= 0.0


def test_condition_rows_broadcast_one_row_per_step_and_name_their_fields():
    rows = condition_rows(P, mass_factor=np.ones(7), angular_accel=np.zeros((7, 3)))
    assert len(rows) == 7 and all(len(row) == len(CONDITION_FIELDS) for row in rows)
    row = dict(zip(CONDITION_FIELDS, conditions(P, mass_factor=2.0)))
    assert row["inv_mass"] == pytest.approx(1.0 / 1.3) and row["kf3"] == P.thrust_coefficient
    with pytest.raises(ValueError):
        conditions(P, mass_factor=np.ones(2))



@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5.0, 5.0), min_size=13, max_size=13),
       st.lists(st.floats(0.0, 400.0), min_size=12, max_size=12),
       st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6), st.floats(0.0, 0.3))
def test_fused_newton_euler_rk4_is_the_generic_rk4_bit_for_bit(x, rotors, accel, drag):
    c = conditions(P.scaled(mass=1.2), linear_accel=accel[:3], angular_accel=accel[3:])
    c[CONDITION_FIELDS.index("drag_per_mass")] = drag
    inputs = (rotors[0:4], rotors[4:8], rotors[8:12])
    assert NE.integrate(x, inputs, c, 1e-3) == rk4(NE.derivative, x, inputs, c, 1e-3)


@BOTH
def test_the_workspace_step_is_step_whatever_its_workspace_held(model):
    """`step_kernel_into` (the batched plant's and the autopilot core's, one workspace reused
    call after call) is `step` bit for bit: it reads nothing of its workspace before writing it.
    The flight falls onto the ground, rests, then lifts off under uneven rotors."""
    kind = {"newton-euler": NEWTON_EULER, "thesis": THESIS}[model.name]
    c = np.array(conditions(P, linear_accel=(0.3, -0.2, 0.0), angular_accel=(0.5, 0.0, -0.4)))
    x, landed = at(model, position=(0.0, 0.0, 0.05), velocity=(0.2, 0.0, -1.0)), False
    state, new, into_landed = np.array(x), np.empty(len(x)), False
    work = np.full((STEP_WORK_ROWS, len(x)), np.nan)
    rested = False
    for k in range(600):
        cmd = [0.5 * H] * 4 if k < 300 else [1.3 * H, 1.2 * H, 1.3 * H, 1.25 * H]
        x, landed = step(model, x, landed, cmd, list(c), 1e-3)
        into_landed = step_kernel_into(kind, state, into_landed, np.array(cmd), c, 1e-3, False, new, work)
        state[:] = new
        assert state.tolist() == x and into_landed == landed
        rested = rested or landed
    assert rested and x[2] > 0.01   # it came down, rested, and went up again
