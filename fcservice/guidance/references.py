"""References from a scenario: what the cascade should track at scenario time t.

A scenario's references are analytic signals (`plant.signals`), so ẏ_d and ÿ_d come from the
trajectory itself, never from differencing (controllers.md, "Common notation"). Chapter IV
scenarios (free flight) give x, y, z and ψ; chapter III scenarios (the gimbal rig) give φ, θ, ψ.
An axis a scenario does not name is held at zero.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike

from fcservice.control.types import Reference, trusted_record
from plant.scenario import Scenario

__all__ = ["reference_at", "reference_series", "hold_reference", "POSITION_AXES", "ATTITUDE_AXES"]

POSITION_AXES = ("x", "y", "z")
ATTITUDE_AXES = ("roll", "pitch", "yaw")


def _stack(scenario: Scenario, axes: Sequence[str], t: np.ndarray) -> tuple[np.ndarray, ...]:
    """(value, rate, acceleration), each (..., len(axes)), of the named reference axes."""
    parts = [scenario.reference(axis, t) for axis in axes]
    if t.ndim == 0:  # one time, the service's tick: np.stack's generality costs more than the signals
        return tuple(np.array([p[k] for p in parts]) for k in range(3))
    return tuple(np.stack([np.asarray(p[k], dtype=float) for p in parts], axis=-1)
                 for k in range(3))


def reference_at(scenario: Scenario, t: ArrayLike) -> Reference:
    """The `Reference` of `scenario` at scenario time `t` [s] (a scalar, or an array for a batch).

    Free rig: position, velocity, acceleration (x, y, z) and ψ_d with its derivatives.
    Gimbal rig: attitude (φ_d, θ_d, ψ_d) with its rates and accelerations; the cascade then runs
    only the three attitude laws.
    """
    times = np.asarray(t, dtype=float)
    if scenario.rig == "gimbal":
        attitude, rate, acceleration = _stack(scenario, ATTITUDE_AXES, times)
        return Reference(attitude=attitude, attitude_rate=rate, attitude_acceleration=acceleration)
    position, velocity, acceleration = _stack(scenario, POSITION_AXES, times)
    yaw, yaw_rate, yaw_acceleration = scenario.reference("yaw", times)
    return Reference(position=position, velocity=velocity, acceleration=acceleration,
                     yaw=yaw, yaw_rate=yaw_rate, yaw_acceleration=yaw_acceleration)


def reference_series(scenario: Scenario, times: ArrayLike) -> Iterator[Reference]:
    """The references at each of `times`, one `Reference` per time, in order.

    The signals are evaluated once, vectorised over all times, which is what a simulation loop
    wants (per-step evaluation of every term costs as much as a control step). The batch is
    checked once by `Reference`'s constructor; each time's `Reference` holds views of one row
    of it — what the constructor would make of that row — built without checking it again.
    """
    batch = reference_at(scenario, np.asarray(times, dtype=float).reshape(-1))
    if batch.is_attitude_only:
        for k in range(batch.batch_shape[0]):
            yield trusted_record(  # type: ignore[misc]
                Reference, position=None, velocity=None, acceleration=None, yaw=0.0,
                yaw_rate=0.0, yaw_acceleration=0.0, attitude=batch.attitude[k],
                attitude_rate=batch.attitude_rate[k],
                attitude_acceleration=batch.attitude_acceleration[k], batch_shape=())
        return
    for k in range(batch.batch_shape[0]):
        yield trusted_record(  # type: ignore[misc]
            Reference, position=batch.position[k], velocity=batch.velocity[k],
            acceleration=batch.acceleration[k], yaw=np.asarray(batch.yaw[k]),
            yaw_rate=np.asarray(batch.yaw_rate[k]),
            yaw_acceleration=np.asarray(batch.yaw_acceleration[k]), attitude=None,
            attitude_rate=None, attitude_acceleration=None, batch_shape=())


def hold_reference(position: ArrayLike, yaw: float = 0.0) -> Reference:
    """Hold still at `position` [m] (NWU) with heading `yaw` [rad]: the pre-scenario hover."""
    return Reference(position=np.asarray(position, dtype=float), yaw=float(yaw))
