"""The ArduPilot profile's pure decisions, against what the ArduCopter SITL was measured to say
(../shared/ardupilot-sitl/README.md, docs/ardupilot.md): frames built by pymavlink."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.types import Reference
from fcservice.service.param_server import handle_param_message
from fcservice.service.params import ParamStore
from fcservice.service.vehicle.ardupilot import GUIDED, GUIDED_NOGPS, RAW_THRUST_BIT
from fcservice.service.vehicle.profile import profile_for, profile_named
from fcservice.setpoint import Setpoint
from plant.frames import euler_to_quat, quat_nwu_flu_to_ned_frd

VEHICLE = mavlink.MAVLink(None, 1, 1)
SITL_PARAMS = {"GUID_OPTIONS": 0.0, "MOT_THST_HOVER": 0.39, "GUID_TIMEOUT": 3.0}  # the SITL's defaults
MODEL_HOVER = 0.32


def _wire(msg, codec=VEHICLE):
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(codec)))


def _attitude(t_ms, q, rates=(0.0, 0.0, 0.0)):
    return _wire(VEHICLE.attitude_quaternion_encode(t_ms, *q, *rates))


def _position(t_ms, xyz, v=(0.0, 0.0, 0.0)):
    return _wire(VEHICLE.local_position_ned_encode(t_ms, *xyz, *v))


def test_heartbeat_autopilot_3_is_ardupilot_and_guided_nogps_is_its_mode_number():
    ardupilot = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert ardupilot.name == "ardupilot" and profile_named("px4").name == "px4"
    assert ardupilot.offboard_command() == (mavlink.MAV_CMD_DO_SET_MODE, (1.0, float(GUIDED_NOGPS)))
    assert ardupilot.in_offboard(20) and not ardupilot.in_offboard(4) and not ardupilot.in_offboard(6 << 16)
    # ArduPilot sends no ODOMETRY (its interval request is DENIED): never asked for
    asked = dict(ardupilot.message_intervals(100))
    assert mavlink.MAVLINK_MSG_ID_ODOMETRY not in asked
    assert asked[mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION] == asked[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 1e4


def test_the_baseline_flies_guided_takes_off_by_nav_takeoff_then_sends_position_targets():
    ardupilot = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert ardupilot.takeoff_command(2.0) is None  # a law takes off by thrust in GUIDED_NOGPS
    # GIVEN a baseline flight: ArduCopter's own position controller flies the reference
    ardupilot.position_control = True
    # THEN GUIDED (4), not GUIDED_NOGPS, is the offboard mode, asked and recognised
    assert ardupilot.offboard_command() == (mavlink.MAV_CMD_DO_SET_MODE, (1.0, float(GUIDED)))
    assert ardupilot.in_offboard(GUIDED) and not ardupilot.in_offboard(GUIDED_NOGPS)
    # the take-off is NAV_TAKEOFF to the height (param7), and GUIDED's thrust semantics do not matter
    assert ardupilot.takeoff_command(2.5) == (mavlink.MAV_CMD_NAV_TAKEOFF, (0.0,) * 6 + (2.5,))
    assert ardupilot.prepare(SITL_PARAMS, MODEL_HOVER, consent=False).refusal is None
    # no attitude target on the ground (it would end GUIDED's take-off), none while taking off
    assert ardupilot.idle_message(VEHICLE, False, 0.0, (1, 1), 1.0) is None
    reference = Reference(position=np.array([1.0, 2.0, 3.0]), velocity=np.array([0.0, 0.5, 0.2]),
                          acceleration=np.array([0.1, 0.0, 0.0]), yaw=0.5, yaw_rate=0.25)
    ardupilot.taking_off = True
    assert ardupilot.position_target_message(VEHICLE, reference, (1, 1), 1.0) is None
    # in the air: the same LOCAL_NED target as PX4's (position, velocity, acceleration, yaw, all used)
    ardupilot.taking_off = False
    sent = _wire(ardupilot.position_target_message(VEHICLE, reference, (1, 1), 1.0))
    px4 = _wire(profile_named("px4").position_target_message(VEHICLE, reference, (1, 1), 1.0))
    assert sent.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and sent.type_mask == 0
    assert sent.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert sent.to_dict() == px4.to_dict()
    np.testing.assert_allclose([sent.x, sent.y, sent.z, sent.vy, sent.afx], [1.0, -2.0, -3.0, -0.5, 0.1], atol=1e-6)


def test_state_is_made_at_each_position_with_the_same_ticks_attitude_in_nwu_flu():
    ardupilot = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    yaw_ned = 0.3
    q_ned = quat_nwu_flu_to_ned_frd(euler_to_quat([0.0, 0.0, -yaw_ned]))
    # no position yet (the EKF has no origin): no state
    assert ardupilot.state_from(_attitude(1000, q_ned)) is None
    t, state = ardupilot.state_from(_position(1000, (1.0, 2.0, -3.0), (0.5, 0.0, -1.0)))
    assert t == pytest.approx(1.0)
    np.testing.assert_allclose(state.position, [1.0, -2.0, 3.0], atol=1e-6)  # NED → NWU
    np.testing.assert_allclose(state.velocity, [0.5, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(np.abs(np.dot(state.quaternion, euler_to_quat([0.0, 0.0, -yaw_ned]))), 1.0, atol=1e-6)
    # an attitude one tick older is carried by its yaw rate to the position's time
    ardupilot.state_from(_attitude(2000, q_ned, (0.0, 0.0, 1.0)))
    _, later = ardupilot.state_from(_position(2010, (0.0, 0.0, 0.0)))
    carried = euler_to_quat([0.0, 0.0, -(yaw_ned + 0.01)])
    assert abs(np.dot(later.quaternion, carried)) == pytest.approx(1.0, abs=1e-6)
    # an attitude too old (its stream stopped) makes no state
    assert ardupilot.state_from(_position(2500, (0.0, 0.0, 0.0))) is None
    with pytest.raises(ValueError):
        ardupilot.state_from(_attitude(3000, (0.0, 0.0, 0.0, 0.0)))


def test_climb_rate_thrust_is_refused_unless_the_user_consents_then_the_bit_alone_is_set():
    ardupilot = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    refused = ardupilot.prepare(SITL_PARAMS, MODEL_HOVER, consent=False)
    assert refused.refusal is not None and "climb-rate" in refused.refusal and "--set-raw-thrust" in refused.refusal
    assert refused.changes == {}
    other_bits = {**SITL_PARAMS, "GUID_OPTIONS": 1.0}
    consented = ardupilot.prepare(other_bits, MODEL_HOVER, consent=True)
    assert consented.refusal is None and consented.changes == {"GUID_OPTIONS": float(1 | RAW_THRUST_BIT)}
    # already raw thrust: nothing to change, consent or not
    ready = ardupilot.prepare({**SITL_PARAMS, "GUID_OPTIONS": 8.0}, MODEL_HOVER, consent=False)
    assert ready.refusal is None and ready.changes == {}
    assert any("GUID_TIMEOUT = 3 s" in note for note in ready.notes)


def test_thrust_is_scaled_by_the_vehicles_hover_thrust_against_the_laws_model():
    ardupilot = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ardupilot.prepare({**SITL_PARAMS, "GUID_OPTIONS": 8.0}, MODEL_HOVER, consent=False)
    hover = Setpoint(MODEL_HOVER, tuple(euler_to_quat([0.0, 0.0, 0.0])), (0.0, 0.0, 0.0), None, False)
    msg = _wire(ardupilot.setpoint_message(VEHICLE, hover, (1, 1), 1.0))
    assert msg.get_type() == "SET_ATTITUDE_TARGET" and msg.thrust == pytest.approx(0.39, abs=1e-6)
    full = Setpoint(1.0, hover.attitude, hover.body_rates, None, False)
    assert _wire(ardupilot.setpoint_message(VEHICLE, full, (1, 1), 1.0)).thrust == 1.0  # never beyond raw 1
    assert ardupilot.prepare({**SITL_PARAMS, "MOT_THST_HOVER": 0.0}, MODEL_HOVER, consent=True).refusal


def test_torque_output_is_refused_whatever_the_vehicle_advertises():
    ardupilot = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert ardupilot.torque_support(None).able is False and ardupilot.torque_support(0xFFFF).able is False


def test_landing_is_the_autopilots_land_mode_and_vehicle_parameters_are_c_cast():
    ardupilot, px4 = profile_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA), profile_named("px4")
    assert ardupilot.landing.by_autopilot and not px4.landing.by_autopilot
    assert ardupilot.land_command() == (mavlink.MAV_CMD_DO_SET_MODE, (1.0, 9.0))
    # ArduPilot: INT32 8 travels as 8.0 (measured); PX4: the integer's bytes
    assert ardupilot.param_value(8.0, mavlink.MAV_PARAM_TYPE_INT32) == 8.0
    assert ardupilot.param_carried(8, mavlink.MAV_PARAM_TYPE_INT32) == 8.0
    bytewise_8 = struct.unpack("<f", struct.pack("<i", 8))[0]
    assert px4.param_value(bytewise_8, mavlink.MAV_PARAM_TYPE_INT32) == 8.0
    assert px4.param_carried(8, mavlink.MAV_PARAM_TYPE_INT32) == bytewise_8


@pytest.mark.parametrize("vehicle, expected", [("bytewise", struct.unpack("<f", struct.pack("<i", 3))[0]),
                                               ("ccast", 3.0)])
def test_qgroundcontrol_reads_the_services_int32_in_its_vehicles_encoding(vehicle, expected):
    qgc = mavlink.MAVLink(None, 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    store = ParamStore.defaults().with_value("FC_CTRL", 3)
    reply = handle_param_message(store, _wire(qgc.param_request_read_encode(1, 191, b"FC_CTRL", -1), qgc),
                                 vehicle_encoding=vehicle)
    (value,) = reply.messages
    assert value.param_value == expected
    # MAVProxy (component 230) reads component 191 C-cast whatever the vehicle
    mavproxy = mavlink.MAVLink(None, 255, 230)
    reply = handle_param_message(store, _wire(mavproxy.param_request_read_encode(1, 191, b"FC_CTRL", -1), mavproxy),
                                 vehicle_encoding=vehicle)
    assert reply.messages[0].param_value == 3.0
