import math

import numpy as np
import pytest

from fcservice.guidance import hold_reference, reference_at
from plant.scenario import load_scenario


def test_iv_eight_reference_is_the_thesis_curve_with_analytic_derivatives():
    scenario = load_scenario("iv-eight")
    t = 23.4
    ref = reference_at(scenario, t)
    w = math.pi / 20
    np.testing.assert_allclose(ref.position, [math.cos(w * t), -math.sin(2 * w * t), 4.0])
    np.testing.assert_allclose(ref.velocity, [-w * math.sin(w * t), -2 * w * math.cos(2 * w * t), 0.0])
    np.testing.assert_allclose(ref.acceleration,
                               [-w * w * math.cos(w * t), 4 * w * w * math.sin(2 * w * t), 0.0])
    assert float(ref.yaw) == 0.5 and not ref.is_attitude_only


def test_iv_circle_jumps_at_10s_with_zero_derivatives_before():
    scenario = load_scenario("iv-circle")
    before, after = reference_at(scenario, 9.999), reference_at(scenario, 10.0)
    np.testing.assert_allclose(before.position, [0.0, 0.0, 2.0])
    np.testing.assert_allclose(before.velocity, 0.0)
    assert after.position[0] == pytest.approx(-1.0)


def test_gimbal_scenario_gives_an_attitude_reference():
    scenario = load_scenario("iii-sine-dist")
    t = 3.0
    ref = reference_at(scenario, t)
    w = 2 * math.pi * 0.0955
    assert ref.is_attitude_only
    np.testing.assert_allclose(ref.attitude, np.full(3, math.sin(w * t)))
    np.testing.assert_allclose(ref.attitude_rate, np.full(3, w * math.cos(w * t)))


def test_batch_of_times_gives_a_batched_reference():
    times = np.linspace(0.0, 60.0, 7)
    ref = reference_at(load_scenario("iv-ramp"), times)
    assert ref.batch_shape == (7,)
    np.testing.assert_allclose(ref.position[:, 2], 0.05 * (times + 2.0))


def test_hold_reference_is_at_rest():
    ref = hold_reference([1.0, 2.0, 3.0], yaw=0.2)
    np.testing.assert_allclose(ref.velocity, 0.0)
    assert float(ref.yaw) == 0.2
