"""The README example of issue 3 runs exactly as written, and gives a sensible command."""

from __future__ import annotations

import numpy as np

import fcservice

SNIPPET = '''\
from fcservice import FlightController, NominalVehicle, Reference, VehicleState, warm_up
warm_up()  # compile (or load) every kernel now, not at the first update (~15 s on a first run)
fc = FlightController(law="nnfobc", output="torque", preset="tuned", rate_hz=250,
                      vehicle=NominalVehicle())  # the thesis vehicle; give yours
cmd = fc.update(t, VehicleState(position=p, velocity=v, quaternion=q, body_rates=w),
                Reference(position=pd, velocity=vd, acceleration=ad, yaw=psi_d))
'''


def test_the_readme_snippet_runs_and_commands_hover_thrust_and_torques():
    namespace = {
        "t": 0.0,
        "p": np.array([0.0, 0.0, 2.0]),
        "v": np.zeros(3),
        "q": np.array([1.0, 0.0, 0.0, 0.0]),
        "w": np.zeros(3),
        "pd": np.array([0.0, 0.0, 2.0]),
        "vd": np.zeros(3),
        "ad": np.zeros(3),
        "psi_d": 0.0,
    }
    exec(SNIPPET, namespace)  # noqa: S102 - the documented example, verbatim
    cmd = namespace["cmd"]
    assert np.isclose(cmd.thrust, 0.65 * 9.81)
    assert cmd.torque.shape == (3,) and np.allclose(cmd.torque, 0.0)
    assert cmd.attitude is None and cmd.diagnostics.law == "nnfobc"


def test_the_package_exports_the_public_api():
    assert fcservice.__all__ == ["Command", "DivergenceGuard", "FlightController", "GuardLimits", "NominalVehicle",
                                 "Reference", "VehicleState", "warm_up"]
    assert fcservice.FlightController.__module__ == "fcservice.control.cascade"
