"""The Euler-command → body-torque map against the rigid body it claims to invert."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcservice.control.torque import applied_command, feasible_torque, torque_map
from fcservice.control.subsystems import nominal_model
from fcservice.control.vehicle import NominalVehicle
from plant.frames import body_rates_to_euler_rates, euler_rates_to_body_rates

INERTIA = NominalVehicle().inertia


def euler_acceleration(euler, euler_rates, torque, h=1e-7):
    """η̈ of the rigid body J ω̇ + ω × J ω = τ, by a forward difference of η̇(η, ω)."""
    omega = euler_rates_to_body_rates(euler, euler_rates)
    omega_dot = (torque - np.cross(omega, INERTIA * omega)) / INERTIA
    later = body_rates_to_euler_rates(euler + h * euler_rates, omega + h * omega_dot)
    return (later - euler_rates) / h


angles = st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=3).map(np.array)
rates = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)
commands = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(angles, rates, commands)
def test_the_torque_gives_the_euler_acceleration_the_law_intends(euler, euler_rates, u):
    f, g = nominal_model(NominalVehicle(), np.r_[np.zeros(3), euler], np.r_[np.zeros(3), euler_rates])
    a, c = torque_map(INERTIA, euler, euler_rates, f[3:], g[3:])
    intended = f[3:] + g[3:] * u
    np.testing.assert_allclose(euler_acceleration(euler, euler_rates, a @ u + c), intended,
                               rtol=1e-4, atol=1e-4)


def test_level_and_still_it_is_the_thesis_map():
    vehicle = NominalVehicle()
    f, g = nominal_model(vehicle, np.zeros(6), np.zeros(6))
    a, c = torque_map(INERTIA, np.zeros(3), np.zeros(3), f[3:], g[3:])
    np.testing.assert_allclose(a, np.diag([vehicle.arm, vehicle.arm, 1.0]), atol=1e-15)
    np.testing.assert_allclose(c, 0.0, atol=1e-15)


def test_at_one_radian_of_roll_and_pitch_yaw_moves_every_body_axis():
    """Why the map is needed on chapter III's steps: the thesis map's U_ψ acts on τ_z alone."""
    f, g = nominal_model(NominalVehicle(), np.r_[np.zeros(3), 1.0, 1.0, 0.0], np.zeros(6))
    a, _ = torque_map(INERTIA, np.array([1.0, 1.0, 0.0]), np.zeros(3), f[3:], g[3:])
    assert abs(a[0, 2]) > a[2, 2]  # yaw's column on the body roll axis exceeds its own


def test_applied_command_inverts_the_map_over_a_batch():
    rng = np.random.default_rng(7)
    euler, euler_rates, u = rng.uniform(-1, 1, (5, 3)), rng.uniform(-2, 2, (5, 3)), rng.normal(size=(5, 3))
    x1 = np.concatenate((np.zeros((5, 3)), euler), axis=-1)
    x2 = np.concatenate((np.zeros((5, 3)), euler_rates), axis=-1)
    f, g = nominal_model(NominalVehicle(), x1, x2)
    a, c = torque_map(INERTIA, euler, euler_rates, f[:, 3:], g[:, 3:])
    torque = np.einsum("bij,bj->bi", a, u) + c
    np.testing.assert_allclose(applied_command(a, c, torque), u, atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(st.floats(1.0, 18.0), st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3).map(np.array))
def test_a_feasible_torque_clips_no_rotor_and_a_small_one_passes_unchanged(thrust, torque):
    from plant.mixer import forces_to_rotor_speeds
    from plant.params import VehicleParams

    vehicle = NominalVehicle()
    box = np.array([0.2, 0.2, 0.15])
    limited = feasible_torque(vehicle, thrust, torque, box)
    assert np.all(np.abs(limited) <= box + 1e-15)
    u4 = np.r_[thrust, limited[:2] / vehicle.arm, limited[2]]
    _, saturated = forces_to_rotor_speeds(u4, VehicleParams(), omega_min=vehicle.rotor_speed_min * (1 - 1e-9))
    assert not saturated
    np.testing.assert_array_equal(feasible_torque(vehicle, 6.0, 1e-4 * torque, box), 1e-4 * torque)


def test_yaw_gets_what_roll_and_pitch_leave():
    vehicle = NominalVehicle()
    box = np.array([1.0, 1.0, 1.0])
    alone = feasible_torque(vehicle, vehicle.hover_thrust, np.array([0.0, 0.0, 1.0]), box)[2]
    shared = feasible_torque(vehicle, vehicle.hover_thrust, np.array([0.1, 0.1, 1.0]), box)
    assert shared[:2] == pytest.approx([0.1, 0.1]) and 0.0 < shared[2] < alone
    batch = feasible_torque(vehicle, np.full(2, vehicle.hover_thrust), np.array([[0.0, 0.0, 1.0], [0.1, 0.1, 1.0]]), box)
    np.testing.assert_allclose(batch, [[0.0, 0.0, alone], shared])
