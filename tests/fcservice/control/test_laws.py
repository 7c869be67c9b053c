"""The law registry and the law contract of docs/architecture.md, checked on every law module."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support.flight_harness import closed_loop_jacobian, spectral_radius

from fcservice.control import laws
from fcservice.control.subsystems import ATTITUDE, SubsystemInputs, nominal_model
from fcservice.control.types import LawDiagnostics
from fcservice.control.vehicle import NominalVehicle

DT = 1.0 / 250.0


def random_inputs(rng: np.random.Generator, shape: tuple[int, ...]) -> SubsystemInputs:
    x1, x2, yd, yd_dot, yd_ddot = 0.3 * rng.normal(size=(5, *shape, 6))
    x1[..., 2] += 2.0
    f, g = nominal_model(NominalVehicle(), x1, x2)
    return SubsystemInputs(x1, x2, yd, yd_dot, yd_ddot, f, g)


def hover_u(shape: tuple[int, ...]) -> np.ndarray:
    u = np.zeros((*shape, 6))
    u[..., 2] = NominalVehicle().hover_thrust
    return u


def snapshot(state: object) -> dict[str, object]:
    return {f.name: np.copy(getattr(state, f.name)) if isinstance(getattr(state, f.name), np.ndarray)
            else getattr(state, f.name) for f in dataclasses.fields(state)}


def test_names_and_fc_ctrl_ids_match_interfaces_md():
    assert laws.LAWS == ("pid", "bc", "fobc", "nnbc", "nnfobc", "afnn_dbc", "sosmc", "afcn_csosmc", "px4pid")
    for fc_ctrl, name in enumerate(laws.LAWS):
        assert laws.law_id(name) == fc_ctrl
        assert laws.law_name(fc_ctrl) == name


@pytest.mark.parametrize("bad", ["BC", "lqr", ""])
def test_unknown_law_name_is_a_value_error_listing_the_choices(bad):
    with pytest.raises(laws.UnknownLawError, match="nnfobc"):
        laws.law_id(bad)
    with pytest.raises(ValueError):
        laws.law_module(bad)


@pytest.mark.parametrize("bad", [-1, 9, 1.0, "1"])
def test_unknown_fc_ctrl_id_is_rejected(bad):
    with pytest.raises(laws.UnknownLawError, match="0..8"):
        laws.law_name(bad)


def test_unknown_preset_is_rejected():
    with pytest.raises(laws.UnknownLawError, match="thesis, tuned"):
        laws.preset_gains("bc", "best")


@pytest.mark.parametrize("law", laws.LAWS)
@pytest.mark.parametrize("preset", laws.PRESETS)
def test_every_law_module_follows_the_contract(law, preset):
    module = laws.law_module(law)
    gains = laws.preset_gains(law, preset)
    assert isinstance(gains, module.Gains)
    assert dataclasses.is_dataclass(gains) and gains.__dataclass_params__.frozen
    assert module.State.__dataclass_params__.frozen
    rng = np.random.default_rng(laws.law_id(law))

    # one vehicle, six subsystems; the rig's three; a batch of 4 runs
    for shape, index in (((), slice(None)), ((), ATTITUDE), ((4,), slice(None))):
        inputs = random_inputs(rng, shape)
        selected_gains = gains.select(index) if index != slice(None) else gains
        selected = inputs.select(index) if index != slice(None) else inputs
        state = module.initial_state(selected_gains, selected, hover_u(shape)[..., index])
        before = snapshot(state)
        new_state, u, diagnostics = module.step(selected_gains, state, selected, DT)
        assert u.shape == selected.shape
        assert np.all(np.isfinite(u))
        assert isinstance(diagnostics, LawDiagnostics)
        assert np.shape(diagnostics.adaptive_norm) == selected.shape
        assert isinstance(new_state, module.State)
        # pure: the old state is untouched and the same call gives the same answer
        after = snapshot(state)
        for name, value in before.items():
            if isinstance(value, np.ndarray):
                assert np.array_equal(value, after[name]), f"{law}.step changed state.{name}"
        _, u_again, _ = module.step(selected_gains, state, selected, DT)
        assert np.array_equal(u, u_again)


@pytest.mark.parametrize("law", laws.LAWS)
def test_the_batch_axis_runs_independent_vehicles(law):
    # GIVEN two vehicles in a batch, WHEN stepped together, THEN each gets what it gets alone
    module = laws.law_module(law)
    gains = module.Gains.tuned()
    inputs = random_inputs(np.random.default_rng(11), (2,))
    batch_state = module.initial_state(gains, inputs, hover_u((2,)))
    for _ in range(3):
        batch_state, u_batch, _ = module.step(gains, batch_state, inputs, DT)
    for i in range(2):
        single = SubsystemInputs(**{f.name: getattr(inputs, f.name)[i] for f in dataclasses.fields(inputs)
                                    if getattr(inputs, f.name) is not None})
        state = module.initial_state(gains, single, hover_u(()))
        for _ in range(3):
            state, u, _ = module.step(gains, state, single, DT)
        assert u == pytest.approx(u_batch[i], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("law", laws.LAWS)
def test_tuned_preset_is_stable_when_linearised_at_250_hz(law):
    # the sampled closed loop (torque output, plant's thesis model) at hover: spectral radius <= 1
    assert spectral_radius(closed_loop_jacobian(law, "tuned")) <= 1.0 + 1e-9
