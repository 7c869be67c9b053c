"""Position targets (SET_POSITION_TARGET_LOCAL_NED): validated, then followed by the autopilot's
own position controller with the target's velocity and acceleration as feed-forward.

GIVEN a target moving on a circle, WHEN the vehicle follows it with and without the
feed-forward, THEN the feed-forward makes it lag less (what PX4's OFFBOARD and ArduCopter's
GUIDED do with a trajectory's derivatives); over real UDP a lockstep plant in OFFBOARD climbs
to and holds a position target.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from plant import frames
from plant.autopilot.core import AutopilotCore, PositionSetpoint
from plant.autopilot.setpoints import InvalidSetpoint, position_setpoint_from_mavlink
from plant.params import VehicleParams
from plant.scenario import InitialState
from plant.simulator import Simulator
from support.autopilot_client import Client, start_plant

POSITION, VELOCITY, ACCELERATION, YAW, YAW_RATE = 0b111, 0b111 << 3, 0b111 << 6, 1 << 10, 1 << 11  # ignore bits
POSITION_ONLY = VELOCITY | ACCELERATION | YAW_RATE
VELOCITY_ONLY = POSITION | ACCELERATION | YAW_RATE


def target(**overrides):
    fields = dict(
        target_system=1,
        target_component=1,
        coordinate_frame=mavlink.MAV_FRAME_LOCAL_NED,
        type_mask=0,
        x=1.0,
        y=2.0,
        z=-3.0,
        vx=0.1,
        vy=0.2,
        vz=-0.3,
        afx=0.01,
        afy=0.02,
        afz=-0.03,
        yaw=0.5,
    )
    fields.update(overrides)
    return SimpleNamespace(**fields)


def test_a_full_target_is_converted_from_ned() -> None:
    sp = position_setpoint_from_mavlink(target(), 1, 1, (0.0, 0.0, 0.0), 0.0)
    assert np.allclose(sp.position_nwu, [1.0, -2.0, 3.0])
    assert np.allclose(sp.velocity_nwu, [0.1, -0.2, 0.3])
    assert np.allclose(sp.acceleration_nwu, [0.01, -0.02, 0.03])
    assert sp.yaw == pytest.approx(-0.5) and sp.held == (True, True, True)


def test_the_type_mask_is_honoured_field_by_field() -> None:
    here = (4.0, 5.0, 6.0)
    sp = position_setpoint_from_mavlink(target(type_mask=POSITION_ONLY, vx=math.nan), 1, 1, here, 0.7)
    assert sp.velocity_nwu == (0.0, 0.0, 0.0) and sp.acceleration_nwu == (0.0, 0.0, 0.0)
    moving = position_setpoint_from_mavlink(target(type_mask=VELOCITY_ONLY | YAW, x=math.nan), 1, 1, here, 0.7)
    assert moving.held == (False, False, False) and moving.position_nwu == here
    assert np.allclose(moving.velocity_nwu, [0.1, -0.2, 0.3]) and moving.yaw == 0.7


@pytest.mark.parametrize(
    "overrides, why",
    [
        (dict(target_system=2), "setpoint for 2/1"),
        (dict(coordinate_frame=mavlink.MAV_FRAME_BODY_NED), "frame 8"),
        (dict(type_mask=512), "force"),
        (dict(type_mask=POSITION | VELOCITY | ACCELERATION), "ignores the position, the velocity and the acceleration"),
        (dict(z=math.inf), "position is not finite"),
    ],
)
def test_a_bad_target_is_refused_with_the_reason(overrides, why) -> None:
    with pytest.raises(InvalidSetpoint, match=why):
        position_setpoint_from_mavlink(target(**overrides), 1, 1, (0.0, 0.0, 0.0), 0.0)


def _circle(t: float, radius: float = 1.0, omega: float = 1.0, height: float = 2.0):
    c, s = math.cos(omega * t), math.sin(omega * t)
    position = (radius * c, radius * s, height)
    velocity = (-radius * omega * s, radius * omega * c, 0.0)
    acceleration = (-radius * omega**2 * c, -radius * omega**2 * s, 0.0)
    return position, velocity, acceleration


def _circle_error(feed_forward: bool) -> float:
    """RMS distance to a target on a 1 m circle at 1 rad/s over its second half lap [m]."""
    simulator = Simulator(VehicleParams())
    simulator.reset(InitialState(position=(1.0, 0.0, 2.0)))
    core = AutopilotCore(simulator)
    core.set_armed(True)
    errors = []
    for _ in range(round(2 * math.pi / core.control_period)):
        position, velocity, acceleration = _circle(core.state.t)
        zero = (0.0, 0.0, 0.0)
        state = core.step(
            PositionSetpoint(
                position,
                0.0,
                velocity_nwu=velocity if feed_forward else zero,
                acceleration_nwu=acceleration if feed_forward else zero,
            )
        )
        if state.t > math.pi:
            errors.append(float(np.linalg.norm(state.position - np.asarray(_circle(state.t)[0]))))
    return float(np.sqrt(np.mean(np.square(errors))))


def test_the_feed_forward_makes_a_moving_target_followed_closely() -> None:
    with_ff, without = _circle_error(True), _circle_error(False)
    assert with_ff < 0.5 * without, f"RMS {with_ff:.3f} m with feed-forward, {without:.3f} m without"
    assert with_ff < 0.1


def test_an_axis_not_held_follows_its_velocity() -> None:
    simulator = Simulator(VehicleParams())
    simulator.reset(InitialState(position=(0.0, 0.0, 2.0)))
    core = AutopilotCore(simulator)
    core.set_armed(True)
    setpoint = PositionSetpoint((0.0, 0.0, 2.0), 0.0, velocity_nwu=(0.5, 0.0, 0.0), held=(False, True, True))
    for _ in range(round(4.0 / core.control_period)):
        state = core.step(setpoint)
    assert state.velocity[0] == pytest.approx(0.5, abs=0.03)
    assert abs(state.position[1]) < 0.02 and state.position[2] == pytest.approx(2.0, abs=0.05)


async def test_offboard_flies_to_a_position_target_over_udp(client: Client) -> None:
    plant = await start_plant(client)
    goal_ned = (0.5, -0.4, -1.5)

    def position_target(state) -> mavlink.MAVLink_message:
        return client.mav.set_position_target_local_ned_encode(
            client._stamp_ms(),
            1,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            POSITION_ONLY,
            *goal_ned,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    try:
        await client.fly(position_target, until=lambda s: s.t >= 0.3)
        assert await client.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert await client.command_ack(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_ACCEPTED
        state = await client.fly(position_target, until=lambda s: s.t >= 6.0)
        assert np.allclose(state.position, frames.ned_to_nwu(goal_ned), atol=0.05)
        assert plant.stats.rejected_setpoints == 0 and plant.stats.accepted_setpoints > 1000
    finally:
        await plant.close()
