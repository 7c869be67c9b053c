"""Closed loop in-process on the plant: every law's `tuned` preset holds hover, tracks a 1 m
step and a slow circle without diverging or locking up in saturation (torque output), flies the
step in attitude output through the plant's autopilot (its stability when linearised at 250 Hz
is in ``test_laws.py``).

Bounds (the same for every law): hover error < 2 cm; 2.25–2.75 s after the step < 15 cm and
overshoot < 30 cm; on the circle (r = 0.5 m, 8 s period, from 1 s after it starts) < 15 cm;
tilt within II.29's 35° limit + 6°; rotors saturated in < 5 % of the last 1.5 s.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.flight_harness import fly, mission, step_reference

from fcservice.control.cascade import FlightController
from fcservice.control.laws import LAWS
from fcservice.control.vehicle import NominalVehicle

T_STEP, T_CIRCLE, DURATION = 0.25, 3.0, 5.0


@pytest.mark.parametrize("law", LAWS)
def test_tuned_preset_holds_hover_tracks_a_step_and_a_circle_in_torque_output(law):
    log = fly(FlightController(law=law, output="torque", preset="tuned"), mission(T_STEP, T_CIRCLE), DURATION)
    assert log.finite and len(log.t) == round(DURATION * 250), "diverged"
    error, t = log.position_error(), log.t
    assert error[t < T_STEP].max() < 0.02, "hover"
    assert error[(t > T_STEP + 2.25) & (t < T_CIRCLE)].max() < 0.15, "step not settled"
    assert log.position[(t > T_STEP) & (t < T_CIRCLE), 0].max() - 1.0 < 0.3, "step overshoot"
    assert error[t > T_CIRCLE + 1.0].max() < 0.15, "circle"
    assert np.abs(log.euler[:, :2]).max() < NominalVehicle().tilt_max + np.radians(6.0), "tilt"
    assert log.saturated[t > DURATION - 1.5].mean() < 0.05, "saturation lock-up"


@pytest.mark.parametrize("law", LAWS)
def test_tuned_preset_flies_a_step_in_attitude_output_through_the_autopilot(law):
    log = fly(FlightController(law=law, output="attitude", preset="tuned"), step_reference(0.25), 2.0)
    assert log.finite and len(log.t) == 500
    error, t = log.position_error(), log.t
    assert error[t < 0.25].max() < 0.02
    assert error[-1] < 0.7, f"still {error[-1]:.2f} m off after 1.75 s"
    assert np.all(error < 1.3)
