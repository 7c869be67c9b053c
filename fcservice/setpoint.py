"""The one Command → setpoint boundary: what a law's `Command` asks of the vehicle, normalised.

Both the MAVLink service (`fcservice.service`, which then encodes it for the autopilot it talks
to) and the in-process simulator (`fcservice.evaluation.sim`, which hands it to the plant's
inner loop) go through `command_to_setpoint`, and a batch of vehicles flown together (a campaign
chunk, `fcservice.campaign.flight`) through `commands_to_setpoints`, its vectorised form (the same
arithmetic, one row per vehicle), so a flight in `run`, `sim` and a campaign sends the same
numbers and `clipped` — hence the metric ``saturation_pct`` — means the same in all:

    clipped = the setpoint is not what the law computed: II.29's tilt or thrust clip engaged,
              a torque hit the vehicle's limit, or the normalised thrust (or torque) was
              limited here.

What the vehicle then does with it (rotor saturation in the plant, PX4's own limits) is the
vehicle's business: the service cannot see it, so neither counts it.

Frames stay NWU/FLU here; the NED/FRD conversion happens where the MAVLink message is built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fcservice.control.types import Command
from fcservice.control.vehicle import NominalVehicle

__all__ = ["OUTPUTS", "THRUST_LIMITS", "Setpoint", "SetpointRows", "command_to_setpoint", "commands_to_setpoints"]

#: Output modes in ``FC_OUTPUT`` order (the one spelling of their names).
OUTPUTS: tuple[str, ...] = ("attitude", "torque")

#: Normalised collective-thrust limits the service applies unless told otherwise (the
#: defaults of FC_THR_MIN and FC_THR_MAX).
THRUST_LIMITS: tuple[float, float] = (0.1, 0.9)


@dataclass(frozen=True)
class Setpoint:
    """A command as the vehicle is asked for it (NWU/FLU, normalised).

    thrust: collective thrust / U_z,max in the thrust limits. attitude: the target quaternion
    (w, x, y, z) body FLU → world NWU and body_rates its rates [rad/s] (attitude output, else
    None). torque: body torques / τ_max in [−1, 1] (torque output, else None). clipped: see the
    module's docstring.
    """

    thrust: float
    attitude: tuple[float, float, float, float] | None
    body_rates: tuple[float, float, float] | None
    torque: tuple[float, float, float] | None
    clipped: bool


def _limit(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def command_to_setpoint(command: Command, vehicle: NominalVehicle,
                        thrust_limits: tuple[float, float] = THRUST_LIMITS) -> Setpoint:
    """The normalised setpoint of `command` for `vehicle`, thrust kept in `thrust_limits`."""
    wanted = float(command.thrust) / vehicle.thrust_max
    thrust = _limit(wanted, *thrust_limits)
    diagnostics = command.diagnostics
    clipped = bool(abs(thrust - wanted) > 1e-9 or diagnostics.tilt_clipped.any()
                   or diagnostics.thrust_clipped.any() or diagnostics.torque_clipped.any())
    if command.torque is not None:
        # per control period: Python floats (numpy's call overhead is most of the cost here)
        wanted_torque = [t / m for t, m in zip(np.asarray(command.torque).tolist(), vehicle.torque_max.tolist())]
        torque = tuple(_limit(t, -1.0, 1.0) for t in wanted_torque)
        clipped = clipped or torque != tuple(wanted_torque)
        return Setpoint(thrust, None, None, torque, clipped)  # type: ignore[arg-type]
    assert command.attitude is not None and command.body_rates is not None
    attitude = tuple(np.asarray(command.attitude, dtype=float).tolist())
    rates = tuple(np.asarray(command.body_rates, dtype=float).tolist())
    return Setpoint(thrust, attitude, rates, None, clipped)  # type: ignore[arg-type]


@dataclass(frozen=True)
class SetpointRows:
    """`Setpoint` for a batch of R vehicles, one row each: thrust (R,); attitude (R, 4) and
    body_rates (R, 3) (attitude output, else None); torque (R, 3) (torque output, else None);
    clipped (R,) bool."""

    thrust: np.ndarray
    attitude: np.ndarray | None
    body_rates: np.ndarray | None
    torque: np.ndarray | None
    clipped: np.ndarray


def commands_to_setpoints(command: Command, vehicle: NominalVehicle,
                          thrust_limits: tuple[float, float] = THRUST_LIMITS) -> SetpointRows:
    """`command_to_setpoint` of a batched `command` (leading axis R), row by row."""
    wanted = np.asarray(command.thrust, dtype=float).reshape(-1) / vehicle.thrust_max
    rows = wanted.shape[0]
    thrust = np.minimum(np.maximum(wanted, thrust_limits[0]), thrust_limits[1])
    d = command.diagnostics
    clipped = np.abs(thrust - wanted) > 1e-9
    for flags in (d.tilt_clipped, d.thrust_clipped, d.torque_clipped):
        clipped |= np.reshape(flags, (rows, -1)).any(axis=1)
    if command.torque is not None:
        wanted_torque = np.reshape(command.torque, (rows, 3)) / vehicle.torque_max
        torque = np.minimum(np.maximum(wanted_torque, -1.0), 1.0)
        clipped |= (torque != wanted_torque).any(axis=1)
        return SetpointRows(thrust, None, None, torque, clipped)
    assert command.attitude is not None and command.body_rates is not None
    return SetpointRows(thrust, np.reshape(command.attitude, (rows, 4)).astype(float),
                        np.reshape(command.body_rates, (rows, 3)).astype(float), None, clipped)
