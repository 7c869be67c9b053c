"""Fractional operators against exact responses (`controllers.md`, "Fractional operators").

The sine reference is the exact Caputo / Riemann-Liouville response of sin(w t) started at
t = 0: the steady state w^alpha sin(w t + alpha pi/2) minus the tail integral over the
missing past, evaluated with QUADPACK's Fourier-integral routine (QAWF).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.integrate import quad
from scipy.special import gamma

from fcservice.control.fractional import (
    DEFAULT_BAND,
    FractionalParameterError,
    GrunwaldLetnikov,
    dc_gain,
    grunwald_letnikov_weights,
    initial_state,
    oustaloup,
    step,
)

DT = 1 / 250
ALPHAS = np.array([0.3, -0.1])  # the thesis's q and -r
TOLERANCE = 0.02  # of the reference's peak


def _run(operator, samples, x0=None):
    """Feed samples (T, ...) through the operator; returns its outputs (T, ...)."""
    state = initial_state(operator, np.zeros(samples.shape[1:]) if x0 is None else x0)
    out = np.empty(samples.shape[:1] + np.broadcast_shapes(samples.shape[1:], operator.alpha.shape))
    for i, x in enumerate(samples):
        state, out[i] = step(operator, state, x)
    return out


def _exact_power(alpha, k, t):
    return gamma(k + 1) / gamma(k + 1 - alpha) * t ** (k - alpha)


def _exact_sine(alpha, w, t):
    """D^alpha of sin(w t) 1(t) at times t > 0 (Caputo for alpha > 0, RL integral below 0)."""
    out = []
    for ti in t:
        if alpha > 0:  # (1/Gamma(1-a)) int_0^t (t-s)^-a w cos(w s) ds
            power, scale = -alpha, w / gamma(1 - alpha)
            tail_c = quad(lambda u: u**power, ti, np.inf, weight="cos", wvar=w)[0]
            tail_s = quad(lambda u: u**power, ti, np.inf, weight="sin", wvar=w)[0]
            tail = scale * (math.cos(w * ti) * tail_c + math.sin(w * ti) * tail_s)
        else:  # (1/Gamma(r)) int_0^t (t-s)^(r-1) sin(w s) ds, r = -alpha
            power, scale = -alpha - 1, 1 / gamma(-alpha)
            tail_c = quad(lambda u: u**power, ti, np.inf, weight="cos", wvar=w)[0]
            tail_s = quad(lambda u: u**power, ti, np.inf, weight="sin", wvar=w)[0]
            tail = scale * (math.sin(w * ti) * tail_c - math.cos(w * ti) * tail_s)
        out.append(w**alpha * math.sin(w * ti + alpha * math.pi / 2) - tail)
    return np.array(out)


def test_exact_sine_reference_agrees_with_direct_quadrature():
    for alpha in ALPHAS:
        for w, ti in ((0.1, 3.0), (2.0, 17.3), (10.0, 0.7)):
            if alpha > 0:
                g, beta = (lambda u: w * np.cos(w * (ti - u))), -alpha
            else:
                g, beta = (lambda u: np.sin(w * (ti - u))), -alpha - 1
            direct = quad(g, 0, ti, weight="alg", wvar=(beta, 0), limit=500)[0] / gamma(beta + 1)
            assert _exact_sine(alpha, w, [ti])[0] == pytest.approx(direct, abs=1e-8)


@pytest.mark.parametrize("k", [1, 2])
def test_oustaloup_default_on_powers_of_t(k):
    t = DT * np.arange(1, int(20.0 / DT) + 1)
    y = _run(oustaloup(ALPHAS, DT), np.repeat((t**k)[:, None], 2, axis=1))
    window = t >= 1.0
    for j, alpha in enumerate(ALPHAS):
        exact = _exact_power(alpha, k, t[window])
        error = np.max(np.abs(y[window, j] - exact)) / np.max(np.abs(exact))
        assert error < TOLERANCE, f"D^{alpha} t^{k}: {100 * error:.2f} % of peak"


OMEGAS = np.logspace(-1, 1, 9)  # 0.1 .. 10 rad/s


def _sine_errors(band, order=3):
    """Worst error / peak per (omega, alpha) over t >= 1 s, three periods of the slowest sine."""
    t = DT * np.arange(1, int(3 * 2 * math.pi / OMEGAS.min() / DT) + 1)
    samples = np.sin(OMEGAS[None, :, None] * t[:, None, None]) * np.ones(2)
    y = _run(oustaloup(ALPHAS, DT, band, order), samples)
    errors = np.empty((OMEGAS.size, 2))
    for i, w in enumerate(OMEGAS):
        idx = np.unique(np.geomspace(int(1.0 / DT), t.size - 1, 100).astype(int))
        for j, alpha in enumerate(ALPHAS):
            exact = _exact_sine(alpha, w, t[idx])
            errors[i, j] = np.max(np.abs(y[idx, i, j] - exact)) / np.max(np.abs(exact))
    return errors, t, y


@pytest.fixture(scope="module")
def default_sine_run():
    return _sine_errors(None)


def test_oustaloup_default_on_sines_from_0_1_to_10_rad_s(default_sine_run):
    errors, _, _ = default_sine_run
    report = ", ".join(
        f"w={w:.2f}: {100 * e[0]:.2f}/{100 * e[1]:.2f} %" for w, e in zip(OMEGAS, errors)
    )
    assert np.all(errors < TOLERANCE), report
    # measured at the time of writing: q = 0.3 worst 1.5 % (at 10 rad/s), r = 0.1 worst 0.6 %
    assert errors[:, 0].max() > errors[:, 1].max()


def test_oustaloup_reaches_the_analytic_steady_state(default_sine_run):
    _, t, y = default_sine_run
    late = t > t[-1] - 2 * math.pi  # the last 2 pi seconds: w = 1 transient < 1e-3
    i = int(np.argmin(np.abs(OMEGAS - 1.0)))
    for j, alpha in enumerate(ALPHAS):
        steady = np.sin(t[late] + alpha * math.pi / 2)
        assert np.max(np.abs(y[late, i, j] - steady)) < TOLERANCE


def test_where_the_2_percent_bound_fails_a_narrower_band():
    """Why the default reaches 300 rad/s: with w_h = 100 the bound fails near 10 rad/s."""
    errors, _, _ = _sine_errors((1e-3, 100.0))
    assert errors[-1, 0] > TOLERANCE  # q = 0.3 at 10 rad/s: about 2.4 %
    assert np.all(errors[:5] < TOLERANCE)  # 0.1..1 rad/s still fine


def test_default_band_and_its_lowering_at_slow_rates():
    assert oustaloup(0.3, DT).band == DEFAULT_BAND
    slow = oustaloup(0.3, 1 / 100)
    assert slow.band[1] == pytest.approx(120.0) and slow.band[1] < 2 * 100
    with pytest.raises(FractionalParameterError, match="2/dt"):
        oustaloup(0.3, 1 / 100, band=(1e-3, 300.0))


def test_finite_dc_gain_is_w_b_to_the_alpha():
    op = oustaloup(ALPHAS, DT)
    np.testing.assert_allclose(dc_gain(op), DEFAULT_BAND[0] ** ALPHAS, rtol=1e-9)
    assert dc_gain(op)[1] == pytest.approx(2.0, rel=0.01)  # D^-0.1 of a constant saturates at 2x


@pytest.mark.parametrize("make", [lambda a: oustaloup(a, DT), lambda a: GrunwaldLetnikov(a, DT)])
def test_caputo_start_from_the_current_signal_is_bumpless(make):
    op = make(ALPHAS)
    x0 = np.array([2.5, -1.0])
    constant = _run(op, np.tile(x0, (300, 1)), x0=x0)
    np.testing.assert_array_equal(constant, 0.0)
    t = DT * np.arange(1, 301)
    ramp = t[:, None] * np.array([1.0, 3.0])
    np.testing.assert_allclose(_run(op, ramp + x0, x0=x0), _run(op, ramp), atol=1e-12)


def test_alpha_zero_is_the_identity_on_the_shifted_signal():
    x = np.sin(np.arange(50.0))[:, None]
    identity = _run(oustaloup(np.array([0.0]), DT), x, x0=np.array([0.2]))
    np.testing.assert_allclose(identity, x - 0.2, atol=1e-12)


def test_oustaloup_state_is_fixed_size():
    op = oustaloup(ALPHAS, DT)
    state = initial_state(op, np.zeros((3, 2)))
    for _ in range(100):
        state, _ = step(op, state, np.ones((3, 2)))
    assert state.sections.shape == (3, 2, 2 * 3 + 2)  # O(1) per sample: the last sample of 2N + 1 sections


def test_vectorised_with_per_subsystem_orders():
    rng = np.random.default_rng(6)
    x = np.cumsum(rng.normal(size=(200, 4, 2)), axis=0) * DT
    both = _run(oustaloup(ALPHAS, DT), x)
    for j, alpha in enumerate(ALPHAS):
        single = _run(oustaloup(alpha, DT), x[:, :, j])
        np.testing.assert_allclose(both[:, :, j], single, atol=1e-12)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("k", [1, 2])
def test_grunwald_letnikov_converges_first_order(alpha, k):
    errors = []
    for h in (0.04, 0.02, 0.01, 0.005):
        t = h * np.arange(1, int(round(2.0 / h)) + 1)
        y = _run(GrunwaldLetnikov(np.array([alpha]), h), (t**k)[:, None])[:, 0]
        window = t >= 1.0
        errors.append(np.max(np.abs(y[window] - _exact_power(alpha, k, t[window]))))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.05)  # halving h halves the error: O(h)
    assert errors[-1] < 0.01


def test_grunwald_letnikov_memory():
    t = DT * np.arange(1, 401)
    x = (t**2)[:, None]
    full = _run(GrunwaldLetnikov(np.array([0.3]), DT), x)
    np.testing.assert_allclose(_run(GrunwaldLetnikov(np.array([0.3]), DT, memory=400), x), full)
    short = _run(GrunwaldLetnikov(np.array([0.3]), DT, memory=50), x)
    # the short-memory principle: a truncated sum is only accurate while t <= L h
    np.testing.assert_allclose(short[:50], full[:50])
    assert np.max(np.abs(short - full)) > 0.1 * np.max(np.abs(full))
    np.testing.assert_allclose(grunwald_letnikov_weights(np.array(0.5), 4), [1, -0.5, -0.125, -0.0625])


@settings(max_examples=50, deadline=None)
@given(arrays(float, (40, 2), elements=st.floats(-1e100, 1e100, allow_nan=False)))
def test_no_nan_or_inf_for_finite_input(samples):
    for op in (oustaloup(ALPHAS, DT), GrunwaldLetnikov(ALPHAS, DT, memory=10)):
        assert np.all(np.isfinite(_run(op, samples)))


@pytest.mark.parametrize(
    "build",
    [
        lambda: oustaloup(1.0, DT),
        lambda: oustaloup(np.nan, DT),
        lambda: oustaloup(0.3, 0.0),
        lambda: oustaloup(0.3, DT, band=(10.0, 1.0)),
        lambda: oustaloup(0.3, DT, band=(0.0, 100.0)),
        lambda: oustaloup(0.3, DT, band=(1e-3, 500.0)),
        lambda: oustaloup(0.3, DT, order=0),
        lambda: GrunwaldLetnikov(-1.0, DT),
        lambda: GrunwaldLetnikov(0.3, DT, memory=0),
    ],
)
def test_bad_parameters(build):
    with pytest.raises(FractionalParameterError):
        build()


def test_large_batches_give_what_each_run_gives_alone():
    # a batch of runs is one kernel call over all of them: each run must still be independent
    rng = np.random.default_rng(11)
    runs = 1500
    x = np.cumsum(rng.normal(size=(30, runs, 2)), axis=0) * DT
    op = oustaloup(ALPHAS, DT)
    batched = _run(op, x)
    for run in (0, runs // 2, runs - 1):
        np.testing.assert_allclose(batched[:, run], _run(op, x[:, run]), rtol=1e-12, atol=1e-15)
