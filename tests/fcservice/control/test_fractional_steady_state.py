"""FOBC and NNFOBC settle without offset: the operators' Caputo origin e1(t0) leaves no trace.

With a fixed origin, D^−r (e1 − e1(t0)) integrates −e1(t0) and holds a fixed fraction of the
initial error for ever (0.69 m of a 2 m altitude step, 0.12 rad of a 0.5 rad yaw step, tuned
NNFOBC); D^q of the same step decays only as t^−q. Bounds: 3 cm and 0.01 rad after 15 s —
the laws reach about 2 mm and 5e-4 rad; the old code stays at 0.6–0.7 m and ≈ 0.11 rad.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.flight_harness import HOVER, fly, hold

from fcservice.control import fobc
from fcservice.control.cascade import FlightController
from fcservice.control.subsystems import SubsystemInputs, nominal_model
from fcservice.control.vehicle import NominalVehicle

DT = 1.0 / 250.0
TARGET_Z, TARGET_YAW = HOVER.position[2] + 2.0, 0.5


@pytest.mark.parametrize("law", ["fobc", "nnfobc"])
def test_tuned_law_removes_a_large_initial_altitude_and_yaw_error(law):
    # GIVEN the law switched in 2 m below its altitude target and 0.5 rad off in yaw
    log = fly(FlightController(law=law, output="torque"), hold((0.0, 0.0, TARGET_Z), yaw=TARGET_YAW), 16.0)
    assert log.finite
    # THEN after 15 s both errors are gone, not a fraction of the initial one
    late = log.t >= 15.0
    z_error = np.max(np.abs(log.position[late, 2] - TARGET_Z))
    yaw_error = np.max(np.abs(log.euler[late, 2] - TARGET_YAW))
    assert z_error < 0.03, z_error
    assert yaw_error < 0.01, yaw_error


def test_fractional_terms_forget_the_initial_error_once_it_is_gone():
    # GIVEN an error that decays from 0.7 to 0 within a few seconds
    gains = fobc.Gains.tuned()
    t = np.arange(0.0, 15.0, DT)
    e0 = 0.7
    state = fobc.State()
    for time in t:
        e1, e1_dot = np.full(6, e0 * np.exp(-time)), np.full(6, -e0 * np.exp(-time))
        f, g = nominal_model(NominalVehicle(), -e1, -e1_dot)
        zeros = np.zeros(6)
        state, fo, fo_dot, _ = fobc.fractional_terms(gains, state, SubsystemInputs(-e1, -e1_dot, zeros, zeros, zeros, f, g), DT)
    # THEN the fractional part of Q has died out with it (a fixed origin leaves ≈ −2 η2 e0 from
    # D^−r and ≈ −0.34 η1 e0 from D^q's t^−q tail)
    assert np.max(np.abs(fo)) < 0.01 * e0 * np.max(gains.eta1 + gains.eta2), fo
    assert np.max(np.abs(fo_dot)) < 0.01 * e0 * np.max(gains.eta1 + gains.eta2), fo_dot
