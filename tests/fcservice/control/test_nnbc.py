"""NNBC: NNFOBC with η1 = η2 = 0, and better tracking than BC under mass/inertia uncertainty."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from support.flight_harness import heavy_mission_rmse

from fcservice.control import bc, fobc, nnbc, nnfobc
from fcservice.control.laws import GainError
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle


def test_nnbc_is_nnfobc_without_fractional_terms():
    rng = np.random.default_rng(8)
    gains = nnbc.Gains.tuned()
    as_nnfobc = nnfobc.Gains(**{f: getattr(gains, f) for f in nnfobc.Gains.__dataclass_fields__})
    state_a = state_b = None
    for _ in range(20):
        x1, x2, yd, yd_dot, yd_ddot = 0.3 * rng.normal(size=(5, 6))
        f, g = nominal_model(NominalVehicle(), x1, x2)
        inputs = SubsystemInputs(x1, x2, yd, yd_dot, yd_ddot, f, g)
        state_a = state_a or nnbc.initial_state(gains, inputs, np.zeros(6))
        state_b = state_b or nnfobc.initial_state(as_nnfobc, inputs, np.zeros(6))
        state_a, u_a, _ = nnbc.step(gains, state_a, inputs, 0.004)
        state_b, u_b, _ = nnfobc.step(as_nnfobc, state_b, inputs, 0.004)
        assert u_a == pytest.approx(u_b)
    assert nnbc.step is nnfobc.step


def test_tuned_nnbc_uses_bcs_tuned_backstepping_gains():
    gains = nnbc.Gains.tuned()
    assert gains.fractional.c.tolist() == bc.Gains.tuned().c.tolist()
    assert np.all(gains.fractional.eta1 == 0.0) and np.all(gains.fractional.eta2 == 0.0)


def test_fractional_terms_are_refused():
    with pytest.raises(GainError, match="eta1 and eta2 must be 0"):
        replace(nnbc.Gains.tuned(), fractional=fobc.Gains.tuned())


def test_tracks_better_than_bc_when_mass_and_inertia_are_above_nominal():
    rmse = {law: heavy_mission_rmse(law) for law in ("bc", "nnbc")}
    assert rmse["nnbc"] < 0.5 * rmse["bc"], rmse
