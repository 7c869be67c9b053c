"""Which frames are the vehicle's: pure decisions over ids, addresses and signatures.

Anyone can write a vehicle's system and component ids; the address its heartbeats come from
and, with MAVLink 2 signing, the signature are what a spoofer on another port or without the key
cannot fake. The first autopilot heartbeat names the vehicle and its address; after a link loss
its heartbeat may come from a new address (a restarted vehicle, a new container), but never
from one caught spoofing it before.
"""

from __future__ import annotations

from collections.abc import Container
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "Address",
    "Identity",
    "VEHICLE_MESSAGES",
    "is_autopilot_heartbeat",
    "claims",
    "is_vehicle",
    "adopted",
    "HEARD_RECENTLY_S",
]

Address = tuple[str, int]

#: What only the vehicle may tell us (anything else may come from a ground station, forwarded).
VEHICLE_MESSAGES = frozenset(
    {
        "HEARTBEAT",
        "ODOMETRY",
        "COMMAND_ACK",
        "STATUSTEXT",
        "EXTENDED_SYS_STATE",
        "AUTOPILOT_VERSION",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "PARAM_VALUE",
    }
)
#: s: a claim of the vehicle's ids this close to its own frames is a spoof, not a restart elsewhere.
HEARD_RECENTLY_S = 0.5


@dataclass(frozen=True)
class Identity:
    """The vehicle: its MAVLink system and component, and where its heartbeats come from."""

    system: int
    component: int
    address: Address


def is_autopilot_heartbeat(autopilot: int, mav_type: int) -> bool:
    """A heartbeat that may name a vehicle (not a ground station's or a companion's)."""
    return autopilot != mavlink.MAV_AUTOPILOT_INVALID and mav_type not in (
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    )


def claims(known: Identity | None, system: int, component: int) -> bool:
    """The frame carries the vehicle's ids (whoever sent it)."""
    return known is not None and (system, component) == (known.system, known.component)


def is_vehicle(known: Identity | None, system: int, component: int, address: Address, signed_enough: bool) -> bool:
    """From the vehicle: its ids, from its address and, when we sign, signed."""
    return claims(known, system, component) and address == known.address and signed_enough  # type: ignore[union-attr]


def adopted(known: Identity | None, claimed: Identity, lost: bool, spoofers: Container[Address]) -> Identity | None:
    """The identity an autopilot heartbeat names, when it may name one (else None): the first
    one heard, or after a link loss the vehicle's own ids from a new address never caught
    spoofing."""
    if known is None:
        return claimed
    if (
        lost
        and claims(known, claimed.system, claimed.component)
        and claimed.address != known.address
        and claimed.address not in spoofers
    ):
        return claimed
    return None
