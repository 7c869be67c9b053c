"""AFCN-CSOSMC (III.54–III.62 with the sign and recursion of controllers.md)."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.siso_loop import (
    SINE,
    SINE_INERTIA,
    STEP,
    STEP_INERTIA,
    Case,
    no_disturbance,
    random_inputs,
    simulate,
    sine_reference,
    stack_gains,
    zero_start,
)

from fcservice.control import afcn_csosmc, sosmc
from fcservice.control.chebyshev import chebyshev_terms
from fcservice.control.fuzzy import MembershipFunctions, product_basis
from fcservice.control.subsystems import SubsystemInputs


def _inputs(**overrides):
    values = dict(x1=[0.3], x2=[-0.5], yd=[1.0], yd_dot=[0.25], yd_ddot=[-0.4], f_nominal=[1.2], g_nominal=[30.0])
    values.update(overrides)
    return SubsystemInputs(**values)


def test_regressor_is_fuzzy_then_chebyshev():
    gains = afcn_csosmc.Gains.thesis().select(["roll", "x"])
    inputs = random_inputs(np.random.default_rng(0), (3, 2), 2.0)
    xi = afcn_csosmc.regressor(gains, inputs)
    assert xi.shape == (3, 2, gains.regressor_size) == (3, 2, 25 + 2 * 4)
    sets = MembershipFunctions.gaussian()
    np.testing.assert_allclose(xi[..., :25], product_basis(sets, inputs.x1, sets, inputs.x2))
    np.testing.assert_allclose(xi[..., 25:29], chebyshev_terms(inputs.x1, 3, gains.x1_scale))
    np.testing.assert_allclose(xi[..., 29:], chebyshev_terms(inputs.x2, 3, gains.x2_scale))


def test_step_is_the_equation_by_hand():
    # GIVEN one subsystem, known weights and a known regressor
    gains = replace(
        afcn_csosmc.Gains.thesis(), chebyshev_order=1, boundary_layer=0.0, nominal_prior=0.5, k_d=0.4, k_p=2.0
    ).select([3])
    inputs = _inputs()
    xi = afcn_csosmc.regressor(gains, inputs)[0]
    pi_hat = np.linspace(-1.0, 1.0, xi.size)[None, :]
    state = afcn_csosmc.State(integral_e=np.array([0.2]), s=np.array([-0.1]), pi_hat=pi_hat, k2_hat=np.array([0.6]))
    dt = 0.004
    # WHEN
    new_state, u, diagnostics = afcn_csosmc.step(gains, state, inputs, dt)
    # THEN U is III.60 with F̂ = ½ F_nominal + π̂ᵀξ and the adaptive k̂2; π̂, k̂2 follow III.61–III.62
    beta, k_p, k_d, k_i, k1, alpha, delta = 0.1, 2.0, 0.4, 3.0, 2.0, 2.0, 2.0
    e, e_dot = 0.7, 0.75
    s_dot = k_d * e_dot + k_p * e + k_i * 0.2 - beta * (-0.1)
    f_hat = 0.5 * 1.2 + pi_hat[0] @ xi
    bracket = -beta * s_dot - k_d * f_hat + k_d * (-0.4) + k_p * e_dot + k_i * e + k1 * (-0.1) + 0.6 * np.sign(s_dot)
    assert u[0] == pytest.approx(bracket / (k_d * 30.0), rel=1e-12)
    np.testing.assert_allclose(new_state.pi_hat[0], pi_hat[0] - alpha * k_d * s_dot * xi * dt, rtol=1e-12)
    assert new_state.k2_hat[0] == pytest.approx(0.6 + delta * abs(s_dot) * dt)
    assert new_state.s[0] == pytest.approx(-0.1 + s_dot * dt)
    assert diagnostics.adaptive_norm[0] == pytest.approx(np.linalg.norm(new_state.pi_hat[0]))


def test_adaptation_lowers_f_hat_while_the_error_grows_positive():
    """The corrected sign of III.61: ṡ > 0 (e rising) must lower F̂ so that U rises."""
    gains = replace(afcn_csosmc.Gains.tuned(), u_max=np.inf).select([3])  # unclipped: adapting
    inputs = _inputs()
    state = afcn_csosmc.initial_state(gains, inputs, np.zeros(1))
    state = replace(state, integral_e=state.integral_e + 0.1)  # push ṡ > 0
    new_state, _, diagnostics = afcn_csosmc.step(gains, state, inputs, 0.004)
    assert diagnostics.s_dot[0] > 0
    xi = afcn_csosmc.regressor(gains, inputs)
    assert afcn_csosmc.estimate_f(gains, new_state.pi_hat, xi, inputs)[0] < afcn_csosmc.estimate_f(gains, state.pi_hat, xi, inputs)[0]


def test_first_step_is_sosmc_with_the_initial_k2():
    rng = np.random.default_rng(5)
    gains = afcn_csosmc.Gains.tuned()
    parent = sosmc.Gains(
        beta=gains.beta, k_p=gains.k_p, k_d=gains.k_d, k_i=gains.k_i, k1=gains.k1, k2=gains.k2_initial,
        boundary_layer=gains.boundary_layer, u_max=gains.u_max,
    )
    inputs = random_inputs(rng, (3, 6), 1.0)
    previous_u = rng.normal(size=(3, 6))
    _, u, _ = afcn_csosmc.step(gains, afcn_csosmc.initial_state(gains, inputs, previous_u), inputs, 0.004)
    _, u_parent, _ = sosmc.step(parent, sosmc.initial_state(parent, inputs, previous_u), inputs, 0.004)
    np.testing.assert_allclose(u, u_parent, rtol=1e-9, atol=1e-9)


def test_adaptation_and_surface_hold_while_the_command_is_clipped():
    """Where U is clipped at ±u_max, ṡ measures the missing torque, not a model error: π̂ and k̂2
    do not move, s is held and ∫e puts the state back on ṡ = 0, as in SOSMC."""
    free = replace(afcn_csosmc.Gains.thesis(), boundary_layer=0.0, k_d=0.4, k_p=2.0)
    gains = replace(free, u_max=[np.inf, np.inf, np.inf, 1e-3, np.inf, np.inf]).select([3, 4])
    free = free.select([3, 4])
    inputs = SubsystemInputs(
        x1=[0.3] * 2, x2=[-0.5] * 2, yd=[1.0] * 2, yd_dot=[0.25] * 2, yd_ddot=[-0.4] * 2,
        f_nominal=[1.2] * 2, g_nominal=[30.0] * 2,
    )
    xi = afcn_csosmc.regressor(gains, inputs)
    state = afcn_csosmc.State(
        integral_e=np.full(2, 0.2), s=np.full(2, -0.1), pi_hat=np.ones_like(xi), k2_hat=np.full(2, 0.6)
    )
    new_state, u, _ = afcn_csosmc.step(gains, state, inputs, 0.004)
    free_state, u_free, _ = afcn_csosmc.step(free, state, inputs, 0.004)
    assert u[0] == 1e-3 < u_free[0] and u[1] == u_free[1]
    np.testing.assert_array_equal(new_state.pi_hat[0], state.pi_hat[0])
    assert new_state.k2_hat[0] == state.k2_hat[0] and new_state.s[0] == state.s[0]
    s_dot_after = afcn_csosmc.step(gains, new_state, inputs, 0.004)[2].s_dot  # ṡ of the new state
    assert s_dot_after[0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(new_state.pi_hat[1], free_state.pi_hat[1])
    assert new_state.k2_hat[1] == free_state.k2_hat[1]


def test_guards_can_be_switched_off_and_are_validated():
    assert afcn_csosmc.Gains.thesis().pi_max is None and afcn_csosmc.Gains.thesis().k2_max is None
    with pytest.raises(ValueError, match="pi_max"):
        replace(afcn_csosmc.Gains.tuned(), pi_max=-1.0)
    with pytest.raises(ValueError, match="chebyshev_order"):
        replace(afcn_csosmc.Gains.tuned(), chebyshev_order=-1)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-6, 1.0, 1e3, 1e6]), tuned=st.booleans())
def test_finite_inputs_give_finite_outputs(seed, scale, tuned):
    rng = np.random.default_rng(seed)
    gains = afcn_csosmc.Gains.tuned() if tuned else afcn_csosmc.Gains.thesis()
    state = afcn_csosmc.initial_state(gains, random_inputs(rng, (2, 6), scale), rng.normal(size=(2, 6)))
    for _ in range(5):
        state, u, diagnostics = afcn_csosmc.step(gains, state, random_inputs(rng, (2, 6), scale), 0.004)
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(state.pi_hat)) and np.all(np.isfinite(state.k2_hat))
        assert np.all(np.isfinite(diagnostics.adaptive_norm))


def test_adaptive_parameters_stay_bounded_over_a_long_noisy_run(runs):
    """45 s of the sine reference with 0.01 rad (rad/s) white measurement noise: the tuned
    guards hold ‖π̂‖ ≤ 100 (and k̂2 ≤ k2_max); the thesis's unguarded k̂2 = δ∫|ṡ| only ever grows."""
    noisy = runs["afcn"]
    assert not noisy.diverged[NOISY]
    assert np.max(noisy.adaptive_norm[:, NOISY]) <= 100.0 + 1e-9
    assert noisy.rmse(t_from=10.0)[NOISY, 0] < 0.02
    # the thesis law under the same noise at rest: k̂2 is non-decreasing by construction (III.62)
    gains = afcn_csosmc.Gains.thesis().select(slice(3, 6))
    rng = np.random.default_rng(11)
    inputs = SubsystemInputs(*(np.zeros(3),) * 6, np.full(3, 30.0))
    state = zero_start(afcn_csosmc)(gains, inputs)
    k2 = []
    for _ in range(1000):
        noisy_inputs = SubsystemInputs(
            rng.normal(0, 0.01, 3), rng.normal(0, 0.01, 3), *(np.zeros(3),) * 4, np.full(3, 30.0)
        )
        state, _, _ = afcn_csosmc.step(gains, state, noisy_inputs, 0.004)
        k2.append(state.k2_hat.copy())
    assert np.all(np.diff(np.asarray(k2), axis=0) >= 0.0) and np.all(k2[-1] > k2[0])


