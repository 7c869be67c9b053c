import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcservice.control.attitude import (
    TiltLimitError,
    attitude_to_virtual_inputs,
    clip_thrust,
    normalised_thrust,
    virtual_inputs_to_attitude,
)
from fcservice.control.vehicle import NominalVehicle

V = NominalVehicle()
TILT = V.tilt_max
MARGIN = 1e-9  # relative: an angle this close to the limit may round either way

inside = st.floats(-TILT * (1 - MARGIN), TILT * (1 - MARGIN))
yaws = st.floats(-math.pi, math.pi)
thrusts = st.floats(V.thrust_min, V.thrust_max)


def _body_z_in_world(roll, pitch, yaw):
    """Third column of Rz(yaw) Ry(pitch) Rx(roll), built independently of the module."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return (rz @ ry @ rx)[:, 2]


@settings(max_examples=200, deadline=None)
@given(inside, inside, st.floats(-10.0, 10.0))
def test_forward_map_is_the_body_z_axis(roll, pitch, yaw):
    mu_x, mu_y = attitude_to_virtual_inputs(roll, pitch, yaw)
    z = _body_z_in_world(roll, pitch, yaw)
    assert mu_x == pytest.approx(z[0], abs=1e-12)
    assert mu_y == pytest.approx(z[1], abs=1e-12)


@settings(max_examples=300, deadline=None)
@given(inside, inside, yaws, thrusts)
def test_round_trip_inside_the_tilt_limit(roll, pitch, yaw, u_z):
    mu_x, mu_y = attitude_to_virtual_inputs(roll, pitch, yaw)
    roll_d, pitch_d, clipped = virtual_inputs_to_attitude(mu_x * u_z, mu_y * u_z, u_z, yaw, TILT)
    assert not clipped
    assert roll_d == pytest.approx(roll, abs=1e-9)
    assert pitch_d == pytest.approx(pitch, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([-1.0, 1.0]), st.sampled_from(["roll", "pitch"]), inside, yaws)
def test_clipping_engages_exactly_at_the_limit(sign, which, other, yaw):
    u_z = V.hover_thrust
    for factor, expect_clip in ((1 - 1e-6, False), (1 + 1e-6, True), (1.5, True)):
        angle = sign * TILT * factor
        roll, pitch = (angle, other) if which == "roll" else (other, angle)
        if which == "pitch" and expect_clip:
            roll = 0.0  # keep the roll clip out of the picture
        mu_x, mu_y = attitude_to_virtual_inputs(roll, pitch, yaw)
        roll_d, pitch_d, clipped = virtual_inputs_to_attitude(mu_x * u_z, mu_y * u_z, u_z, yaw, TILT)
        assert bool(clipped) is expect_clip
        limited = roll_d if which == "roll" else pitch_d
        if expect_clip:
            assert limited == pytest.approx(sign * TILT, abs=1e-12)
        else:
            assert limited == pytest.approx(angle, abs=1e-9)


def test_vectorised_and_reports_per_element():
    roll = np.array([0.1, 0.9, -0.2])
    pitch = np.array([-0.3, 0.0, 0.2])
    yaw = np.array([0.0, 2.0, -3.0])
    mu_x, mu_y = attitude_to_virtual_inputs(roll, pitch, yaw)
    roll_d, pitch_d, clipped = virtual_inputs_to_attitude(mu_x * 6.0, mu_y * 6.0, 6.0, yaw, TILT)
    np.testing.assert_array_equal(clipped, [False, True, False])
    np.testing.assert_allclose(roll_d[[0, 2]], roll[[0, 2]])
    assert roll_d[1] == pytest.approx(TILT)
    assert roll_d.shape == pitch_d.shape == clipped.shape == (3,)


def test_no_positive_thrust_saturates_towards_the_request():
    roll_d, pitch_d, clipped = virtual_inputs_to_attitude(
        np.array([1.0, 0.0]), np.array([0.0, 0.0]), np.array([-2.0, 0.0]), 0.0, TILT
    )
    np.testing.assert_allclose(pitch_d, [TILT, 0.0])  # +x force at yaw 0 is nose down (+pitch)
    np.testing.assert_allclose(roll_d, [0.0, 0.0])
    np.testing.assert_array_equal(clipped, [True, False])


finite = st.floats(-1e300, 1e300, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(finite, finite, finite, st.floats(-1e6, 1e6), st.floats(0.01, 1.5))
def test_no_nan_or_inf_for_finite_input(u_x, u_y, u_z, yaw, tilt):
    roll_d, pitch_d, _ = virtual_inputs_to_attitude(u_x, u_y, u_z, yaw, tilt)
    assert np.isfinite(roll_d) and np.isfinite(pitch_d)
    assert abs(roll_d) <= tilt + 1e-12 and abs(pitch_d) <= tilt + 1e-12


@pytest.mark.parametrize("tilt", [0.0, -0.1, math.pi / 2, float("nan")])
def test_bad_tilt_limit(tilt):
    with pytest.raises(TiltLimitError, match="tilt_max"):
        virtual_inputs_to_attitude(1.0, 0.0, 5.0, 0.0, tilt)


def test_thrust_clip_and_normalisation():
    u = np.array([-1.0, 0.0, 5.0, 19.84, 25.0])
    clipped_u, clipped = clip_thrust(u, V)
    np.testing.assert_allclose(clipped_u, [V.thrust_min, V.thrust_min, 5.0, V.thrust_max, V.thrust_max])
    np.testing.assert_array_equal(clipped, [True, True, False, False, True])
    norm = normalised_thrust(clipped_u, V)
    np.testing.assert_allclose(norm, clipped_u / 19.84)
    assert np.all((norm >= 0) & (norm <= 1))
    assert normalised_thrust(V.hover_thrust, V) == pytest.approx(6.3765 / 19.84)
