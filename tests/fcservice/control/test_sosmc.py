"""SOSMC (III.44–III.53 with the +k1 s of controllers.md)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.siso_loop import SINE, SINE_INERTIA, STEP, STEP_INERTIA, random_inputs, simulate, stack_gains, zero_start

from fcservice.control import sosmc
from fcservice.control.subsystems import SubsystemInputs


def _gains(**overrides):
    values = dict(beta=0.5, k_p=2.0, k_d=0.4, k_i=3.0, k1=1.5, k2=0.7, boundary_layer=0.0)
    values.update(overrides)
    return sosmc.Gains(**values)


def test_step_is_the_equation_by_hand():
    # GIVEN one subsystem with known state and inputs
    gains = _gains().select([3])
    state = sosmc.State(integral_e=np.array([0.2]), s=np.array([-0.1]))
    inputs = SubsystemInputs(
        x1=[0.3], x2=[-0.5], yd=[1.0], yd_dot=[0.25], yd_ddot=[-0.4], f_nominal=[1.2], g_nominal=[30.0]
    )
    dt = 0.004
    # WHEN the law steps
    new_state, u, diagnostics = sosmc.step(gains, state, inputs, dt)
    # THEN U is III.60 with the nominal F and +k1 s, worked out by hand
    e, e_dot = 1.0 - 0.3, 0.25 - (-0.5)
    sigma = 0.4 * e_dot + 2.0 * e + 3.0 * 0.2
    s_dot = sigma - 0.5 * (-0.1)
    bracket = -0.5 * s_dot - 0.4 * 1.2 + 0.4 * (-0.4) + 2.0 * e_dot + 3.0 * e + 1.5 * (-0.1) + 0.7 * np.sign(s_dot)
    assert u[0] == pytest.approx(bracket / (0.4 * 30.0), rel=1e-12)
    assert diagnostics.s_dot[0] == pytest.approx(s_dot)
    assert new_state.integral_e[0] == pytest.approx(0.2 + e * dt)
    assert new_state.s[0] == pytest.approx(-0.1 + s_dot * dt)


def test_clipped_command_holds_s_and_puts_the_state_back_on_the_surface():
    """Anti-windup: beyond ±u_max, U is clipped, s is held and ∫e is set so that σ = β s (ṡ = 0);
    within the limit the law is unchanged."""
    gains = _gains(u_max=[np.inf, 0.1, 0.1, 0.05, 0.05, np.inf]).select([1, 3, 5])
    state = sosmc.State(integral_e=np.array([0.2, 0.2, 0.2]), s=np.array([-0.1, -0.1, -0.1]))
    inputs = SubsystemInputs(
        x1=[0.3] * 3, x2=[-0.5] * 3, yd=[1.0] * 3, yd_dot=[0.25] * 3, yd_ddot=[-0.4] * 3,
        f_nominal=[1.2] * 3, g_nominal=[30.0] * 3,
    )
    free_state, u_free, _ = sosmc.step(_gains().select([1, 3, 5]), state, inputs, 0.004)
    new_state, u, _ = sosmc.step(gains, state, inputs, 0.004)
    assert np.all(u_free > 0.1)  # the first two are clipped, the third is free
    np.testing.assert_allclose(u, [0.1, 0.05, u_free[2]], rtol=1e-12)
    np.testing.assert_array_equal(new_state.s[:2], state.s[:2])
    s_dot_after = sosmc.step(gains, new_state, inputs, 0.004)[2].s_dot  # ṡ of the new state
    np.testing.assert_allclose(s_dot_after[:2], 0.0, atol=1e-12)
    assert new_state.integral_e[2] == free_state.integral_e[2] and new_state.s[2] == free_state.s[2]


def test_bounds_from_the_caller_replace_the_box_of_u_max():
    """The cascade's torque limit arrives as bounds on U (asymmetric, per axis): the law clips to
    them, not to ±u_max, and holds its integrators where they bind."""
    gains = _gains(u_max=[np.inf, 0.1, 0.1, 0.05, 0.05, np.inf]).select([1, 3, 5])
    state = sosmc.State(integral_e=np.array([0.2, 0.2, 0.2]), s=np.array([-0.1, -0.1, -0.1]))
    inputs = SubsystemInputs(
        x1=[0.3] * 3, x2=[-0.5] * 3, yd=[1.0] * 3, yd_dot=[0.25] * 3, yd_ddot=[-0.4] * 3,
        f_nominal=[1.2] * 3, g_nominal=[30.0] * 3,
    )
    bounded = dataclasses.replace(inputs, u_lower=[-np.inf] * 3, u_upper=[np.inf, 0.15, np.inf])
    _, u_free, _ = sosmc.step(_gains().select([1, 3, 5]), state, inputs, 0.004)
    new_state, u, _ = sosmc.step(gains, state, bounded, 0.004)
    assert u_free[0] > 0.1 and u_free[1] > 0.15
    np.testing.assert_allclose(u, [u_free[0], 0.15, u_free[2]], rtol=1e-12)  # ±u_max not applied
    assert new_state.s[1] == state.s[1] and new_state.s[0] != state.s[0]


def test_hover_allocation_limits_are_what_one_axis_gets_without_clipping_a_rotor():
    """The tuned limits: at hover thrust, yaw alone at its limit just keeps two rotors at Ω_min,
    roll or pitch alone at theirs stay inside; both below the ``torque_max`` of the pair at Ω_max."""
    from plant.mixer import forces_to_rotor_speeds
    from plant.params import VehicleParams

    from fcservice.control.vehicle import NominalVehicle

    vehicle = NominalVehicle()
    limits = sosmc.Gains.tuned().u_max
    assert np.all(np.isinf(limits[:3])) and np.all(limits[3:] < vehicle.torque_max / [vehicle.arm, vehicle.arm, 1.0])
    one_axis = np.diag(limits[3:]) * np.array([[1.0], [-1.0], [1.0]])
    u4 = np.column_stack([np.full(3, vehicle.hover_thrust), one_axis])
    speeds, saturated = forces_to_rotor_speeds(u4 * [1.0, 1 - 1e-9, 1 - 1e-9, 1 - 1e-9], VehicleParams(),
                                               omega_min=vehicle.rotor_speed_min)
    assert not np.any(saturated)
    assert np.min(speeds[2]) == pytest.approx(vehicle.rotor_speed_min, rel=1e-6)  # yaw uses the whole margin
    beyond = u4 * [1.0, 4.1, 4.1, 1.01]  # roll, pitch past the whole margin, yaw just past it
    _, saturated = forces_to_rotor_speeds(beyond, VehicleParams(), omega_min=vehicle.rotor_speed_min)
    assert np.all(saturated)


def test_reaching_law_holds_on_the_nominal_model():
    """With the true F, G the closed loop is s̈ = −k1 s − k2 sgn(ṡ) − k_D p (III.51–III.53)."""
    gains = _gains(boundary_layer=0.0)
    rng = np.random.default_rng(3)
    inputs = random_inputs(rng, (6,), 1.0)
    state = sosmc.State(integral_e=rng.normal(size=6), s=rng.normal(size=6))
    dt = 1e-7
    _, u, d0 = sosmc.step(gains, state, inputs, dt)
    # advance the plant and the reference by dt, exactly to first order
    x2_dot = inputs.f_nominal + inputs.g_nominal * u
    later = SubsystemInputs(
        inputs.x1 + inputs.x2 * dt,
        inputs.x2 + x2_dot * dt,
        inputs.yd + inputs.yd_dot * dt,
        inputs.yd_dot + inputs.yd_ddot * dt,
        inputs.yd_ddot,
        inputs.f_nominal,
        inputs.g_nominal,
    )
    next_state = sosmc.State(state.integral_e + inputs.e1 * dt, state.s + d0.s_dot * dt)
    s_ddot = (sosmc.step(gains, next_state, later, dt)[2].s_dot - d0.s_dot) / dt
    expected = -gains.k1 * state.s - gains.k2 * np.sign(d0.s_dot)
    np.testing.assert_allclose(s_ddot, expected, rtol=1e-4, atol=1e-4)


def test_start_is_on_the_sliding_surface():
    """initial_state: s = 0 and ∫e such that σ = 0, so ṡ = 0 and the first U is the
    equivalent control III.49 of the current state (no switching term)."""
    rng = np.random.default_rng(7)
    for gains in (sosmc.Gains.thesis(), sosmc.Gains.tuned()):
        inputs = random_inputs(rng, (4, 6), 2.0)
        state = sosmc.initial_state(gains, inputs, rng.normal(size=(4, 6)))
        np.testing.assert_array_equal(state.s, 0.0)
        _, u, diagnostics = sosmc.step(gains, state, inputs, 0.004)
        np.testing.assert_allclose(diagnostics.s_dot, 0.0, atol=1e-9)
        equivalent = (
            -gains.k_d * inputs.f_nominal + gains.k_d * inputs.yd_ddot + gains.k_p * inputs.e1_dot + gains.k_i * inputs.e1
        ) / (gains.k_d * inputs.g_nominal)
        equivalent = np.clip(equivalent, -gains.u_max, gains.u_max)  # the tuned limits clip some
        switching_step = gains.k2 / (gains.k_d * inputs.g_nominal)  # sgn of a ṡ that is 0 up to rounding
        tolerance = np.where(gains.boundary_layer > 0.0, 1e-9, switching_step * (1 + 1e-9))
        assert np.all(np.abs(u - equivalent) <= tolerance)


def test_start_while_tracking_continues_the_command():
    """Switching in while on the reference at hover: the first U is the hover command."""
    from fcservice.control.subsystems import nominal_model
    from fcservice.control.vehicle import NominalVehicle

    vehicle = NominalVehicle()
    x1 = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.3])
    f, g = nominal_model(vehicle, x1, np.zeros(6))
    inputs = SubsystemInputs(x1, np.zeros(6), x1, np.zeros(6), np.zeros(6), f, g)
    hover = np.array([0.0, 0.0, vehicle.hover_thrust, 0.0, 0.0, 0.0])
    gains = sosmc.Gains.tuned()
    _, u, _ = sosmc.step(gains, sosmc.initial_state(gains, inputs, hover), inputs, 0.004)
    np.testing.assert_allclose(u, hover, atol=1e-9)


def test_gains_select_and_reject_bad_values():
    gains = sosmc.Gains.tuned()
    assert gains.select("yaw").k_p.shape == (1,)
    np.testing.assert_array_equal(gains.select(slice(3, 6)).k_i, gains.k_i[3:])
    with pytest.raises(ValueError, match="k_d"):
        sosmc.Gains(**{**_gains().__dict__, "k_d": -1.0})
    with pytest.raises(ValueError, match="boundary_layer"):
        sosmc.Gains(**{**_gains().__dict__, "boundary_layer": np.nan})


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-6, 1.0, 1e3, 1e6]), tuned=st.booleans())
def test_finite_inputs_give_finite_outputs(seed, scale, tuned):
    rng = np.random.default_rng(seed)
    gains = sosmc.Gains.tuned() if tuned else sosmc.Gains.thesis()
    inputs = random_inputs(rng, (2, 6), scale)
    state = sosmc.initial_state(gains, inputs, rng.normal(size=(2, 6)))
    for _ in range(5):
        state, u, diagnostics = sosmc.step(gains, state, random_inputs(rng, (2, 6), scale), 0.004)
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(state.s)) and np.all(np.isfinite(state.integral_e))
        assert np.all(np.isfinite(diagnostics.s_dot))


@pytest.fixture(scope="module")
def chapter_iii_runs():
    cases = [STEP, SINE, STEP_INERTIA, SINE_INERTIA]
    thesis, tuned = sosmc.Gains.thesis(), sosmc.Gains.tuned()
    run = simulate(sosmc, stack_gains(*[thesis] * 4, *[tuned] * 4), cases * 2, start=zero_start(sosmc))
    return {"thesis": run.batch(slice(0, 4)), "tuned": run.batch(slice(4, 8))}


def test_thesis_preset_is_stable_at_250_hz_and_chatters(chapter_iii_runs):
    """The thesis gains (with our k2 = 1 and a hard sgn) converge at 250 Hz on both chapter III
    cases, disturbance included, but the sgn chatters: measured ~120 N/s (step) and ~145 N/s
    (sine) mean |ΔU_φ| per second, against < 0.3 N/s with the tuned boundary layer."""
    run = chapter_iii_runs["thesis"]
    assert not np.any(run.diverged)
    rmse = run.rmse(t_from=10.0)  # after the initial transient, disturbances included
    assert np.all(rmse[0] < 0.005) and np.all(rmse[1] < 0.02)
    assert np.all(run.chattering()[:2, :2] > 50.0)


def test_tuned_preset_tracks_the_chapter_iii_cases(chapter_iii_runs):
    """Measured roll RMSE after 10 s: 0.0042 (step), 0.0118 (sine) rad; with inertia +30 %:
    0.0059, 0.0167; yaw up to 0.031. The boundary layer is wide (φ = 1: the plant's 20 ms motor
    lag and the Euler coupling at 1 rad attitudes do not allow the rate gain k2/φ of a thin
    one; with φ = 0.5 these were 0.0026–0.009 rad, but iii-step diverged on the plant), so the
    fast 3 sin(6t) is rejected less well than by the thesis's hard sgn (0.0067 rad), which
    chatters 500 times more."""
    run = chapter_iii_runs["tuned"]
    assert not np.any(run.diverged)
    rmse = run.rmse(t_from=10.0)
    assert np.all(rmse[:, :2] < 0.02)
    assert np.all(rmse[:, 2] < 0.035)  # yaw: 8 times less torque per N, ω = 4 rad/s
    assert np.all(run.chattering()[:, :2] < 1.0)
    settled = run.t >= 5.0
    assert np.max(np.abs(run.y[settled, 0] - run.yd[settled, 0])) < 0.1  # the 6 rad/s² step is held (0.075)
