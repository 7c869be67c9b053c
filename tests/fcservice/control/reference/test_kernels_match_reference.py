"""Every law's numba kernel step equals the plain numpy reference of ``steps.py``.

GIVEN a batch of runs (several runs × six subsystems) of each law and preset
WHEN  the kernel's ``step`` and the reference step are taken from the same state, on randomised
      inputs and on the inputs of a closed loop (the nominal double integrators flown by the law)
THEN  every output and every new state array agrees within 1e-12 relative (per subsystem: the
      largest difference over the runs against the largest magnitude there), which is the
      "kernels equal the numpy implementation" claim of docs/architecture.md made a test.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference.steps import STEPS

from fcservice.control import laws
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle

DT = 1.0 / 250.0
RUNS = 3
TOLERANCE = 1e-12
BOUNDED = ("pid", "sosmc", "afcn_csosmc", "px4pid")  # the laws whose anti-windup reads u_lower, u_upper


def _inputs(x1: np.ndarray, x2: np.ndarray, reference: np.ndarray, bounds=None) -> SubsystemInputs:
    f, g = nominal_model(NominalVehicle(), x1, x2)
    return SubsystemInputs(x1, x2, *reference, f, g, *(bounds or (None, None)))


def _random_inputs(rng: np.random.Generator, bounded: bool) -> SubsystemInputs:
    x1, x2, yd, yd_dot, yd_ddot = 0.4 * rng.normal(size=(5, RUNS, 6))
    x1[..., 2] += 2.0
    bounds = None
    if bounded and rng.random() < 0.5:  # the cascade's torque bounds: binding somewhere, open elsewhere
        lower = np.where(rng.random((RUNS, 6)) < 0.5, -np.inf, -rng.uniform(0.0, 2.0, (RUNS, 6)))
        upper = np.where(rng.random((RUNS, 6)) < 0.5, np.inf, rng.uniform(0.0, 2.0, (RUNS, 6)))
        bounds = (lower, upper)
    return _inputs(x1, x2, (yd, yd_dot, yd_ddot), bounds)


def _kernel_values(law: str, state: object, u: np.ndarray, diagnostics: object) -> dict[str, object]:
    """What the reference returns, read off the kernel's step."""
    values: dict[str, object] = {"u": u}
    fractional = getattr(state, "fractional", state)
    for name in ("operators", "origin", "elapsed"):
        if getattr(fractional, "operators", None) is not None and hasattr(fractional, name):
            values["sections" if name == "operators" else name] = (
                fractional.operators.sections if name == "operators" else getattr(fractional, name))
    for holder in (state, diagnostics):
        for name in ("pi_f", "pi_g", "eps_f", "eps_g", "f_hat", "g_hat", "pi_hat", "integral_e", "s", "s_dot",
                     "k2_hat", "integral", "previous_x2", "x2_rate"):
            if hasattr(holder, name):
                values[name] = getattr(holder, name)
    return values


def _worst_relative_difference(kernel: object, reference: object) -> float:
    kernel, reference = np.asarray(kernel, dtype=float), np.asarray(reference, dtype=float)
    assert kernel.shape == reference.shape
    if kernel.ndim == 0:
        return abs(float(kernel - reference)) / max(abs(float(reference)), 1e-300)
    same = (kernel == reference) | (np.isnan(kernel) & np.isnan(reference))
    difference = np.where(same, 0.0, np.abs(kernel - reference))
    # each subsystem against its own scale: arrays are (runs, n), network weights (runs, n, m),
    # Oustaloup sections (runs, signal, order, n, section)
    subsystem_axis = 1 if kernel.ndim <= 3 else kernel.ndim - 2
    others = tuple(a for a in range(kernel.ndim) if a != subsystem_axis)
    scale = np.maximum(np.max(np.where(np.isfinite(reference), np.abs(reference), 0.0), axis=others), 1e-300)
    return float(np.max(np.max(difference, axis=others) / scale))


def _compare(law: str, gains: object, state: object, inputs: SubsystemInputs,
             dt: float = DT) -> tuple[object, np.ndarray]:
    """One kernel step checked against the reference from the same state; returns the kernel's."""
    module = laws.law_module(law)
    expected = STEPS[law](gains, state, inputs, dt)
    new_state, u, diagnostics = module.step(gains, state, inputs, dt)
    actual = _kernel_values(law, new_state, u, diagnostics)
    assert set(expected) <= set(actual), f"{law}: the kernel's step lacks {set(expected) - set(actual)}"
    worst = {name: _worst_relative_difference(actual[name], expected[name]) for name in expected}
    assert max(worst.values()) <= TOLERANCE, f"{law}: {worst}"
    return new_state, u


