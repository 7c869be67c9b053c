"""The autopilot's own modes over MAVLink: takeoff, hold, land, and the land failsafe.

The client keeps a setpoint stream going (which a lockstep plant uses as its clock) but the
autopilot flies itself, as PX4 does outside OFFBOARD.
"""

from __future__ import annotations

import numpy as np
from support.autopilot_client import Client, attitude_hover, start_plant, take_off
from pymavlink.dialects.v20 import common as mavlink

LEVEL = (1.0, 0.0, 0.0, 0.0)


def idle(client: Client, state):
    return client.attitude_target(LEVEL, 0.0)


def main_mode(client: Client) -> tuple[int, int]:
    return (client.heartbeat.custom_mode >> 16) & 0xFF, (client.heartbeat.custom_mode >> 24) & 0xFF


async def test_takeoff_hold_and_land_disarms(client: Client) -> None:
    plant = await start_plant(client)
    try:
        client.link.send(client.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 1.2, mavlink.MAV_PARAM_TYPE_REAL32))
        await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        await client.fly(lambda s: idle(client, s), until=lambda s: s.t >= 0.3)
        assert await client.command_ack(mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert await client.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        state = await client.fly(lambda s: idle(client, s), until=lambda s: s.t >= 1.0)
        assert state.position[2] == 0.0  # armed in POSCTL on the ground: idle, no lift-off
        assert await client.command_ack(mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_ACCEPTED
        await client.fly(lambda s: idle(client, s), until=lambda s: main_mode(client) == (4, 3), timeout=20)
        assert any("Takeoff complete" in text for _, text in client.statustexts)
        start = client.last_odometry.t
        heights: list[float] = []
        await client.fly(lambda s: idle(client, s), until=lambda s: s.t >= start + 2.0,
                         on_state=lambda s: heights.append(float(s.position[2])))
        assert np.allclose(heights, 1.2, atol=0.1)
        assert await client.command_ack(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
        await client.fly(lambda s: idle(client, s),
                         until=lambda s: not client.heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                         timeout=20)
        assert plant.core.state.landed and plant.core.state.position[2] == 0.0
        assert any("Landing complete" in text for _, text in client.statustexts)
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
        landed = await client.wait_for(lambda rx: rx.msg.get_type() == "EXTENDED_SYS_STATE")
        assert landed.msg.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    finally:
        await plant.close()


async def test_offboard_loss_with_the_land_action_lands(client: Client) -> None:
    plant = await start_plant(client)
    try:
        client.link.send(client.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", 4.0, mavlink.MAV_PARAM_TYPE_INT32))
        await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        await take_off(client, attitude_hover([0.0, 0.0, 0.6]), climb_until=2.5)
        failsafe = await client.wait_for(lambda rx: rx.msg.get_type() == "STATUSTEXT" and "Failsafe" in rx.msg.text)
        assert "Land" in failsafe.msg.text
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT"
                              and not rx.msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout=10)
        assert plant.core.state.landed
    finally:
        await plant.close()
