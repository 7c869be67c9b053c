"""fcservice: adaptive and robust quadrotor flight control from the thesis, as a library and a
MAVLink offboard service.

The library's public API::

    from fcservice import FlightController, NominalVehicle, Reference, VehicleState, warm_up
    warm_up()  # compile (or load) every kernel now, not at the first update
    fc = FlightController(law="nnfobc", output="torque", preset="tuned", rate_hz=250,
                          vehicle=NominalVehicle())
    cmd = fc.update(t, VehicleState(position=p, velocity=v, quaternion=q, body_rates=w),
                    Reference(position=pd, velocity=vd, acceleration=ad, yaw=psi_d))

SI units, world frame NWU, body frame FLU, quaternions (w, x, y, z) body→world.

The names are imported on first use, so that importing a part of the package (the command
line, ``fcservice --help``) does not import the controller library and its numba kernels.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fcservice.control.cascade import FlightController, warm_up
    from fcservice.control.divergence import DivergenceGuard, GuardLimits
    from fcservice.control.types import Command, Reference, VehicleState
    from fcservice.control.vehicle import NominalVehicle

__all__ = [
    "Command",
    "DivergenceGuard",
    "FlightController",
    "GuardLimits",
    "NominalVehicle",
    "Reference",
    "VehicleState",
    "warm_up",
]

_HOMES = {
    "Command": "fcservice.control.types",
    "DivergenceGuard": "fcservice.control.divergence",
    "GuardLimits": "fcservice.control.divergence",
    "FlightController": "fcservice.control.cascade",
    "NominalVehicle": "fcservice.control.vehicle",
    "Reference": "fcservice.control.types",
    "VehicleState": "fcservice.control.types",
    "warm_up": "fcservice.control.cascade",
}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'fcservice' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)
