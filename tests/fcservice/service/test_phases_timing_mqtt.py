"""The pure pieces of the shell: flight phases, loop timing, MQTT helpers."""

from __future__ import annotations

import numpy as np
import pytest

from fcservice.guidance import phases
from fcservice.service.loop_timing import LoopTiming, record_tick
from fcservice.service.mqtt import BACKOFF_MAX_S, BrokerUrlError, backoff_delay, parse_broker_url


def test_transit_starts_and_ends_at_rest_and_follows_its_own_derivatives():
    transit = phases.transit(np.zeros(3), np.array([0.0, 0.0, 2.0]), 0.3, t_start=5.0)
    start, end = phases.phase_reference(transit, 5.0), phases.phase_reference(transit, 5.0 + transit.duration)
    np.testing.assert_allclose(start.position, 0.0)
    np.testing.assert_allclose(end.position, [0, 0, 2])
    np.testing.assert_allclose([start.velocity, end.velocity], 0.0, atol=1e-12)
    t = np.linspace(5.0, 5.0 + transit.duration, 2001)
    z = np.array([phases.phase_reference(transit, ti).position[2] for ti in t])
    vz = np.array([phases.phase_reference(transit, ti).velocity[2] for ti in t])
    np.testing.assert_allclose(np.gradient(z, t), vz, atol=2e-3)
    assert float(end.yaw) == 0.3


def test_descent_goes_below_ground_at_land_speed_then_stops():
    descend = phases.Descend((1.0, 2.0, 3.0), 0.0, t_start=10.0)
    ref = phases.phase_reference(descend, 11.0)
    assert ref.position[2] == pytest.approx(3.0 - phases.LAND_SPEED)
    late = phases.phase_reference(descend, 100.0)
    assert late.position[2] == -phases.LAND_BELOW_GROUND and late.velocity[2] == 0.0
    assert phases.phase_reference(phases.Idle(), 0.0) is None
    assert phases.phase_reference(phases.Hold(None), 0.0).is_attitude_only


def test_loop_timing_counts_late_ticks_on_the_loops_clock():
    timing = LoopTiming(nominal_period=0.004)
    for k, t in enumerate([0.0, 0.004, 0.008, 0.016, 0.020]):  # one state missed
        timing = record_tick(timing, t, wall_time=0.001 * k, compute_time=1e-4)
    assert timing.ticks == 5 and timing.late_ticks == 1
    assert timing.jitter_max == pytest.approx(0.004)
    assert timing.period_mean == pytest.approx(0.005)
    assert timing.wall_rate_hz == pytest.approx(1000.0)
    assert set(timing.summary()) >= {"late_ticks", "jitter_rms_ms", "compute_max_ms"}


def test_broker_urls_and_backoff():
    assert parse_broker_url("mqtt://broker:1884") == parse_broker_url("broker:1884")
    assert parse_broker_url("localhost").port == 1883
    for bad in ("http://x", "mqtt://:1883", "mqtt://x:notaport"):
        with pytest.raises(BrokerUrlError):
            parse_broker_url(bad)
    rng = np.random.default_rng(0)
    delays = [backoff_delay(n, rng) for n in range(12)]
    assert delays[0] < 0.5 and max(delays) <= 1.5 * BACKOFF_MAX_S
    assert len(set(delays[-3:])) == 3  # jittered, so reconnecting clients do not stampede