NOISY = 6  # batch index of the noisy case in the runs fixture


@pytest.fixture(scope="module")
def runs():
    """Every closed loop of this file, in two batched runs (one per law)."""
    tuned = afcn_csosmc.Gains.tuned()
    # the thesis has no guards; 1e300 is "off" in a batch whose other member has them
    thesis = replace(afcn_csosmc.Gains.thesis(), pi_max=1e300, k2_max=1e300)
    parent = sosmc.Gains(
        beta=tuned.beta, k_p=tuned.k_p, k_d=tuned.k_d, k_i=tuned.k_i, k1=tuned.k1, k2=tuned.k2_initial,
        boundary_layer=tuned.boundary_layer, u_max=tuned.u_max,
    )
    afcn = simulate(
        afcn_csosmc,
        stack_gains(thesis, thesis, tuned, tuned, tuned, tuned, tuned),
        [STEP, SINE, STEP, SINE, STEP_INERTIA, SINE_INERTIA, Case(sine_reference, no_disturbance, noise_std=0.01)],
        start=zero_start(afcn_csosmc),
    )
    reference = simulate(
        sosmc,
        stack_gains(sosmc.Gains.thesis(), sosmc.Gains.tuned(), parent, parent),
        [SINE, SINE, STEP_INERTIA, SINE_INERTIA],
        start=zero_start(sosmc),
    )
    return {"afcn": afcn, "sosmc": reference}


