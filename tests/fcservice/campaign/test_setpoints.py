"""`commands_to_setpoints` is `command_to_setpoint` row by row (the campaign's and the service's one boundary)."""

from __future__ import annotations

import numpy as np
import pytest

from fcservice.control.types import Command, Diagnostics
from fcservice.control.vehicle import NominalVehicle
from fcservice.setpoint import command_to_setpoint, commands_to_setpoints

VEHICLE = NominalVehicle()
ROWS = 6


def _command(rows: int, torque_output: bool, rng: np.random.Generator) -> Command:
    """Thrust and torques spread across the limits, so some rows are clipped and some are not."""
    shape = (rows,)
    flags = rng.random((3, rows)) < 0.2
    return Command(
        thrust=rng.uniform(-0.2, 1.2, shape) * VEHICLE.thrust_max,
        torque=rng.uniform(-1.5, 1.5, (rows, 3)) * VEHICLE.torque_max if torque_output else None,
        attitude=None if torque_output else rng.normal(size=(rows, 4)),
        body_rates=None if torque_output else rng.normal(size=(rows, 3)),
        u=np.zeros((rows, 6)), attitude_reference=np.zeros((rows, 3)),
        diagnostics=Diagnostics("pid", "tuned", flags[0], flags[1], np.repeat(flags[2][:, None], 3, axis=1),
                                np.zeros((rows, 6)), np.zeros((rows, 6))))


def _row(command: Command, r: int) -> Command:
    def pick(value: np.ndarray | None) -> np.ndarray | None:
        return None if value is None else np.asarray(value)[r]

    d = command.diagnostics
    return Command(pick(command.thrust), pick(command.torque), pick(command.attitude), pick(command.body_rates),
                   pick(command.u), pick(command.attitude_reference),
                   Diagnostics(d.law, d.preset, pick(d.tilt_clipped), pick(d.thrust_clipped), pick(d.torque_clipped),
                               pick(d.adaptive_norm), pick(d.switch_offset)))


@pytest.mark.parametrize("torque_output", [True, False])
def test_each_row_is_the_single_vehicle_setpoint(torque_output: bool) -> None:
    command = _command(ROWS, torque_output, np.random.default_rng(5))
    rows = commands_to_setpoints(command, VEHICLE)
    assert rows.clipped.any() and not rows.clipped.all()   # the draw exercises both outcomes
    for r in range(ROWS):
        one = command_to_setpoint(_row(command, r), VEHICLE)
        assert rows.thrust[r] == one.thrust and bool(rows.clipped[r]) == one.clipped
        if torque_output:
            assert rows.torque is not None and tuple(rows.torque[r]) == one.torque
        else:
            assert rows.attitude is not None and rows.body_rates is not None
            assert tuple(rows.attitude[r]) == one.attitude and tuple(rows.body_rates[r]) == one.body_rates
