"""The batched guard gives `divergence.check`'s verdicts, run by run."""

from __future__ import annotations

import numpy as np

from fcservice.campaign.guard import KINDS, BatchGuard
from fcservice.control.cascade import FlightController
from fcservice.control.divergence import GuardState, bounds_for, check, GuardLimits
from fcservice.control.types import Reference, VehicleState
from plant.frames import euler_to_quat


def test_batched_verdicts_are_those_of_check_for_each_run() -> None:
    # level hover; tilted 80°; 5 m away; spinning at 15 rad/s; a brief tilt that recovers
    positions = np.array([[0, 0, 2], [0, 0, 2], [5, 0, 2], [0, 0, 2], [0, 0, 2.0]])
    tilts = [0.0, np.radians(80), 0.0, 0.0, np.radians(80)]
    spins = [0.0, 0.0, 0.0, 15.0, 0.0]
    reference = Reference(position=np.array([0.0, 0.0, 2.0]))
    runs = len(positions)
    batch = FlightController(law="bc", rate_hz=250.0)
    singles = [FlightController(law="bc", rate_hz=250.0) for _ in range(runs)]
    guard = BatchGuard(runs, batch.config.vehicle, batch.gains)
    limits, bounds = GuardLimits(), bounds_for(batch.config.vehicle, batch.gains)
    states = [GuardState() for _ in range(runs)]
    first_batch, first_single = [None] * runs, [None] * runs
    for k in range(200):
        t = k / 250.0
        tilt = [a if (r != 4 or k < 20) else 0.0 for r, a in enumerate(tilts)]
        q = np.array([euler_to_quat([a, 0.0, 0.0]) for a in tilt])
        rates = np.array([[s, 0.0, 0.0] for s in spins])
        state = VehicleState(positions.astype(float), np.zeros((runs, 3)), q, rates)
        command = batch.update(t, state, reference)
        verdicts = guard.update(t, state.position, state.velocity, state.quaternion, state.body_rates,
                                command, np.broadcast_to(reference.position, (runs, 3)))
        for r in range(runs):
            single = singles[r].update(t, VehicleState(state.position[r], state.velocity[r], q[r], rates[r]),
                                       reference)
            states[r], verdict = check(limits, bounds, states[r], t, VehicleState(
                state.position[r], state.velocity[r], q[r], rates[r]), single, reference.position)
            if verdict is not None and first_single[r] is None:
                first_single[r] = (k, verdict.kind)
            if verdicts[r] >= 0 and first_batch[r] is None:
                first_batch[r] = (k, KINDS[verdicts[r]])
    assert first_batch == first_single
    assert first_single[0] is None and first_single[4] is None
    assert {v[1] for v in first_single if v is not None} >= {"tilt", "position", "rate"}