def test_thesis_preset_is_stable_at_250_hz_but_tracks_loosely(runs):
    """Thesis gains (k̂2 from 0, hard sgn): no divergence at 250 Hz; measured RMSE after 10 s
    0.02–0.05 rad on the step and 0.04–0.06 rad on the sine (SOSMC with k2 = 1: 0.0015, 0.007)."""
    run = runs["afcn"]
    assert not np.any(run.diverged[:2])
    rmse = run.rmse(t_from=10.0)[:2]
    assert np.all(rmse < 0.1)


def test_chattering_against_sosmc_on_the_sine_with_disturbance(runs):
    """Mean |ΔU| per second on the sine + 3 sin(6t) case. Thesis presets (hard sgn): AFCN-CSOSMC
    ~9 N/s on roll against SOSMC's ~145 N/s, because k̂2 grows from 0 and stays below SOSMC's
    fixed k2 = 1, at the price of tracking (previous test). Tuned (boundary layer on both):
    AFCN-CSOSMC 0.248 N/s against SOSMC's 0.249 N/s (measured with φ = 0.5), i.e. no reduction: the boundary layer has
    already removed the chattering the network was meant to remove."""
    afcn, reference = runs["afcn"].chattering(), runs["sosmc"].chattering()
    assert np.all(afcn[1] < 0.2 * reference[0])  # thesis
    assert np.all(afcn[3] < 1.5 * reference[1]) and np.all(afcn[3] > 0.7 * reference[1])  # tuned


def test_tuned_preset_tracks_and_beats_its_parent_under_inertia_error(runs):
    """The parent is the same law without adaptation: SOSMC with F nominal and k2 = k̂2(0),
    which is SOSMC's tuned preset. Measured roll RMSE after 5 s, AFCN / parent: iii-step
    (6 rad/s² and ΔI = +30 % for 20 < t < 40) 0.0046 / 0.0055 rad (the network learns the
    step; 0.0023 / 0.0034 with the thinner boundary layer φ = 0.5 that diverged on the plant);
    sine with 3 sin(6t) and +30 % from the start 0.0143 / 0.0156 rad (only the inertia
    error is a function of (x1, x2); the 6 rad/s disturbance is not). The gain is limited by
    α = 1, the fastest learning that does not diverge on the plant (``Gains.tuned``)."""
    afcn, reference = runs["afcn"], runs["sosmc"]
    assert not np.any(afcn.diverged[2:6]) and not np.any(reference.diverged)
    rmse = afcn.rmse(t_from=5.0)[2:6]
    assert np.all(rmse[:, :2] < 0.015) and np.all(rmse[:, 2] < 0.03)
    parent_rmse = reference.rmse(t_from=5.0)[2:]
    assert np.all(rmse[2] < 0.9 * parent_rmse[0])  # step with inertia error
    assert np.all(rmse[3] < parent_rmse[1])  # sine with inertia error
