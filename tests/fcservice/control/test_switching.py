"""Switching law in flight is bumpless: every ordered pair of laws, both outputs.

A recorded flight (BC, hover → 1 m step → circle) is replayed into a FlightController that
switches law every 0.14 s along a route through all 56 ordered pairs of laws (an Eulerian
circuit). Bounds on the change between consecutive commands (250 Hz), at the switch and during
the cross-fade alike: thrust ≤ 0.08 N (1.3 % of the weight), torque ≤ 0.03 N m (2.6 % of the
roll limit), attitude target ≤ 0.6°. A controller swapped without transfer (a fresh one at each
switch) breaks these bounds, so they test the transfer, not the laws' smoothness.
"""

from __future__ import annotations

import numpy as np
import pytest
from flight_harness import fly, mission

from fcservice.control.cascade import FlightController
from fcservice.control.laws import LAWS
from fcservice.control.types import Reference, VehicleState
from plant.frames import quat_conjugate, quat_multiply

RATE = 250
SWITCH_EVERY = 35  # ticks: 0.14 s
TRANSFER_TIME = 0.1  # s, shorter than the default 0.5 s so one replay visits every pair
THRUST_STEP, TORQUE_STEP, ATTITUDE_STEP = 0.08, 0.03, np.radians(0.6)
WARM_UP = 50


def eulerian_route(nodes: tuple[str, ...]) -> list[str]:
    """A closed walk that uses every ordered pair (a, b), a ≠ b, exactly once (Hierholzer)."""
    remaining = {a: [b for b in nodes if b != a] for a in nodes}
    stack, route = [nodes[0]], []
    while stack:
        if remaining[stack[-1]]:
            stack.append(remaining[stack[-1]].pop())
        else:
            route.append(stack.pop())
    return route[::-1]


ROUTE = eulerian_route(LAWS)
REFERENCE = mission(t_step=0.3, t_circle=2.0, radius=0.5, period=6.0)


@pytest.fixture(scope="module")
def recorded():
    ticks = WARM_UP + SWITCH_EVERY * (len(ROUTE) - 1) + 10
    log = fly(FlightController(law="bc", output="torque"), REFERENCE, ticks / RATE)
    assert len(log.t) == ticks
    return log


def replay(log, output: str, transfer: bool) -> dict[str, np.ndarray]:
    fc = FlightController(law=ROUTE[0], output=output, transfer_time=TRANSFER_TIME)
    thrust, torque, attitude = [], [], []
    for k, t in enumerate(log.t):
        hop = (k - WARM_UP) // SWITCH_EVERY + 1
        if k >= WARM_UP and (k - WARM_UP) % SWITCH_EVERY == 0 and hop < len(ROUTE):
            if transfer:
                fc.switch(ROUTE[hop])
            else:
                fc = FlightController(law=ROUTE[hop], output=output)
        m = log.measured[k]
        reference: Reference = REFERENCE(t)
        cmd = fc.update(t, VehicleState(m[:3], m[3:6], m[6:10], m[10:]), reference)
        thrust.append(cmd.thrust)
        torque.append(cmd.torque if cmd.torque is not None else np.zeros(3))
        attitude.append(cmd.attitude if cmd.attitude is not None else np.array([1.0, 0, 0, 0]))
    q = np.array(attitude)
    relative = quat_multiply(quat_conjugate(q[:-1]), q[1:])
    return {
        "thrust": np.abs(np.diff(thrust)),
        "torque": np.abs(np.diff(np.array(torque), axis=0)).max(axis=-1),
        "attitude": 2.0 * np.arccos(np.clip(np.abs(relative[:, 0]), 0.0, 1.0)),
    }


def test_the_route_covers_every_ordered_pair_once():
    pairs = list(zip(ROUTE[:-1], ROUTE[1:]))
    assert len(pairs) == len(set(pairs)) == len(LAWS) * (len(LAWS) - 1)


@pytest.mark.parametrize("output", ["torque", "attitude"])
def test_switching_between_any_two_laws_keeps_the_commands_continuous(recorded, output):
    steps = replay(recorded, output, transfer=True)
    after_warm_up = slice(WARM_UP - 1, None)
    assert steps["thrust"][after_warm_up].max() <= THRUST_STEP
    if output == "torque":
        assert steps["torque"][after_warm_up].max() <= TORQUE_STEP
    else:
        assert steps["attitude"][after_warm_up].max() <= ATTITUDE_STEP


def test_without_the_transfer_the_same_switches_jump(recorded):
    steps = replay(recorded, "torque", transfer=False)
    assert steps["thrust"].max() > 3 * THRUST_STEP
    assert steps["torque"].max() > 3 * TORQUE_STEP


def test_switching_in_closed_loop_keeps_tracking():
    # GIVEN NNFOBC flying the mission, WHEN it is switched to BC, FOBC and NNBC in flight
    schedule = {250: "bc", 500: "fobc", 750: "nnbc"}

    def on_tick(k: int, t: float, fc: FlightController) -> None:
        if k in schedule:
            fc.switch(schedule[k])

    log = fly(FlightController(law="nnfobc", output="torque"), REFERENCE, 4.0, on_tick=on_tick)
    # THEN the flight goes on tracking and the commands never jump
    assert log.finite and len(log.t) == 1000
    assert log.position_error()[log.t > 2.5].max() < 0.15
    assert np.abs(np.diff(log.thrust))[1:].max() <= THRUST_STEP
    assert np.abs(np.diff(log.torque, axis=0))[1:].max() <= TORQUE_STEP
