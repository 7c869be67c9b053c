"""BC (III.11–III.20): the Lyapunov decrease on the nominal model, the law itself, presets."""

from __future__ import annotations

import numpy as np
import pytest
from support.flight_harness import fly_subsystems, sinusoid_reference

from fcservice.control import bc
from fcservice.control.laws import GainError
from fcservice.control.subsystems import AXES, SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle

X1_0 = np.array([0.5, -0.4, 2.3, 0.2, -0.15, 0.6])
X2_0 = np.array([0.2, 0.1, -0.3, -0.5, 0.4, 0.2])
REFERENCE = sinusoid_reference(amplitude=[1.0, 0.8, 0.5, 0.1, 0.1, 0.3], omega=[0.5, 0.7, 0.3, 2.0, 1.5, 0.8])


def lyapunov_series(gains: bc.Gains, log) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e1 = log.yd - log.x1
    e1_dot = log.yd_dot - log.x2
    e2 = log.x2 - (log.yd_dot + gains.c * e1)
    v = 0.5 * (e1**2 + e2**2)
    v_dot_theory = -gains.c * e1**2 - gains.c_check * e2**2
    return v, v_dot_theory, e1_dot


@pytest.mark.parametrize("preset", ["tuned", "thesis"])
def test_lyapunov_function_decreases_along_a_trajectory_of_the_nominal_model(preset):
    # GIVEN BC on the exact nominal model (II.25-II.27), all six subsystems coupled through F, G
    gains = getattr(bc.Gains, preset)()
    dt = 2e-4
    log = fly_subsystems(bc, gains, X1_0, X2_0, REFERENCE, duration=1.0, dt=dt)
    v, v_dot_theory, _ = lyapunov_series(gains, log)
    # THEN V = 1/2 (e1^2 + e2^2) never increases, per subsystem (III.20)
    increase = np.diff(v, axis=0)
    assert np.all(increase <= 1e-9 * (1.0 + v[:-1])), f"V increased by {increase.max():.3g}"
    # AND its rate is -C e1^2 - C_check e2^2 (III.20) to the integration error of the step
    v_dot_numeric = increase / dt
    scale = np.abs(v_dot_theory[:-1]).max(axis=0)
    assert np.max(np.abs(v_dot_numeric - v_dot_theory[:-1]), axis=0) == pytest.approx(0.0, abs=0.02 * scale.max())
    # AND it strictly decreased overall
    assert np.all(v[-1] < v[0])


def test_bc_cancels_the_nominal_model_so_the_error_dynamics_are_linear():
    # GIVEN any state and reference, the nominal F, G
    rng = np.random.default_rng(3)
    x1, x2, yd, yd_dot, yd_ddot = rng.normal(size=(5, 4, 6))
    f, g = nominal_model(NominalVehicle(), x1, x2)
    gains = bc.Gains.tuned()
    inputs = SubsystemInputs(x1, x2, yd, yd_dot, yd_ddot, f, g)
    _, u, diagnostics = bc.step(gains, bc.initial_state(gains, inputs, np.zeros((4, 6))), inputs, 0.004)
    # THEN e2' = F + G U - Q' equals e1 - C_check e2 (III.19 into III.14)
    e1, e2, q_dot = bc.errors(gains.c, inputs)
    assert f + g * u - q_dot == pytest.approx(e1 - gains.c_check * e2)
    assert u.shape == (4, 6) and np.all(diagnostics.adaptive_norm == 0.0)


def test_select_runs_the_attitude_subsystems_alone_with_the_same_result():
    rng = np.random.default_rng(4)
    x1, x2, yd, yd_dot, yd_ddot = rng.normal(size=(5, 6))
    f, g = nominal_model(NominalVehicle(), x1, x2)
    inputs = SubsystemInputs(x1, x2, yd, yd_dot, yd_ddot, f, g)
    gains = bc.Gains.tuned()
    _, u_all, _ = bc.step(gains, bc.State(), inputs, 0.004)
    _, u_att, _ = bc.step(gains.select(["roll", "pitch", "yaw"]), bc.State(), inputs.select(slice(3, 6)), 0.004)
    assert u_att == pytest.approx(u_all[3:])


def test_thesis_preset_is_table_iv1_verbatim():
    gains = bc.Gains.thesis()
    assert gains.c.tolist() == [0.01, 0.01, 0.01, 0.1, 0.1, 0.2]
    assert gains.c_check.tolist() == [0.02, 0.02, 0.02, 0.3, 0.3, 0.4]
    assert len(AXES) == gains.c.size


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_gains_must_be_positive_and_finite(bad):
    with pytest.raises(GainError, match="c_check"):
        bc.Gains(c=1.0, c_check=[1.0, 1.0, bad, 1.0, 1.0, 1.0])


def test_gains_repr_is_readable():
    text = repr(bc.Gains.tuned())
    assert text.startswith("Gains(c=[") and "1.5" in text and "c_check=" in text and "array" not in text
