"""The PX4 profile's pure decisions, against what PX4 SITL and fcplant were measured to say."""

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.vehicle.profile import NoProfileError, profile_for

PX4_SITL_CAPABILITIES = 0xE8FF  # AUTOPILOT_VERSION.capabilities of PX4 SITL 1.18 (docs/px4.md)
TORQUE_EXTENSION = 1024  # what fcplant adds with its torque extension


def test_torque_output_is_refused_on_real_px4_and_taken_where_advertised():
    px4 = profile_for(12)
    # GIVEN real PX4's capabilities: FTP (32) is set, the old SET_ACTUATOR_TARGET bit is not
    assert px4.torque_support(PX4_SITL_CAPABILITIES).able is False
    assert "SET_ACTUATOR_TARGET" in px4.torque_support(PX4_SITL_CAPABILITIES).why
    # fcplant with its torque extension advertises the bit
    assert px4.torque_support(PX4_SITL_CAPABILITIES | TORQUE_EXTENSION).able is True
    # no AUTOPILOT_VERSION heard: undecided, the heartbeat's mode decides later
    assert px4.torque_support(None).able is None


def test_an_autopilot_without_a_profile_is_named():
    with pytest.raises(NoProfileError):
        profile_for(mavlink.MAV_AUTOPILOT_OPENPILOT)
