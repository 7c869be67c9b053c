"""FOBC (IV.5–IV.8): the fractional terms, their start, the X term and the choice of its default."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support.flight_harness import fly, mission

from fcservice.control import bc, fobc
from fcservice.control.cascade import FlightController
from fcservice.control.laws import GainError
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle

DT = 1.0 / 250.0


def inputs_at(e1: np.ndarray, e1_dot: np.ndarray, x1: np.ndarray | None = None) -> SubsystemInputs:
    """Inputs with y_d = 0, so e1 = −x1 and ė1 = −x2."""
    x1 = -e1 if x1 is None else x1
    x2 = -e1_dot
    f, g = nominal_model(NominalVehicle(), x1, x2)
    zeros = np.zeros_like(x1)
    return SubsystemInputs(x1, x2, zeros, zeros, zeros, f, g)


def test_without_fractional_terms_fobc_is_bc():
    rng = np.random.default_rng(5)
    x1, x2 = rng.normal(size=(2, 6))
    inputs = inputs_at(-x1, -x2)
    gains = fobc.Gains(c=bc.Gains.tuned().c, c_check=bc.Gains.tuned().c_check, eta1=0.0, eta2=0.0)
    _, u_fobc, _ = fobc.step(gains, fobc.initial_state(gains, inputs, np.zeros(6)), inputs, DT)
    _, u_bc, _ = bc.step(bc.Gains.tuned(), bc.State(), inputs, DT)
    assert u_fobc == pytest.approx(u_bc)


def test_operators_start_on_the_current_signal_so_the_first_step_is_bcs():
    # GIVEN a large error when the law starts (a switch in flight)
    inputs = inputs_at(np.full(6, 0.7), np.zeros(6))
    gains = fobc.Gains.tuned()
    _, fo, fo_dot, x_term = fobc.fractional_terms(gains, fobc.initial_state(gains, inputs, np.zeros(6)), inputs, DT)
    # THEN D^q e1 and D^-r e1 start at 0 (Caputo on e1 − e1(t0)): no step in Q
    assert fo == pytest.approx(np.zeros(6)) and fo_dot == pytest.approx(np.zeros(6))
    assert x_term == pytest.approx(np.zeros(6))


def test_q_dot_is_the_derivative_of_q_even_when_the_error_rate_starts_nonzero():
    # GIVEN e1(t) = 0.2 + 0.5 t − 0.3 sin(1.5 t): ė1(t0) = 0.05, not 0
    gains = fobc.Gains.tuned()
    t = np.arange(0.0, 6.0, DT)
    e1 = 0.2 + 0.5 * t - 0.3 * np.sin(1.5 * t)
    e1_dot = 0.5 - 0.45 * np.cos(1.5 * t)
    state = fobc.initial_state(gains, inputs_at(np.full(6, e1[0]), np.full(6, e1_dot[0])), np.zeros(6))
    fo, fo_dot = [], []
    for a, b in zip(e1, e1_dot):
        state, f, fd, _ = fobc.fractional_terms(gains, state, inputs_at(np.full(6, a), np.full(6, b)), DT)
        fo.append(f)
        fo_dot.append(fd)
    fo, fo_dot = np.array(fo), np.array(fo_dot)
    # THEN the numerical derivative of the FO part of Q matches the FO part of Q̇ (IV.7), after
    # the first 0.2 s (the t^-q onset, smoothed by the band edge ω_h); a Caputo origin on ė1
    # would leave a constant bias of η2 ω_b^-r ė1(t0) here
    numeric = np.gradient(fo, DT, axis=0)
    late = t > 0.2
    assert np.max(np.abs(numeric[late] - fo_dot[late])) < 0.02 * np.max(np.abs(fo_dot[late]))


def test_the_regularised_x_term_is_bounded_and_tends_to_iv8():
    # GIVEN η1 = 1, η2 = 0, so the FO part of Q is D^q e1 itself, and a history of errors
    rng = np.random.default_rng(6)
    history = [inputs_at(rng.normal(size=6), rng.normal(size=6)) for _ in range(50)]
    for epsilon in (1.0, 1e-2, 1e-4):
        gains = replace(fobc.Gains.tuned(), x_term="regularised", epsilon=epsilon, eta1=1.0, eta2=0.0)
        state = fobc.initial_state(gains, history[0], np.zeros(6))
        for inputs in history:
            state, d_q_e1, fo_dot, x_term = fobc.fractional_terms(gains, state, inputs, DT)
        _, e2, _ = bc.errors(gains.c, inputs, d_q_e1, fo_dot)
        product = inputs.e1 * d_q_e1
        # THEN X = e2/(e2² + ε²) · η1 e1 D^q e1, bounded by |η1 e1 D^q e1| / (2ε)
        assert x_term == pytest.approx(e2 / (e2**2 + epsilon**2) * product)
        assert np.all(np.abs(x_term) <= np.abs(product) / (2 * epsilon) + 1e-12)
    # AND as ε → 0 it is IV.8's e2⁻¹ (η1 e1 D^q e1) wherever e2 is not tiny
    assert np.all(np.abs(e2) > 1e-2)
    assert x_term == pytest.approx(product / e2, rel=1e-3)


def test_x_term_default_is_off_because_it_tracks_no_better_in_closed_loop():
    # The measurement behind the default: the same mission with X = 0 and with X regularised
    rmse = {}
    for label, changes in {"off": dict(x_term="off"), "eps=0.1": dict(x_term="regularised", epsilon=0.1),
                           "eps=0.01": dict(x_term="regularised", epsilon=0.01)}.items():
        gains = replace(fobc.Gains.tuned(), **changes)
        log = fly(FlightController(law="fobc", output="torque", gains=gains), mission(0.25, 2.5), 4.0)
        assert log.finite
        rmse[label] = log.rmse()
    assert fobc.Gains.tuned().x_term == fobc.Gains.thesis().x_term == "off"
    assert rmse["off"] <= min(rmse["eps=0.1"], rmse["eps=0.01"]), rmse


def test_gains_reject_bad_orders_and_x_terms():
    with pytest.raises(GainError, match="orders"):
        fobc.Gains(c=1.0, c_check=1.0, eta1=1.0, eta2=1.0, q=1.2)
    with pytest.raises(GainError, match="x_term"):
        fobc.Gains(c=1.0, c_check=1.0, eta1=1.0, eta2=1.0, x_term="exact")
    with pytest.raises(GainError, match="eta1"):
        fobc.Gains(c=1.0, c_check=1.0, eta1=-1.0, eta2=1.0)
