import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.mixer import (forces_to_rotor_speeds, mix, relative_rotor_speed,
                         rotor_speeds_to_forces)
from plant.params import VehicleParams

P = VehicleParams()
KF, KM, L = P.thrust_coefficient, P.torque_coefficient, P.arm_length
OMEGA_MAX, IDLE = P.rotor_speed_max, P.idle_rotor_speed

speeds = st.lists(st.floats(IDLE, OMEGA_MAX), min_size=4, max_size=4)


def test_equal_rotors_give_pure_thrust():
    u = rotor_speeds_to_forces(np.full(4, P.hover_rotor_speed), P)
    np.testing.assert_allclose(u, [P.weight, 0.0, 0.0, 0.0], atol=1e-12)


def test_each_rotor_pushes_the_way_the_geometry_says():
    # r1 = (−l,0,0) cw, r2 = (0,−l,0) ccw, r3 = (+l,0,0) cw, r4 = (0,+l,0) ccw (model.md)
    base = np.full(4, 200.0)
    expected_signs = {  # U_φ, U_θ, U_ψ when one rotor speeds up
        0: (0, +1, +1), 1: (-1, 0, -1), 2: (0, -1, +1), 3: (+1, 0, -1)}
    u0 = rotor_speeds_to_forces(base, P)
    for rotor, signs in expected_signs.items():
        faster = base.copy()
        faster[rotor] += 10.0
        du = rotor_speeds_to_forces(faster, P) - u0
        assert du[0] > 0
        np.testing.assert_array_equal(np.sign(np.round(du[1:], 12)), signs)
    # II.17: the roll torque of rotor 4's extra thrust is +l·ΔF about x
    faster = base.copy()
    faster[3] = 250.0
    du = rotor_speeds_to_forces(faster, P) - u0
    assert L * du[1] == pytest.approx(L * KF * (250.0**2 - 200.0**2))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(speeds)
def test_inverse_mixer_undoes_the_mixer_inside_the_limits(omega):
    omega = np.array(omega)
    back, saturated = forces_to_rotor_speeds(rotor_speeds_to_forces(omega, P), P, IDLE)
    np.testing.assert_allclose(back, omega, rtol=1e-9, atol=1e-7)
    assert not saturated


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.floats(-30.0, 30.0), min_size=4, max_size=4),
       st.floats(0.0, OMEGA_MAX))
def test_any_request_gives_speeds_inside_the_limits(u4, omega_min):
    u4 = np.array(u4) * np.array([1.0, 1.0, 1.0, 0.01])   # U_ψ is ~100× smaller
    omega, saturated = forces_to_rotor_speeds(u4, P, omega_min)
    assert np.all(omega >= omega_min) and np.all(omega <= OMEGA_MAX)
    if not saturated:
        np.testing.assert_allclose(rotor_speeds_to_forces(omega, P), u4, rtol=1e-9, atol=1e-9)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(st.floats(-30.0, 30.0), min_size=4, max_size=4), st.floats(0.0, OMEGA_MAX))
def test_the_scalar_mixer_is_the_vectorised_one(u4, omega_min):
    u4 = [u * f for u, f in zip(u4, (1.0, 1.0, 1.0, 0.01))]
    omega, saturated = mix(u4, P, omega_min)
    expected, expected_saturated = forces_to_rotor_speeds(u4, P, omega_min)
    np.testing.assert_allclose(omega, expected, rtol=1e-12, atol=1e-9)
    assert saturated == bool(expected_saturated)


def test_too_much_thrust_clips_every_rotor_at_max_and_reports_it():
    omega, saturated = forces_to_rotor_speeds([2 * P.thrust_max, 0, 0, 0], P, IDLE)
    np.testing.assert_allclose(omega, OMEGA_MAX)
    assert saturated


def test_a_negative_square_becomes_zero_and_keeps_the_torque_sign():
    # a big roll request at low thrust: Ω2² < 0 must not be mirrored (II.16's |·| would)
    u4 = np.array([1.0, 2.0, 0.0, 0.0])
    omega, saturated = forces_to_rotor_speeds(u4, P)
    assert saturated and omega[1] == 0.0
    assert rotor_speeds_to_forces(omega, P)[1] > 0
    omega_idle, saturated_idle = forces_to_rotor_speeds(u4, P, IDLE)
    assert saturated_idle and omega_idle[1] == IDLE


def test_exactly_at_the_limits_is_not_saturation():
    for value in (IDLE, OMEGA_MAX):
        _, saturated = forces_to_rotor_speeds(rotor_speeds_to_forces(np.full(4, value), P), P, IDLE)
        assert not saturated


def test_vectorised_over_leading_axes():
    rng = np.random.default_rng(3)
    omega = rng.uniform(IDLE, OMEGA_MAX, size=(5, 3, 4))
    u = rotor_speeds_to_forces(omega, P)
    assert u.shape == (5, 3, 4)
    back, saturated = forces_to_rotor_speeds(u, P, IDLE)
    assert back.shape == (5, 3, 4) and saturated.shape == (5, 3) and not saturated.any()
    np.testing.assert_allclose(back, omega, rtol=1e-9)
    np.testing.assert_allclose(u[2, 1], rotor_speeds_to_forces(omega[2, 1], P))
    assert relative_rotor_speed(omega).shape == (5, 3)


def test_relative_rotor_speed_counts_ccw_rotors_positive():
    assert relative_rotor_speed([100.0, 200.0, 300.0, 450.0]) == pytest.approx(-100 + 200 - 300 + 450)


def test_rotor_efficiency_scales_that_rotors_thrust_and_torque():
    faulty = P.scaled(rotor_efficiency=(1.0, 0.5, 1.0, 1.0))
    h = P.hover_rotor_speed
    u = rotor_speeds_to_forces(np.full(4, h), faulty)
    np.testing.assert_allclose(
        u, [3.5 * KF * h * h, 0.5 * KF * h * h, 0.0, 0.5 * KM * h * h], rtol=1e-12, atol=1e-15)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="4 components"):
        forces_to_rotor_speeds([1.0, 2.0, 3.0], P)
    with pytest.raises(ValueError, match="omega_min"):
        forces_to_rotor_speeds([1.0, 0.0, 0.0, 0.0], P, omega_min=500.0)
