"""NNFOBC (IV.14–IV.29): bumpless start, G projection, bounded adaptation under noise, and
better tracking than FOBC when the vehicle is heavier and its inertia larger than nominal."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support.flight_harness import fly_subsystems, heavy_mission_rmse, sinusoid_reference

from fcservice.control import nnfobc
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle

DT = 1.0 / 250.0
HOVER = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
HOVER_U = np.array([0.0, 0.0, NominalVehicle().hover_thrust, 0.0, 0.0, 0.0])
#: mass 30 % and inertia 50 % above what the laws assume (issue 3)


def hover_inputs(x1=HOVER, x2=np.zeros(6)) -> SubsystemInputs:
    f, g = nominal_model(NominalVehicle(), x1, x2)
    return SubsystemInputs(x1, x2, HOVER, np.zeros(6), np.zeros(6), f, g)


@pytest.mark.parametrize("preset", ["tuned", "thesis"])
def test_start_is_bumpless_the_first_command_is_the_previous_one(preset):
    # GIVEN no tracking error and any previous command (another law's last U)
    gains = getattr(nnfobc.Gains, preset)()
    inputs = hover_inputs()
    previous = HOVER_U + np.array([0.3, -0.2, 0.5, 0.05, -0.04, 0.002])
    state = nnfobc.initial_state(gains, inputs, previous)
    # WHEN the law takes its first step THEN it commands exactly that
    _, u, diagnostics = nnfobc.step(gains, state, inputs, DT)
    assert u == pytest.approx(previous, rel=1e-9, abs=1e-12)
    # AND Ĝ starts at the nominal G (prior knowledge G_0)
    assert diagnostics.g_hat == pytest.approx(inputs.g_nominal)


def test_projection_keeps_g_hat_above_its_floor_while_adaptation_pushes_it_down():
    # GIVEN a plant whose true G is 5 times smaller than nominal and a fast G learning rate
    gains = replace(nnfobc.Gains.tuned(), gamma_g=200.0)
    vehicle = NominalVehicle()
    weak = lambda a, b: (nominal_model(vehicle, a, b)[0], 0.2 * nominal_model(vehicle, a, b)[1])  # noqa: E731
    floors = []

    def check(g, inputs, state):
        g_hat = np.sum(state.pi_g * nnfobc.basis(g, inputs), axis=-1)
        floors.append(g_hat / (g.g_min_factor * g.g0_factor * inputs.g_nominal))

    reference = sinusoid_reference([0.5] * 3 + [0.2] * 3, [1.0] * 6)
    fly_subsystems(nnfobc, gains, HOVER, np.zeros(6), lambda t: tuple(np.array(v) + HOVER * (i == 0) for i, v in
                   enumerate(reference(t))), 3.0, DT, true_model=weak, previous_u=HOVER_U, on_step=check)
    ratio = np.array(floors)
    # THEN Ĝ reached its floor G_min (the projection engaged) and never went below it
    assert ratio.min() >= 1.0 - 1e-9
    assert np.any(ratio < 1.0 + 1e-6)


def noisy_run(gains: nnfobc.Gains, duration: float = 20.0) -> list[nnfobc.State]:
    """Tracking sinusoids with white noise (σ = 0.05) on every measured x1, x2."""
    states: list[nnfobc.State] = []
    reference = sinusoid_reference([0.5, 0.5, 0.3, 0.1, 0.1, 0.2], [0.3, 0.4, 0.2, 1.0, 1.2, 0.5])
    fly_subsystems(
        nnfobc, gains, HOVER, np.zeros(6),
        lambda t: tuple(np.array(v) + HOVER * (i == 0) for i, v in enumerate(reference(t))),
        duration, DT, previous_u=HOVER_U, noise_std=0.05, rng=np.random.default_rng(7),
        on_step=lambda g, inputs, state: states.append(state),
    )
    return states


def drift(state: nnfobc.State) -> np.ndarray:
    """‖π̂_F − π̂_F,0‖ + ‖π̂_G − π̂_G,0‖ per subsystem."""
    return np.linalg.norm(state.pi_f - state.pi_f0, axis=-1) + np.linalg.norm(state.pi_g - state.pi_g0, axis=-1)


ATTITUDE = slice(3, 6)


@pytest.fixture(scope="module")
def guarded():
    return noisy_run(replace(nnfobc.Gains.tuned(), robust_bound=0.05))


@pytest.fixture(scope="module")
def unguarded():
    return noisy_run(replace(nnfobc.Gains.tuned(), robust_bound=np.inf, weight_bound=np.inf, g_weight_bound=np.inf, sigma_f=0.0, sigma_g=0.0))


def test_adaptive_parameters_stay_bounded_over_a_long_noisy_run(guarded):
    # THEN the weights' drift from their prior levels off (σ-modification): from 10 s to 20 s
    # it grows by less than 15 % in φ, θ, ψ (learning time constants 1–2 s)
    middle, end = guarded[len(guarded) // 2], guarded[-1]
    assert np.all(drift(end)[ATTITUDE] < 1.15 * drift(middle)[ATTITUDE])
    # AND every parameter is finite and within its bound; ε̂ sits at its bound 0.05
    gains = replace(nnfobc.Gains.tuned(), robust_bound=0.05)
    for s in guarded[:: len(guarded) // 50]:
        assert np.all(np.linalg.norm(s.pi_f, axis=-1) <= gains.weight_bound)
        assert np.all(np.isfinite(s.pi_g)) and np.all(s.eps_f <= 0.05) and np.all(s.eps_g <= 0.05)
    assert end.eps_f == pytest.approx(np.full(6, 0.05))


def test_without_the_guards_the_adaptive_parameters_grow_for_ever_under_noise(unguarded):
    middle, end = unguarded[len(unguarded) // 2], unguarded[-1]
    # ε̂_F integrates |e2| > 0: it grows linearly (≈ 2× from 10 s to 20 s) ...
    assert np.all(end.eps_f > 1.8 * middle.eps_f)
    # ... and without leakage the weights random-walk away from their prior
    assert np.all(drift(end)[ATTITUDE] > 1.3 * drift(middle)[ATTITUDE])


def test_tracks_better_than_fobc_when_mass_and_inertia_are_above_nominal():
    rmse = {law: heavy_mission_rmse(law) for law in ("fobc", "nnfobc")}
    assert rmse["nnfobc"] < 0.5 * rmse["fobc"], rmse


def test_far_outside_the_networks_span_the_weights_stay_finite_and_bounded():
    # GIVEN the thesis network (raw Gaussians, no input scaling) and a state far off its centres,
    # where H is ~1e-4 and the projection Ĝ ≥ G_min needs a large step along it
    gains = nnfobc.Gains.thesis()
    x1 = np.array([30.0, -30.0, 40.0, 3.0, -3.0, 3.0])
    x2 = np.array([-30.0, 30.0, -40.0, -3.0, 3.0, -3.0])
    inputs = hover_inputs(x1, x2)
    state = nnfobc.initial_state(gains, hover_inputs(), HOVER_U)
    for _ in range(50):
        state, u, diagnostics = nnfobc.step(gains, state, inputs, DT)
        # THEN everything stays finite, ‖π̂‖ within its bound, and Ĝ ≥ G_min where it is used
        assert np.all(np.isfinite(u))
        for pi in (state.pi_f, state.pi_g):
            assert np.all(np.linalg.norm(pi, axis=-1) <= gains.weight_bound * (1 + 1e-12))
        assert np.all(diagnostics.g_hat >= gains.g_min_factor * inputs.g_nominal * (1 - 1e-12))
