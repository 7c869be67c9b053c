import numpy as np
import pytest

from fcservice.control.subsystems import (
    ATTITUDE,
    AXES,
    POSITION,
    SubsystemInputs,
    SubsystemShapeError,
    axis_indices,
    nominal_model,
)
from fcservice.control.vehicle import NominalVehicle

V = NominalVehicle()


def test_axes_and_slices():
    assert AXES == ("x", "y", "z", "roll", "pitch", "yaw")
    assert AXES[POSITION] == ("x", "y", "z")
    assert AXES[ATTITUDE] == ("roll", "pitch", "yaw")


def test_axis_indices():
    np.testing.assert_array_equal(axis_indices("yaw"), [5])
    np.testing.assert_array_equal(axis_indices(["x", "pitch"]), [0, 4])
    np.testing.assert_array_equal(axis_indices(ATTITUDE), [3, 4, 5])
    np.testing.assert_array_equal(axis_indices(-1), [5])
    np.testing.assert_array_equal(axis_indices([0, 2], n=3), [0, 2])
    for bad in ("roll_rate", 6, [True], 1.5):
        with pytest.raises(SubsystemShapeError):
            axis_indices(bad)
    with pytest.raises(SubsystemShapeError, match="names refer"):
        axis_indices("x", n=3)


def test_nominal_model_at_hover():
    f, g = nominal_model(V, np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(f, [0, 0, -9.81, 0, 0, 0])
    np.testing.assert_allclose(g, [1 / 0.65, 1 / 0.65, 1 / 0.65, 0.23 / 7.5e-3, 0.23 / 7.5e-3, 1 / 1.3e-2])
    # hover: G_z U_z = g at the hover thrust
    assert f[2] + g[2] * V.hover_thrust == pytest.approx(0.0)


def test_nominal_model_terms_of_the_siso_table():
    rng = np.random.default_rng(1)
    x1 = rng.uniform(-1, 1, 6)
    x2 = rng.uniform(-2, 2, 6)
    omega_r = 37.0
    f, g = nominal_model(V, x1, x2, omega_r)
    phi, theta = x1[3], x1[4]
    p, q, r = x2[3], x2[4], x2[5]
    ix, iy, iz, jr = V.ixx, V.iyy, V.izz, V.rotor_inertia
    assert f[3] == pytest.approx((iy - iz) / ix * q * r - jr * omega_r / ix * q)
    assert f[4] == pytest.approx((iz - ix) / iy * p * r + jr * omega_r / iy * p)
    assert f[5] == pytest.approx((ix - iy) / iz * p * q)
    assert g[2] == pytest.approx(np.cos(phi) * np.cos(theta) / V.mass)


def test_nominal_model_is_vectorised_and_checks_shapes():
    rng = np.random.default_rng(2)
    x1 = rng.normal(size=(4, 3, 6))
    x2 = rng.normal(size=(4, 3, 6))
    f, g = nominal_model(V, x1, x2, rotor_relative_speed=np.full((4, 3), 5.0))
    assert f.shape == g.shape == (4, 3, 6)
    f1, g1 = nominal_model(V, x1[2, 1], x2[2, 1], 5.0)
    np.testing.assert_allclose(f[2, 1], f1)
    np.testing.assert_allclose(g[2, 1], g1)
    with pytest.raises(SubsystemShapeError, match=r"\(\.\.\., 6\)"):
        nominal_model(V, np.zeros(3), np.zeros(3))
    with pytest.raises(SubsystemShapeError):
        nominal_model(V, np.zeros(6), np.zeros((2, 6)))


def _inputs(shape, rng):
    return SubsystemInputs(*(rng.normal(size=shape) for _ in range(7)))


def test_inputs_select_and_errors():
    rng = np.random.default_rng(3)
    inputs = _inputs((2, 6), rng)
    att = inputs.select(ATTITUDE)
    assert att.shape == (2, 3)
    np.testing.assert_array_equal(att.g_nominal, inputs.g_nominal[:, 3:])
    yaw = inputs.select("yaw")
    assert yaw.shape == (2, 1)
    np.testing.assert_array_equal(yaw.yd_ddot[:, 0], inputs.yd_ddot[:, 5])
    # on the 3-subsystem rig, positions are along the last axis
    np.testing.assert_array_equal(att.select([2]).x1, inputs.x1[:, 5:])
    np.testing.assert_allclose(inputs.e1, inputs.yd - inputs.x1)
    np.testing.assert_allclose(inputs.e1_dot, inputs.yd_dot - inputs.x2)


def test_inputs_shape_mismatch_is_a_clear_error():
    z = np.zeros((2, 6))
    with pytest.raises(SubsystemShapeError, match="yd_ddot"):
        SubsystemInputs(z, z, z, z, np.zeros((2, 3)), z, z)
    with pytest.raises(ValueError):
        SubsystemInputs(*([0.0] * 7))
    inputs = SubsystemInputs(*([[1, 2, 3]] * 7))
    assert inputs.x1.dtype == float


def test_trusted_inputs_are_the_checked_ones_without_the_checks():
    rng = np.random.default_rng(3)
    arrays = [rng.normal(size=(4, 3)) for _ in range(9)]
    for bounds in ((), tuple(arrays[7:])):
        checked = SubsystemInputs(*arrays[:7], *bounds)
        trusted = SubsystemInputs.trusted(*arrays[:7], *bounds)
        for name in ("x1", "x2", "yd", "yd_dot", "yd_ddot", "f_nominal", "g_nominal", "u_lower", "u_upper"):
            assert np.array_equal(getattr(trusted, name), getattr(checked, name)) or getattr(checked, name) is None
        assert trusted.shape == (4, 3) and np.array_equal(trusted.e1, checked.e1)
