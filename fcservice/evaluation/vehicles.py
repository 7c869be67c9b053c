"""The plant's vehicle as the laws may know it: `plant.params.VehicleParams` → `NominalVehicle`.

The evaluation layer flies a plant vehicle (the thesis quad or one of ``plant/vehicles/*.toml``)
and hands the controller the nominal parameters of that same vehicle, so every preset is
derived from the airframe it flies (``docs/tuning.md``, presets from the vehicle). What the
plant models beyond the nominal model (motor lag, drag, rotor faults, a scenario's parameter
changes) stays unknown to the laws, as on a real vehicle.
"""

from __future__ import annotations

from fcservice.control.vehicle import NominalVehicle
from plant.params import VehicleParams

__all__ = ["nominal_vehicle"]


def nominal_vehicle(params: VehicleParams) -> NominalVehicle:
    """The nominal parameters of the healthy `params` vehicle (the thesis tilt limit)."""
    return NominalVehicle(
        mass=params.mass,
        gravity=params.gravity,
        ixx=params.ixx,
        iyy=params.iyy,
        izz=params.izz,
        rotor_inertia=params.rotor_inertia,
        arm=params.arm_length,
        k_f=params.thrust_coefficient,
        k_m=params.torque_coefficient,
        rotor_speed_max=params.rotor_speed_max,
        rotor_speed_min=params.idle_rotor_speed,
    )
