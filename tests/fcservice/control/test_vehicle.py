import dataclasses
import math

import numpy as np
import pytest

from fcservice.control.vehicle import NominalVehicle, VehicleParameterError


def test_defaults_are_the_thesis_values_and_limits():
    v = NominalVehicle()
    assert (v.mass, v.gravity, v.ixx, v.iyy, v.izz) == (0.65, 9.81, 7.5e-3, 7.5e-3, 1.3e-2)
    assert (v.rotor_inertia, v.arm, v.k_f, v.k_m) == (6.5e-5, 0.23, 3.1e-5, 7.5e-7)
    assert v.rotor_speed_max == 400.0
    assert v.tilt_max == pytest.approx(math.radians(35.0))


def test_derived_limits():
    v = NominalVehicle()
    assert v.thrust_max == pytest.approx(4 * 3.1e-5 * 400.0**2)  # 19.84 N
    assert v.thrust_min == pytest.approx(4 * 3.1e-5 * 40.0**2)
    np.testing.assert_allclose(
        v.torque_max, [0.23 * 3.1e-5 * 400.0**2, 0.23 * 3.1e-5 * 400.0**2, 2 * 7.5e-7 * 400.0**2]
    )
    assert v.hover_thrust == pytest.approx(0.65 * 9.81)
    # model.md: thrust/weight about 3.1, hover rotor speed about 226.8 rad/s
    assert v.thrust_max / v.hover_thrust == pytest.approx(3.11, abs=0.01)
    assert math.sqrt(v.hover_thrust / (4 * v.k_f)) == pytest.approx(226.8, abs=0.1)
    np.testing.assert_array_equal(v.inertia, [7.5e-3, 7.5e-3, 1.3e-2])


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        NominalVehicle().mass = 1.0


@pytest.mark.parametrize(
    "change",
    [
        {"mass": 0.0},
        {"mass": -1.0},
        {"ixx": float("nan")},
        {"arm": float("inf")},
        {"rotor_inertia": -1e-6},
        {"drag_coefficient": -0.1},
        {"rotor_speed_min": 400.0},
        {"rotor_speed_min": -1.0},
        {"tilt_max": 0.0},
        {"tilt_max": math.pi / 2},
        {"mass": 3.0},  # heavier than the rotors can lift
        {"k_f": "3.1e-5"},
        {"mass": True},
    ],
)
def test_invalid_parameters_raise_a_value_error(change):
    with pytest.raises(ValueError):
        NominalVehicle(**change)
    with pytest.raises(VehicleParameterError):
        NominalVehicle(**change)


def test_error_message_names_the_parameter():
    with pytest.raises(VehicleParameterError, match="tilt_max"):
        NominalVehicle(tilt_max=2.0)
