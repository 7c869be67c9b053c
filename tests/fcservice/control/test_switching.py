"""Switching law in flight is bumpless: every ordered pair of laws, both outputs.

A recorded flight (BC on a slow circle, r = 0.5 m, 6 s period, entered at its own speed so
the reference is smooth) is replayed into a FlightController that flies law a for 0.12 s,
switches to law b and goes on; all 56 ordered pairs, torque and attitude output. Bound on the
change between consecutive commands (250 Hz) over the 30 ticks after the switch: the larger of
an absolute bound — thrust 0.05 N (0.8 % of the weight), torque 0.02 N m (1.8 % of the roll
limit), attitude target 0.3° — and 1.2 times the largest step either law makes on the same
replay without any switch (the sliding-mode laws chatter by themselves in an open-loop replay;
a switch must not add to that). A controller swapped without transfer (a fresh one at the
switch) breaks the bounds in most pairs, so they test the transfer. A closed-loop flight
switches through four laws with the default 0.5 s cross-fade and keeps tracking.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.flight_harness import circle, fly

from fcservice.control.cascade import FlightController
from fcservice.control.laws import LAWS
from fcservice.control.types import VehicleState
from plant.frames import quat_conjugate, quat_multiply
from plant.scenario import InitialState

WARM_UP, AFTER = 30, 30
THRUST_STEP, TORQUE_STEP, ATTITUDE_STEP = 0.05, 0.02, np.radians(0.3)
RADIUS, PERIOD = 0.5, 6.0
REFERENCE = circle(radius=RADIUS, period=PERIOD)
ON_THE_CIRCLE = InitialState(position=(0.0, 0.0, 2.0), velocity=(0.0, RADIUS * 2 * np.pi / PERIOD, 0.0))
PAIRS = [(a, b) for a in LAWS for b in LAWS if a != b]


@pytest.fixture(scope="module")
def recorded():
    return fly(FlightController(law="bc", output="torque"), REFERENCE, (WARM_UP + AFTER) / 250, initial=ON_THE_CIRCLE)


def command_steps(log, first: str, second: str | None, output: str, transfer: bool = True) -> dict[str, float]:
    """The largest change between consecutive commands from the switch (None: no switch) on."""
    fc = FlightController(law=first, output=output)
    thrust, torque, attitude = [], [], []
    for k, t in enumerate(log.t):
        if k == WARM_UP and second is not None:
            if transfer:
                fc.switch(second)
            else:
                fc = FlightController(law=second, output=output)
        m = log.measured[k]
        cmd = fc.update(t, VehicleState(m[:3], m[3:6], m[6:10], m[10:]), REFERENCE(t))
        if k >= WARM_UP - 1:
            thrust.append(cmd.thrust)
            torque.append(cmd.torque if cmd.torque is not None else np.zeros(3))
            attitude.append(cmd.attitude if cmd.attitude is not None else np.array([1.0, 0, 0, 0]))
    q = np.array(attitude)
    relative = quat_multiply(quat_conjugate(q[:-1]), q[1:])
    return {
        "thrust": float(np.abs(np.diff(thrust)).max()),
        "torque": float(np.abs(np.diff(np.array(torque), axis=0)).max()),
        "attitude": float((2.0 * np.arccos(np.clip(np.abs(relative[:, 0]), 0.0, 1.0))).max()),
    }


BOUNDS = {"thrust": THRUST_STEP, "torque": TORQUE_STEP, "attitude": ATTITUDE_STEP}


@pytest.fixture(scope="module")
def own_steps(recorded):
    """Each law's largest command steps on the replay without a switch, per output."""
    return {output: {law: command_steps(recorded, law, None, output) for law in LAWS} for output in ("torque", "attitude")}


def broken_bounds(recorded, own_steps, output: str, transfer: bool) -> list[str]:
    keys = ("thrust", "torque") if output == "torque" else ("thrust", "attitude")
    own = own_steps[output]
    broken = []
    for first, second in PAIRS:
        steps = command_steps(recorded, first, second, output, transfer)
        for key in keys:
            bound = max(BOUNDS[key], 1.2 * own[first][key], 1.2 * own[second][key])
            if steps[key] > bound:
                broken.append(f"{first} -> {second}: {key} step {steps[key]:.4f} > {bound:.4f}")
    return broken


@pytest.mark.parametrize("output", ["torque", "attitude"])
def test_switching_between_any_two_laws_keeps_the_commands_continuous(recorded, own_steps, output):
    assert broken_bounds(recorded, own_steps, output, transfer=True) == []


def test_without_the_transfer_most_of_the_same_switches_jump(recorded, own_steps):
    assert len(broken_bounds(recorded, own_steps, "torque", transfer=False)) >= len(PAIRS) // 2


def test_switching_in_closed_loop_keeps_tracking():
    # GIVEN NNFOBC on the circle, WHEN it is switched to BC, FOBC and NNBC in flight (0.5 s fades)
    schedule = {150: "bc", 350: "fobc", 550: "nnbc"}

    def on_tick(k: int, t: float, fc: FlightController) -> None:
        if k in schedule:
            fc.switch(schedule[k])

    log = fly(FlightController(law="nnfobc", output="torque"), REFERENCE, 3.2, initial=ON_THE_CIRCLE, on_tick=on_tick)
    # THEN the flight goes on tracking and the commands never jump
    assert log.finite and len(log.t) == 800
    assert log.position_error().max() < 0.1
    settled = log.t[1:] > 0.4  # after the first law's own start on the circle
    assert np.abs(np.diff(log.thrust))[settled].max() <= THRUST_STEP
    assert np.abs(np.diff(log.torque, axis=0))[settled].max() <= TORQUE_STEP
