"""What the vehicle should do in each phase of a flight, as pure data and pure functions.

The mission (`fcservice.service.mission`) moves the flight from phase to phase; the control
loop asks `phase_reference(phase, t)` for the reference at simulation time t. No phase holds
mutable state, so a phase can be replaced atomically between two control ticks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcservice.control.types import Reference
from fcservice.guidance.references import hold_reference, reference_at
from plant.scenario import Scenario

LAND_SPEED = 1.0  # m/s (PX4's MPC_LAND_SPEED is 0.7; a simulated vehicle can take more)
LAND_BELOW_GROUND = 0.3  # m the descent reference goes below z = 0, so touchdown is certain
TRANSIT_SPEED = 1.0  # m/s average speed of a take-off or transit
TRANSIT_MIN_TIME = 2.0  # s


@dataclass(frozen=True)
class Idle:
    """On the ground: a level, zero-thrust setpoint keeps the offboard stream alive."""

    yaw: float = 0.0


@dataclass(frozen=True)
class Hold:
    """Hold a position and heading (free rig), or a level attitude (gimbal rig: position None)."""

    position: tuple[float, float, float] | None
    yaw: float = 0.0


@dataclass(frozen=True)
class Transit:
    """Move from `start` to `end` along a quintic (zero velocity and acceleration at both ends)."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    yaw: float
    t_start: float
    duration: float


@dataclass(frozen=True)
class Flying:
    """Fly a scenario's references; scenario time is t − t0."""

    scenario: Scenario
    t0: float


@dataclass(frozen=True)
class Descend:
    """Descend at LAND_SPEED from `start` until below the ground."""

    start: tuple[float, float, float]
    yaw: float
    t_start: float


Phase = Idle | Hold | Transit | Flying | Descend


def transit(start: np.ndarray, end: np.ndarray, yaw: float, t_start: float) -> Transit:
    """A transit whose duration suits the distance (TRANSIT_SPEED on average)."""
    distance = float(np.linalg.norm(np.asarray(end) - np.asarray(start)))
    duration = max(TRANSIT_MIN_TIME, distance / TRANSIT_SPEED)
    return Transit(tuple(map(float, start)), tuple(map(float, end)), float(yaw), float(t_start), duration)


def _quintic(s: float) -> tuple[float, float, float]:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ and its first two derivatives in s."""
    s = min(max(s, 0.0), 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4, 60 * s - 180 * s**2 + 120 * s**3)


def phase_reference(phase: Phase, t: float) -> Reference | None:
    """The reference at simulation time t [s]; None for Idle (no control law runs)."""
    if isinstance(phase, Idle):
        return None
    if isinstance(phase, Hold):
        if phase.position is None:
            return Reference(attitude=np.array([0.0, 0.0, phase.yaw]))
        return hold_reference(phase.position, phase.yaw)
    if isinstance(phase, Transit):
        start, end = np.asarray(phase.start), np.asarray(phase.end)
        blend, rate, accel = _quintic((t - phase.t_start) / phase.duration)
        inside = phase.t_start <= t <= phase.t_start + phase.duration
        return Reference(
            position=start + blend * (end - start),
            velocity=(rate / phase.duration if inside else 0.0) * (end - start),
            acceleration=(accel / phase.duration**2 if inside else 0.0) * (end - start),
            yaw=phase.yaw,
        )
    if isinstance(phase, Flying):
        return reference_at(phase.scenario, t - phase.t0)
    z = phase.start[2] - LAND_SPEED * max(t - phase.t_start, 0.0)
    descending = z > -LAND_BELOW_GROUND
    return Reference(
        position=np.array([phase.start[0], phase.start[1], max(z, -LAND_BELOW_GROUND)]),
        velocity=np.array([0.0, 0.0, -LAND_SPEED if descending else 0.0]),
        yaw=phase.yaw,
    )


def transit_done(phase: Transit, t: float) -> bool:
    return t >= phase.t_start + phase.duration
