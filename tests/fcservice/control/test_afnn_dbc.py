"""AFNN-DBC (III.11, III.21–III.30)."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.siso_loop import DT, SINE, SINE_INERTIA, STEP, STEP_INERTIA, Case, no_disturbance, random_inputs, simulate, sine_reference, stack_gains

from fcservice.control import afnn_dbc
from fcservice.control.fuzzy import MembershipFunctions, product_basis
from fcservice.control.subsystems import SubsystemInputs


def _inputs(**overrides):
    values = dict(x1=[0.3], x2=[-0.5], yd=[1.0], yd_dot=[0.25], yd_ddot=[-0.4], f_nominal=[1.2], g_nominal=[30.0])
    values.update(overrides)
    return SubsystemInputs(**values)


def test_basis_is_25_fuzzy_rules_then_5_rbf_nodes():
    gains = afnn_dbc.Gains.thesis()
    inputs = random_inputs(np.random.default_rng(2), (4, 6), 2.0)
    phi = afnn_dbc.basis(gains, inputs)
    assert phi.shape == (4, 6, 30)
    sets = MembershipFunctions.thesis()
    np.testing.assert_allclose(phi[..., :25], product_basis(sets, inputs.x1, sets, inputs.x2))
    np.testing.assert_allclose(phi[..., :25].sum(axis=-1), 1.0)
    # an input on a node's centre c·(1,1,1,1,1) fires that node fully and, at width 0.03, no other
    on_centre = SubsystemInputs(*([np.array([1.5])] * 5), np.zeros(1), np.ones(1))
    np.testing.assert_allclose(afnn_dbc.basis(gains.select([0]), on_centre)[0, 25:], [0, 0, 0, 1, 0], atol=1e-12)


def test_step_is_the_equation_by_hand():
    gains = replace(afnn_dbc.Gains.thesis(), nominal_feedforward=0.25).select(["pitch"])
    inputs = _inputs()
    phi2 = np.sum(afnn_dbc.basis(gains, inputs) ** 2)
    state = afnn_dbc.State(pi_hat=np.array([2e-6]))
    new_state, u, diagnostics = afnn_dbc.step(gains, state, inputs, DT)
    lambda1, lambda2, gamma, tau, sigma = 0.9, 0.6, 1.0, 0.0017, 1.0
    e1, e1_dot = 0.7, 0.75
    e2 = -0.5 - (0.25 + lambda1 * e1)
    model = (-1.2 + e1 + -0.4 + lambda1 * e1_dot) / 30.0
    expected_u = -lambda2 * e2 - e2 * 2e-6 * phi2 / (2 * tau**2) + 0.25 * model
    assert u[0] == pytest.approx(expected_u, rel=1e-12)
    expected_pi = 2e-6 + DT * (gamma / (2 * tau**2) * e2**2 * phi2 - gamma * sigma * 2e-6)
    assert new_state.pi_hat[0] == pytest.approx(expected_pi, rel=1e-12)
    assert diagnostics.robust_gain[0] == pytest.approx(2e-6 * phi2 / (2 * tau**2))


def test_tuned_without_pi_is_backstepping_on_the_nominal_model():
    """ν = 1 and π̂ = 0: U = G⁻¹(−F + e1 − λ2 G e2 + Q̇), BC with Č = λ2 G (III.19)."""
    gains = afnn_dbc.Gains.tuned()
    inputs = random_inputs(np.random.default_rng(4), (3, 6), 1.0)
    _, u, _ = afnn_dbc.step(gains, afnn_dbc.State(np.zeros((3, 6))), inputs, DT)
    e1 = inputs.e1
    e2 = inputs.x2 - inputs.yd_dot - gains.lambda1 * e1
    q_dot = inputs.yd_ddot + gains.lambda1 * inputs.e1_dot
    expected = (-inputs.f_nominal + e1 - gains.lambda2 * inputs.g_nominal * e2 + q_dot) / inputs.g_nominal
    np.testing.assert_allclose(u, expected, rtol=1e-12, atol=1e-12)


def test_pi_max_guard_and_sigma_modification():
    gains = afnn_dbc.Gains.tuned().select(["roll"])
    far = _inputs(x1=[-3.0])  # large e2: π̂ wants to jump
    state, _, diagnostics = afnn_dbc.step(gains, afnn_dbc.State(np.zeros(1)), far, DT)
    assert state.pi_hat[0] == pytest.approx(gains.pi_max[0]) and diagnostics.pi_clipped[0]
    # on the reference (e1 = e2 = 0) only the leakage −γσπ̂ acts
    on_track = SubsystemInputs(*([np.zeros(1)] * 5), np.zeros(1), np.full(1, 30.0))
    later, _, _ = afnn_dbc.step(gains, state, on_track, DT)
    assert later.pi_hat[0] == pytest.approx(state.pi_hat[0] * (1 - DT * gains.gamma[0] * gains.sigma[0]))
    with pytest.raises(ValueError, match="tau"):
        replace(afnn_dbc.Gains.thesis(), tau=0.0)


def test_initial_state_starts_the_estimate_at_pi_initial():
    gains = replace(afnn_dbc.Gains.tuned(), pi_initial=0.01)
    state = afnn_dbc.initial_state(gains, random_inputs(np.random.default_rng(1), (2, 6), 1.0), np.ones((2, 6)))
    np.testing.assert_array_equal(state.pi_hat, np.full((2, 6), 0.01))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-6, 1.0, 1e3, 1e6]), tuned=st.booleans())
def test_finite_inputs_give_finite_outputs(seed, scale, tuned):
    rng = np.random.default_rng(seed)
    gains = afnn_dbc.Gains.tuned() if tuned else afnn_dbc.Gains.thesis()
    state = afnn_dbc.initial_state(gains, random_inputs(rng, (2, 6), scale), np.zeros((2, 6)))
    for _ in range(5):
        state, u, diagnostics = afnn_dbc.step(gains, state, random_inputs(rng, (2, 6), scale), DT)
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(state.pi_hat))
        assert np.all(np.isfinite(diagnostics.robust_gain))


NOISY = 6  # batch index of the noisy, unguarded case in `runs`


@pytest.fixture(scope="module")
def runs():
    tuned = afnn_dbc.Gains.tuned()
    parent = replace(tuned, gamma=1e-300)  # π̂ ≡ 0: the law without its adaptive term
    unguarded = replace(tuned, pi_max=1e300)  # σ-modification alone
    thesis = replace(afnn_dbc.Gains.thesis(), pi_max=1e300)  # no guard, as in the thesis
    noisy = Case(sine_reference, no_disturbance, noise_std=0.01)
    return simulate(
        afnn_dbc,
        stack_gains(thesis, thesis, tuned, tuned, parent, parent, unguarded),
        [STEP, SINE, STEP_INERTIA, SINE_INERTIA, STEP_INERTIA, SINE_INERTIA, noisy],
    )


def test_thesis_preset_is_unstable_at_250_hz(runs):
    """τ = 0.0017 makes 1/(2τ²) ≈ 1.7e5: one sample of III.30 at the 1 rad step puts π̂ two
    orders above the discrete-time limit of the e2 loop, and both chapter III cases diverge
    within the first 0.1 s (a continuous-time simulation hides this)."""
    assert np.all(runs.diverged[:2])
    gains = afnn_dbc.Gains.thesis().select(slice(3, 6))
    inputs = SubsystemInputs(np.zeros(3), np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3), np.zeros(3), np.array([30.67, 30.67, 76.9]))
    state, _, _ = afnn_dbc.step(gains, afnn_dbc.State(np.zeros(3)), inputs, DT)
    phi2 = np.sum(afnn_dbc.basis(gains, inputs) ** 2, axis=-1)
    assert np.all(state.pi_hat > 100 * afnn_dbc.stable_pi_max(gains, inputs.g_nominal, phi2, DT))


def test_tuned_preset_tracks_and_beats_pi_zero_under_inertia_error(runs):
    """With ΔI = +30 % (iii-step: with the 6 rad/s² step, 20 < t < 40; sine: 3 sin(6t) after
    20 s, +30 % throughout) the adaptive gain lowers the RMSE after 5 s by 11–24 %:
    measured roll 0.039 → 0.030 rad (step), 0.0127 → 0.0102 rad (sine); yaw 0.22 → 0.17,
    0.035 → 0.031. The gain is small because pi_max, which keeps the cascade stable on the
    plant, caps the extra feedback at 1.9 λ2 ΦᵀΦ (``Gains.tuned``); the law has no integral
    action, so a constant disturbance is reduced, never removed."""
    assert not np.any(runs.diverged[2:])
    rmse = runs.rmse(t_from=5.0)
    assert np.all(rmse[2:4, :2] < 0.04)
    assert np.all(rmse[2:4] < 0.9 * rmse[4:6])


def test_pi_stays_bounded_without_the_guard_under_noise(runs):
    """σ-modification alone bounds π̂: π̂ ≤ max(e2² ΦᵀΦ)/(2τ²σ), here over 45 s of noisy sine."""
    gains = afnn_dbc.Gains.tuned()
    pi_hat = runs.adaptive_norm[:, NOISY]
    assert not runs.diverged[NOISY]
    assert np.all(np.isfinite(pi_hat))
    late, early = pi_hat[runs.t > 25.0].max(axis=0), pi_hat[runs.t <= 25.0].max(axis=0)
    assert np.all(late < 2.0 * early + 1e-6)  # no drift in the second half
    # the leakage bound: with Φ ≤ 2 and |e2| below 1 rad/s, π̂ ≤ 2/(2τ²σ)
    assert np.all(pi_hat < 2.0 / (2 * gains.tau[3:] ** 2 * gains.sigma[3:]))
