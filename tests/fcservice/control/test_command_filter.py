import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcservice.control.command_filter import (
    CommandFilter,
    CommandFilterParameterError,
    initial_state,
    step,
)


def _run(command_filter, y0, commands):
    state = initial_state(command_filter, y0)
    outputs = []
    for u in commands:
        state, out = step(command_filter, state, u)
        outputs.append(out)
    return outputs


def test_step_response_is_the_continuous_one_at_the_samples():
    wn, zeta, dt = 12.0, 0.6, 1 / 250
    outputs = _run(CommandFilter(wn, zeta, dt), 0.0, np.ones(300))
    t = dt * np.arange(1, 301)
    wd = wn * math.sqrt(1 - zeta**2)
    decay = np.exp(-zeta * wn * t)
    y = 1 - decay * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    y_dot = decay * wn / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    np.testing.assert_allclose([o.value for o in outputs], y, atol=1e-12)
    np.testing.assert_allclose([o.rate for o in outputs], y_dot, atol=1e-10)
    mean_y_ddot = np.diff(np.concatenate([[0.0], y_dot])) / dt
    np.testing.assert_allclose([o.acceleration for o in outputs], mean_y_ddot, atol=1e-7)
    # ... which is the continuous acceleration half a step earlier, to O(dt^2)
    t_mid = t - dt / 2
    y_mid = 1 - np.exp(-zeta * wn * t_mid) * (
        np.cos(wd * t_mid) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t_mid)
    )
    y_dot_mid = np.exp(-zeta * wn * t_mid) * wn / math.sqrt(1 - zeta**2) * np.sin(wd * t_mid)
    y_ddot_mid = wn**2 * (1 - y_mid) - 2 * zeta * wn * y_dot_mid
    np.testing.assert_allclose([o.acceleration for o in outputs], y_ddot_mid, atol=0.02 * wn**2 * dt)


def test_tracks_a_sine_with_its_derivatives_after_the_transient():
    wn, zeta, dt, w = 60.0, 1.0, 1 / 250, 0.8
    t = dt * np.arange(1, 2501)
    outputs = _run(CommandFilter(wn, zeta, dt), 0.0, np.sin(w * t))
    late = slice(1500, None)
    # a 60 rad/s filter on a 0.8 rad/s signal: lag 2 zeta w / wn ~ 27 ms, so a few % errors
    np.testing.assert_allclose([o.value for o in outputs][late], np.sin(w * t[late]), atol=0.03)
    np.testing.assert_allclose([o.rate for o in outputs][late], w * np.cos(w * t[late]), atol=0.03)
    np.testing.assert_allclose(
        [o.acceleration for o in outputs][late], -(w**2) * np.sin(w * t[late]), atol=0.03
    )


def test_starts_from_the_current_value_without_a_step():
    outputs = _run(CommandFilter(20.0, 0.7, 0.004), np.array([0.3, -0.1]), [np.array([0.3, -0.1])] * 50)
    for o in outputs:
        np.testing.assert_allclose(o.value, [0.3, -0.1], atol=1e-15)
        np.testing.assert_allclose(o.rate, 0.0, atol=1e-13)
        np.testing.assert_allclose(o.acceleration, 0.0, atol=1e-11)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.1, 1e4), st.floats(0.05, 5.0), st.floats(1e-4, 10.0))
def test_stable_at_any_step(wn, zeta, dt):
    command_filter = CommandFilter(wn, zeta, dt)
    assert np.max(np.abs(np.linalg.eigvals(command_filter.transition))) < 1.0
    outputs = _run(command_filter, 0.0, np.ones(400))
    assert all(np.isfinite(o.value) and np.isfinite(o.acceleration) for o in outputs)
    assert abs(outputs[-1].value) < 3.0  # bounded: at most the second-order overshoot


def test_vectorised_per_subsystem_parameters():
    command_filter = CommandFilter(np.array([5.0, 20.0]), np.array([0.7, 1.0]), 0.004)
    commands = np.ones((200, 3, 2))  # batch of 3 runs, 2 subsystems
    outputs = _run(command_filter, np.zeros((3, 2)), commands)
    single = _run(CommandFilter(20.0, 1.0, 0.004), 0.0, np.ones(200))
    assert outputs[-1].value.shape == (3, 2)
    np.testing.assert_allclose([o.value[1, 1] for o in outputs], [o.value for o in single])


def test_rate_limit_clips_and_reports():
    outputs = _run(CommandFilter(30.0, 0.8, 0.004, rate_max=2.0), 0.0, np.ones(500))
    rates = np.array([o.rate for o in outputs])
    limited = np.array([o.rate_limited for o in outputs])
    assert np.all(np.abs(rates) <= 2.0)
    assert limited.any() and not limited[-1]
    assert outputs[-1].value == pytest.approx(1.0, abs=1e-3)
    assert not any(o.rate_limited for o in _run(CommandFilter(30.0, 0.8, 0.004), 0.0, np.ones(50)))


@pytest.mark.parametrize(
    "args",
    [(0.0, 0.7, 0.004), (10.0, 0.0, 0.004), (10.0, 0.7, 0.0), (np.nan, 0.7, 0.004), (10.0, 0.7, 0.004, -1.0)],
)
def test_bad_parameters(args):
    with pytest.raises(CommandFilterParameterError):
        CommandFilter(*args)