@pytest.mark.parametrize("preset", laws.PRESETS)
@pytest.mark.parametrize("law", laws.LAWS)
def test_kernel_step_equals_the_numpy_reference_on_randomised_inputs(law, preset):
    rng = np.random.default_rng(laws.law_id(law) * 10 + laws.PRESETS.index(preset))
    gains = laws.preset_gains(law, preset)
    inputs = _random_inputs(rng, law in BOUNDED)
    previous_u = rng.normal(size=(RUNS, 6))
    previous_u[..., 2] += NominalVehicle().hover_thrust
    state = laws.law_module(law).initial_state(gains, inputs, previous_u)
    for _ in range(25):
        state, _ = _compare(law, gains, state, inputs)
        inputs = _random_inputs(rng, law in BOUNDED)


def test_px4pid_kernel_equals_the_numpy_reference_with_the_vehicle_s_drag_fed_forward():
    """PX4PID on a vehicle with linear drag (rotorpy's Hummingbird's 0.22 N s/m): the kernel's
    feed-forward (c/m) v_d is the reference's."""
    rng = np.random.default_rng(7)
    gains = laws.preset_gains("px4pid", "tuned", NominalVehicle(drag_coefficient=0.22))
    assert gains.drag_per_mass > 0.0
    inputs = _random_inputs(rng, True)
    state = laws.law_module("px4pid").initial_state(gains, inputs, np.zeros((RUNS, 6)))
    for _ in range(10):
        state, _ = _compare("px4pid", gains, state, inputs)
        inputs = _random_inputs(rng, True)


@pytest.mark.parametrize("law", laws.LAWS)
def test_kernel_step_equals_the_numpy_reference_at_varying_intervals(law):
    """Each step over its own interval (0.2 to 5 nominal periods, as the cascade may give): the
    Euler steps, and the Oustaloup sections re-discretised at that interval."""
    rng = np.random.default_rng(200 + laws.law_id(law))
    gains = laws.preset_gains(law, "tuned")
    inputs = _random_inputs(rng, law in BOUNDED)
    state = laws.law_module(law).initial_state(gains, inputs, np.zeros((RUNS, 6)))
    for _ in range(25):
        state, _ = _compare(law, gains, state, inputs, DT * rng.uniform(0.2, 5.0))
        inputs = _random_inputs(rng, law in BOUNDED)


@pytest.mark.parametrize("law", laws.LAWS)
def test_kernel_step_equals_the_numpy_reference_in_closed_loop(law):
    """The tuned law flies the nominal double integrators x1'' = F + G U from scattered starts
    to sinusoidal references for 2 s; the kernel is checked against the reference every step."""
    rng = np.random.default_rng(100 + laws.law_id(law))
    gains = laws.preset_gains(law, "tuned")
    x1 = 0.3 * rng.normal(size=(RUNS, 6))
    x1[..., 2] += 2.0
    x2 = 0.2 * rng.normal(size=(RUNS, 6))
    amplitude, omega = rng.uniform(0.1, 0.5, (RUNS, 6)), rng.uniform(0.5, 3.0, (RUNS, 6))

    def reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        yd = amplitude * np.sin(omega * t)
        yd[..., 2] += 2.0
        return yd, amplitude * omega * np.cos(omega * t), -amplitude * omega**2 * np.sin(omega * t)

    inputs = _inputs(x1, x2, reference(0.0))
    hover = np.zeros((RUNS, 6))
    hover[..., 2] = NominalVehicle().hover_thrust
    state = laws.law_module(law).initial_state(gains, inputs, hover)
    for k in range(int(2.0 / DT)):
        state, u = _compare(law, gains, state, inputs)
        acceleration = inputs.f_nominal + inputs.g_nominal * u
        x1, x2 = x1 + DT * x2, x2 + DT * acceleration
        inputs = _inputs(x1, x2, reference((k + 1) * DT))
    assert np.all(np.isfinite(x1)), f"{law}: the closed loop diverged, so it checked little"
