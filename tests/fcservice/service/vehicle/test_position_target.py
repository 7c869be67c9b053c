"""The baseline's setpoint: the PX4 profile asks PX4's position controller to fly a reference."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import Reference
from fcservice.service.vehicle.profile import profile_for


def test_the_reference_becomes_one_local_ned_position_target_with_every_field_used() -> None:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    # GIVEN a reference in NWU: 1 m north, 2 m west, 3 m up, moving west and up, accelerating
    # north, heading 30° to the west of north and turning west (counter-clockwise seen from above)
    reference = Reference(
        position=np.array([1.0, 2.0, 3.0]),
        velocity=np.array([0.0, 0.5, 0.2]),
        acceleration=np.array([0.1, 0.0, 0.0]),
        yaw=math.radians(30),
        yaw_rate=0.25,
    )
    msg = profile_for(12).position_target_message(mav, reference, (1, 1), 12.5)
    decoded = mav.decode(bytearray(msg.pack(mav)))
    # THEN PX4 gets it in LOCAL_NED: y and z (and their rates) flipped, heading and its rate too
    assert decoded.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert decoded.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED and decoded.type_mask == 0
    assert (decoded.target_system, decoded.target_component, decoded.time_boot_ms) == (1, 1, 12500)
    np.testing.assert_allclose([decoded.x, decoded.y, decoded.z], [1.0, -2.0, -3.0])
    np.testing.assert_allclose([decoded.vx, decoded.vy, decoded.vz], [0.0, -0.5, -0.2], atol=1e-7)
    np.testing.assert_allclose([decoded.afx, decoded.afy, decoded.afz], [0.1, 0.0, 0.0], atol=1e-7)
    assert math.isclose(decoded.yaw, math.radians(-30), rel_tol=1e-6)
    assert math.isclose(decoded.yaw_rate, -0.25, rel_tol=1e-6)
