"""The laws and the cascade run on the sample time they are given (issue 13, item 2).

Each `FlightController.update` integrates over the actual interval since the previous state (its
timestamps), bounded; the first over the nominal 1/rate_hz. So a controller built for 250 Hz
that is fed states at 100 Hz, or at jittery intervals, flies as well as the slower sampling
allows instead of running its integrators, filters and adaptation at the wrong speed.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.flight_harness import circle, fly

from fcservice.control import laws
from fcservice.control.cascade import INTERVAL_BOUNDS, INTERVAL_RESOLUTION, FlightController, step_interval
from fcservice.control.types import ControlInputError, Reference, VehicleState

NOMINAL = 1.0 / 250.0
HOVER = VehicleState(position=(0.0, 0.0, 2.0), velocity=np.zeros(3), quaternion=(1.0, 0.0, 0.0, 0.0),
                     body_rates=np.zeros(3))


def test_the_interval_is_the_time_between_states_rounded_and_bounded():
    assert step_interval(NOMINAL, None, 3.0) == NOMINAL  # the first step: nominal
    assert step_interval(NOMINAL, 1.0, 1.0 + NOMINAL) == NOMINAL  # exactly, despite the rounding of t
    assert step_interval(NOMINAL, 7 / 250, 8 / 250) == NOMINAL
    assert step_interval(NOMINAL, 1.0, 1.008) == 2 * NOMINAL  # 125 Hz
    assert abs(step_interval(NOMINAL, 1.0, 1.00437) - 0.00437) <= INTERVAL_RESOLUTION * NOMINAL / 2  # rounded
    assert step_interval(NOMINAL, 1.0, 2.0) == INTERVAL_BOUNDS[1] * NOMINAL  # a gap: bounded
    assert step_interval(NOMINAL, 1.0, 1.0 + 1e-6) == INTERVAL_BOUNDS[0] * NOMINAL  # a burst: bounded


@pytest.mark.parametrize("t_next", [0.5, 0.4])
def test_a_time_that_does_not_increase_is_a_clear_value_error(t_next):
    fc = FlightController(law="bc", output="torque")
    reference = Reference(position=(0.0, 0.0, 2.0))
    fc.update(0.5, HOVER, reference)
    with pytest.raises(ControlInputError, match="state time must increase") as raised:
        fc.update(t_next, HOVER, reference)
    assert isinstance(raised.value, ValueError)
    fc.update(0.5 + NOMINAL, HOVER, reference)  # the controller is still usable


def test_the_achieved_rate_is_reported_and_a_slow_stream_flagged():
    reference = Reference(position=(0.0, 0.0, 2.0))
    slow, jittery = FlightController(law="pid"), FlightController(law="pid")
    rng = np.random.default_rng(3)
    t_slow, t_jittery = 0.0, 0.0
    for _ in range(200):
        slow.update(t_slow, HOVER, reference)
        jittery.update(t_jittery, HOVER, reference)
        t_slow += 0.01
        t_jittery += NOMINAL * rng.uniform(0.5, 1.5)
    assert slow.achieved_rate_hz == pytest.approx(100.0, rel=1e-6)
    assert slow.rate_below_nominal
    assert jittery.achieved_rate_hz == pytest.approx(250.0, rel=0.15)
    assert not jittery.rate_below_nominal
    assert FlightController().achieved_rate_hz is None


def _jittered(rng: np.random.Generator):
    """Control periods of 2 to 6 ms (the 1 ms physics step's multiples), 4 ms on average."""
    return lambda k: float(rng.choice([0.002, 0.003, 0.004, 0.005, 0.006]))


@pytest.mark.parametrize("output", ["attitude", "torque"])
@pytest.mark.parametrize("law", laws.LAWS)
def test_a_250_hz_controller_fed_slower_or_jittery_states_tracks_as_well(law, output):
    """GIVEN the tuned law built for 250 Hz flying a 1 m circle (8 s period) on the plant
    WHEN  it is fed states at 250 Hz, at 100 Hz, and at jittery 2–6 ms intervals
    THEN  the slower and the jittery runs track within 1.5 times the 250 Hz run's RMSE."""
    reference, duration = circle(radius=1.0, period=8.0), 8.0
    rmse = {}
    for feed, kwargs in (("250 Hz", {}), ("100 Hz", {"rate_hz": 100.0}),
                         ("jittery", {"period": _jittered(np.random.default_rng(laws.law_id(law)))})):
        fc = FlightController(law=law, output=output, rate_hz=250.0)
        log = fly(fc, reference, duration, **kwargs)
        assert log.finite and log.t[-1] > duration - 0.1, f"{law} {output} at {feed} did not fly the circle"
        rmse[feed] = log.rmse()
    assert rmse["100 Hz"] <= 1.5 * rmse["250 Hz"], rmse
    assert rmse["jittery"] <= 1.5 * rmse["250 Hz"], rmse
