"""What the vehicle last told us: the shell's record of it (written only by mavlink-rx)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import VehicleState
from fcservice.service.vehicle.trust import Address, Identity

__all__ = ["VehicleStatus"]


@dataclass
class VehicleStatus:
    """The vehicle's ids and address, its mode and arming, its landed state and state, and
    when we last heard it (wall clock for the link watchdog, vehicle time for everything else)."""

    system: int | None = None
    component: int | None = None
    address: Address | None = None  # where the vehicle's heartbeats come from
    autopilot: int = mavlink.MAV_AUTOPILOT_INVALID  # HEARTBEAT.autopilot: which profile flies it
    armed: bool = False
    custom_mode: int = 0
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    capabilities: int | None = None  # AUTOPILOT_VERSION.capabilities (None: not heard)
    heartbeat_wall: float = -math.inf
    heartbeat_sim: float = -math.inf
    telemetry_wall: float = -math.inf
    state: VehicleState | None = None
    state_time: float = -math.inf  # vehicle time of `state` [s]
    params: dict[str, float] = field(default_factory=dict)  # the vehicle's parameters read (PARAM_VALUE)
    param_types: dict[str, int] = field(default_factory=dict)  # their MAV_PARAM_TYPE

    @property
    def identity(self) -> Identity | None:
        if self.system is None or self.component is None or self.address is None:
            return None
        return Identity(self.system, self.component, self.address)

    def adopt(self, identity: Identity) -> None:
        self.system, self.component, self.address = identity.system, identity.component, identity.address

    @property
    def target(self) -> tuple[int, int]:
        """(system, component) to address the vehicle (1, 1 before it is known)."""
        return self.system or 1, self.component or 1
