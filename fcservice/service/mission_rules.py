"""The mission's decisions, pure: where a flight (re)starts, where the take-off goes, what a
ground station's position target means, when a landing has touched down, and when a wait says
what it waits for. `mission` is the async wiring that acts on them; the references of each
phase are `fcservice.guidance.phases`'."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import Reference
from fcservice.guidance import phases
from plant.frames import euler_ned_to_nwu, ned_to_nwu
from plant.scenario import Scenario

__all__ = [
    "FIRST_WAIT_NOTE",
    "Resume",
    "resume_from",
    "start_pose",
    "ground_station_target",
    "Touchdown",
    "next_wait_note",
]

FIRST_WAIT_NOTE = 1.0  # s before saying what the service waits for, then every _WAIT_NOTE_EVERY
_WAIT_NOTE_EVERY = 5.0
_DESCENDING = 0.2  # m/s: slower than this, the vehicle has stopped descending
_LOWEST_TARGET = 0.3  # m: a ground station's target is never in the ground

#: How an attempt of the flow begins, once the vehicle is prepared: it was flown and has
#: landed since (nothing left to do), it stands on the ground (take off), or it is in the air
#: after a link loss, or on the test stand (hold where it is, a law in command).
Resume = Literal["done", "ground", "air"]


def resume_from(flown: bool, gimbal: bool, on_ground: bool, armed: bool) -> Resume:
    """Where an attempt of the flow starts (`Resume`)."""
    if flown and (gimbal or on_ground) and not armed:
        return "done"  # the loss came after the flight
    return "ground" if on_ground and not gimbal else "air"


def start_pose(
    scenario: Scenario | None, position: np.ndarray, yaw: float, hold_altitude: float
) -> tuple[np.ndarray, float]:
    """Where the take-off goes: the scenario's initial state, or (holding) straight above the
    vehicle at FC_HOLD_ALT with its heading."""
    if scenario is None:
        above = np.array(position, dtype=float)
        above[2] = hold_altitude
        return above, yaw
    return np.asarray(scenario.initial.position, dtype=float), float(scenario.initial.euler[2])


def ground_station_target(msg: Any, current: Reference) -> phases.Hold | None:
    """A ground station's SET_POSITION_TARGET_LOCAL_NED as a hold target (NWU), from `current`
    for what it leaves out (its type_mask); None when it is not a local-NED target for us or
    not finite."""
    if msg.target_component not in (0, 191) or msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        return None
    position = np.array(current.position, dtype=float)
    if not msg.type_mask & 0b111:  # position not ignored
        position = ned_to_nwu([msg.x, msg.y, msg.z])
    yaw = float(current.yaw)
    if not msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE:
        if not math.isfinite(msg.yaw):
            return None
        yaw = float(euler_ned_to_nwu([0.0, 0.0, msg.yaw])[2])
    if not (np.all(np.isfinite(position)) and math.isfinite(yaw)):
        return None
    position[2] = max(position[2], _LOWEST_TARGET)
    x, y, z = map(float, position)
    return phases.Hold((x, y, z), yaw)


@dataclass
class Touchdown:
    """The service's own touchdown detector during its descent: the autopilot says landed, or
    the descent reference is below the ground and the vehicle has stopped descending for
    `hold` s of vehicle time (on an estimated state, z on the ground wanders by decimetres)."""

    hold: float
    _slow_since: float | None = field(default=None, init=False)

    def update(self, t: float, landed: bool | None, reference: Reference | None, vertical_speed: float | None) -> bool:
        """Touched down at vehicle time `t` (`vertical_speed` None: no state yet)."""
        if landed:
            return True
        below = (
            reference is not None
            and reference.position is not None
            and float(reference.position[2]) <= -phases.LAND_BELOW_GROUND + 1e-9
        )
        if not below or vertical_speed is None or abs(vertical_speed) >= _DESCENDING:
            self._slow_since = None
            return False
        if self._slow_since is None:
            self._slow_since = t
        return t - self._slow_since >= self.hold


def next_wait_note(waited: float) -> float:
    """When (s of waiting) a wait next says what it waits for, having said so at `waited`."""
    return math.floor(waited / _WAIT_NOTE_EVERY + 1) * _WAIT_NOTE_EVERY
