"""The controller library: the control laws of chapters III–IV, pure numpy, no I/O.

One module per law (``laws.LAWS``), the building blocks they share, and the cascade whose
`FlightController` is the public API (re-exported by ``fcservice``).
"""

from fcservice.control.cascade import FlightController, ThesisVehicleAssumed, warm_up
from fcservice.control.divergence import DivergenceGuard, GuardLimits, Verdict
from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_id, law_module, law_name
from fcservice.control.types import Command, ControlInputError, Diagnostics, Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle

__all__ = [
    "LAWS",
    "PRESETS",
    "Command",
    "ControlInputError",
    "Diagnostics",
    "DivergenceGuard",
    "FlightController",
    "GuardLimits",
    "NominalVehicle",
    "Reference",
    "ThesisVehicleAssumed",
    "UnknownLawError",
    "VehicleState",
    "Verdict",
    "law_id",
    "law_module",
    "law_name",
    "warm_up",
]
