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
"""

import plant.kernel_cache  # noqa: F401  (first: numba's kernel cache for this version of the sources)
from fcservice.control.cascade import FlightController, warm_up
from fcservice.control.types import Command, Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle

__all__ = ["Command", "FlightController", "NominalVehicle", "Reference", "VehicleState", "warm_up"]
