"""Hover over real UDP on loopback, lockstep: a pymavlink client with its own small controller.

GIVEN a plant whose API link sends to the test's client, WHEN the client streams setpoints,
arms, enters OFFBOARD and flies to a point 1 m up and 0.6 m aside, THEN the vehicle stays within 5 cm for 10 simulated
seconds — in attitude mode (the plant's inner loop) and in torque mode (the test's own).
"""

from __future__ import annotations

import numpy as np
import pytest
from support.autopilot_client import Client, attitude_hover, is_offboard, start_plant, take_off, torque_hover
from pymavlink.dialects.v20 import common as mavlink

HOVER = np.array([0.5, -0.3, 1.0])  # off the take-off point: getting there needs tilt


def tilt(state) -> float:
    """Angle between the body z axis and the vertical [rad]."""
    w, x, y, _ = state.quaternion
    return float(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))


@pytest.mark.parametrize("setpoint_of", [attitude_hover(HOVER), torque_hover(HOVER)], ids=["attitude", "torque"])
async def test_hover_holds_within_5_cm_for_10_simulated_seconds(client: Client, setpoint_of) -> None:
    plant = await start_plant(client)
    try:
        tilts: list[float] = []
        await take_off(client, lambda c, s: (tilts.append(tilt(s)), setpoint_of(c, s))[1], climb_until=3.0)
        assert max(tilts) > np.radians(3.0)  # the inner loops really had to turn the vehicle
        errors: list[float] = []
        start = client.last_odometry.t
        await client.fly(lambda s: setpoint_of(client, s), until=lambda s: s.t >= start + 10.0,
                         on_state=lambda s: errors.append(float(np.max(np.abs(s.position - HOVER)))))
        assert len(errors) >= 2400  # one state per control period: lockstep
        assert max(errors) < 0.05
        assert client.heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert is_offboard(client.heartbeat)
        assert plant.stats.rejected_setpoints == 0
    finally:
        await plant.close()


