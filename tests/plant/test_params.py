import math

import numpy as np
import pytest

from plant.params import ParameterError, VehicleParams


def test_defaults_are_table_iii_1_and_our_choices():
    p = VehicleParams()
    assert (p.mass, p.gravity, p.ixx, p.iyy, p.izz) == (0.65, 9.81, 7.5e-3, 7.5e-3, 1.3e-2)
    assert (p.rotor_inertia, p.arm_length) == (6.5e-5, 0.23)
    assert (p.thrust_coefficient, p.torque_coefficient) == (3.1e-5, 7.5e-7)
    assert (p.rotor_speed_max, p.idle_rotor_speed, p.motor_time_constant) == (400.0, 40.0, 0.02)
    assert p.drag_coefficient == 0.0 and p.rotor_efficiency == (1.0, 1.0, 1.0, 1.0)


def test_hover_speed_carries_the_weight():
    p = VehicleParams()
    assert p.hover_rotor_speed == pytest.approx(226.8, abs=0.05)   # model.md
    assert 4 * p.thrust_coefficient * p.hover_rotor_speed**2 == pytest.approx(p.mass * p.gravity)


def test_thrust_and_torque_limits():
    p = VehicleParams()
    assert p.thrust_max == pytest.approx(4 * 3.1e-5 * 400.0**2)
    assert p.thrust_max / p.weight == pytest.approx(3.1, abs=0.02)   # model.md: T/W ≈ 3.1
    f_max = 3.1e-5 * 400.0**2
    np.testing.assert_allclose(p.torque_max, [0.23 * f_max, 0.23 * f_max, 2 * 7.5e-7 * 400.0**2])


@pytest.mark.parametrize("field, value", [
    ("mass", 0.0), ("mass", -1.0), ("ixx", 0.0), ("izz", -1e-3), ("arm_length", 0.0),
    ("thrust_coefficient", 0.0), ("rotor_speed_max", -5.0), ("motor_time_constant", 0.0),
    ("mass", math.nan), ("gravity", math.inf), ("rotor_inertia", -1e-6),
    ("drag_coefficient", -0.1), ("idle_fraction", 1.0), ("idle_fraction", -0.1),
    ("rotor_efficiency", (1.0, 1.0, 1.0)), ("rotor_efficiency", (1.0, -0.5, 1.0, 1.0)),
    ("rotor_efficiency", (1.0, math.nan, 1.0, 1.0)),
])
def test_unphysical_values_are_refused_with_the_name_in_the_message(field, value):
    with pytest.raises(ParameterError) as excinfo:
        VehicleParams(**{field: value})
    assert isinstance(excinfo.value, ValueError)
    assert field in str(excinfo.value)


def test_scaled_multiplies_and_leaves_the_original_alone():
    p = VehicleParams()
    q = p.scaled(mass=2.0, ixx=1.3, izz=1.5, rotor_efficiency=(1.0, 0.5, 1.0, 1.0))
    assert (q.mass, q.ixx, q.iyy, q.izz) == pytest.approx((1.3, 7.5e-3 * 1.3, 7.5e-3, 1.3e-2 * 1.5))
    assert q.rotor_efficiency == (1.0, 0.5, 1.0, 1.0)
    assert q.hover_rotor_speed == pytest.approx(p.hover_rotor_speed * math.sqrt(2.0))
    assert p == VehicleParams()
    assert q.scaled(rotor_efficiency=(1.0, 0.5, 1.0, 1.0)).rotor_efficiency[1] == 0.25
    with pytest.raises(ParameterError):
        p.scaled(rotor_efficiency=(1.0, 1.0))
    with pytest.raises(ParameterError):
        p.scaled(mass=-1.0)


def test_params_are_frozen_and_hashable():
    p = VehicleParams()
    with pytest.raises(AttributeError):
        p.mass = 1.0  # type: ignore[misc]
    assert hash(p) == hash(VehicleParams())
