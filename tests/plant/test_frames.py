"""The frame conversion at the MAVLink boundary and the rotation maths under it."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant import frames

angles = st.tuples(
    st.floats(-np.pi + 1e-3, np.pi - 1e-3),
    st.floats(-np.pi / 2 + 1e-2, np.pi / 2 - 1e-2),
    st.floats(-np.pi + 1e-3, np.pi - 1e-3),
)


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@given(angles)
def test_euler_quaternion_matrix_agree_with_II_23(euler):
    roll, pitch, yaw = euler
    expected = rz(yaw) @ ry(pitch) @ rx(roll)
    q = frames.euler_to_quat(euler)
    np.testing.assert_allclose(frames.quat_to_rotation(q), expected, atol=1e-12)
    np.testing.assert_allclose(frames.quat_to_euler(q), euler, atol=1e-9)
    np.testing.assert_allclose(frames.rotation_to_quat(expected), q, atol=1e-9)


@given(angles, angles)
def test_quaternion_product_is_matrix_product(a, b):
    qa, qb = frames.euler_to_quat(a), frames.euler_to_quat(b)
    np.testing.assert_allclose(
        frames.quat_to_rotation(frames.quat_multiply(qa, qb)),
        frames.quat_to_rotation(qa) @ frames.quat_to_rotation(qb),
        atol=1e-12,
    )
    identity = frames.quat_multiply(qa, frames.quat_conjugate(qa))
    np.testing.assert_allclose(identity, [1, 0, 0, 0], atol=1e-12)


def test_rotation_to_quat_near_180_degrees_is_stable():
    for axis in np.eye(3):
        r = 2 * np.outer(axis, axis) - np.eye(3)  # rotation by π about `axis`
        q = frames.rotation_to_quat(r)
        np.testing.assert_allclose(frames.quat_to_rotation(q), r, atol=1e-12)


@given(angles, st.tuples(*[st.floats(-5, 5)] * 3))
def test_euler_rate_maps_are_inverse(euler, rates):
    body = frames.euler_rates_to_body_rates(euler, rates)
    np.testing.assert_allclose(frames.body_rates_to_euler_rates(euler, body), rates, atol=1e-6)


def test_body_rates_from_euler_rates_match_numeric_derivative():
    euler = np.array([0.3, -0.2, 1.1])
    rates = np.array([0.5, -0.4, 0.7])
    h = 1e-6
    r0 = frames.quat_to_rotation(frames.euler_to_quat(euler))
    r1 = frames.quat_to_rotation(frames.euler_to_quat(euler + h * rates))
    omega_hat = r0.T @ (r1 - r0) / h  # R^T Ṙ = [ω]x in the body frame
    omega = np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])
    np.testing.assert_allclose(frames.euler_rates_to_body_rates(euler, rates), omega, atol=1e-5)


T = np.diag([1.0, -1.0, -1.0])


@given(angles)
def test_boundary_quaternion_is_T_R_T(euler):
    q = frames.euler_to_quat(euler)
    r_ned_frd = frames.quat_to_rotation(frames.quat_nwu_flu_to_ned_frd(q))
    np.testing.assert_allclose(r_ned_frd, T @ frames.quat_to_rotation(q) @ T, atol=1e-12)
    np.testing.assert_allclose(frames.quat_ned_frd_to_nwu_flu(frames.quat_nwu_flu_to_ned_frd(q)), q)


@given(angles)
def test_boundary_euler_is_roll_minus_pitch_minus_yaw(euler):
    q_ned = frames.quat_nwu_flu_to_ned_frd(frames.euler_to_quat(euler))
    np.testing.assert_allclose(frames.quat_to_euler(q_ned), frames.euler_nwu_to_ned(euler), atol=1e-9)
    np.testing.assert_allclose(frames.euler_ned_to_nwu(frames.euler_nwu_to_ned(euler)), euler, atol=1e-12)


def test_concrete_directions():
    # 1 m north, 2 m west, 3 m up is 1 m north, 2 m west (−2 east), 3 m up (−3 down)
    np.testing.assert_allclose(frames.nwu_to_ned([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_allclose(frames.ned_to_nwu(frames.nwu_to_ned([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])
    # nose up is a negative pitch about +y (left) in FLU and a positive one about +y (right) in FRD
    nose_up_flu = frames.euler_to_quat([0.0, -0.2, 0.0])
    assert frames.quat_to_euler(frames.quat_nwu_flu_to_ned_frd(nose_up_flu))[1] == pytest.approx(0.2)
    # yaw to the west (counter-clockwise from above, +ψ in NWU) is −ψ in NED
    np.testing.assert_allclose(frames.euler_nwu_to_ned([0.0, 0.0, 0.5]), [0.0, 0.0, -0.5])
    # rates and the thrust axis: +z body FLU is −z FRD
    np.testing.assert_allclose(frames.flu_to_frd([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])


def test_vectorised_over_leading_axes():
    euler = np.random.default_rng(1).uniform(-1, 1, size=(4, 5, 3))
    q = frames.euler_to_quat(euler)
    assert q.shape == (4, 5, 4)
    assert frames.quat_to_rotation(q).shape == (4, 5, 3, 3)
    np.testing.assert_allclose(frames.quat_to_euler(q), euler, atol=1e-12)


def test_wrap_angle():
    np.testing.assert_allclose(frames.wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.1 - 2 * np.pi]),
                               [np.pi, np.pi, np.pi, 0.1], atol=1e-12)


def test_zero_quaternion_is_an_error():
    with pytest.raises(ValueError, match="zero quaternion"):
        frames.quat_normalize([0.0, 0.0, 0.0, 0.0])
