"""The service's MAVLink boundary against the plant's own decoders: what we send is what the
vehicle flies, and what it reports is what the laws see."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.cascade import FlightController
from fcservice.control.types import Reference, VehicleState
from fcservice.control.vehicle import NominalVehicle
from fcservice.service.vehicle.px4 import PX4, odometry_to_state
from fcservice.setpoint import command_to_setpoint
from plant.autopilot.setpoints import attitude_setpoint_from_mavlink, torque_setpoint_from_mavlink
from plant.frames import euler_to_quat, quat_to_euler

SERVICE = mavlink.MAVLink(None, 1, 191)
VEHICLE = mavlink.MAVLink(None, 1, 1)


def _wire(msg, codec):
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(codec)))


def _command(output: str):
    controller = FlightController(law="pid", output=output)
    state = VehicleState(position=[0.2, -0.1, 1.8], velocity=[0.1, 0.0, 0.0],
                         quaternion=euler_to_quat([0.05, -0.03, 0.4]), body_rates=[0.0, 0.1, -0.2])
    return state, controller.update(0.0, state, Reference(position=[1.0, 0.5, 2.0], yaw=0.5))


def test_attitude_setpoint_reaches_the_plant_as_commanded():
    vehicle = NominalVehicle()
    _, command = _command("attitude")
    msg = PX4().setpoint_message(SERVICE, command_to_setpoint(command, vehicle, (0.0, 1.0)), (1, 1), 3.0)
    wire = _wire(msg, SERVICE)
    setpoint = attitude_setpoint_from_mavlink(wire, 1, 1, None)
    np.testing.assert_allclose(setpoint.q_nwu_flu, command.attitude, atol=1e-6)
    # the attitude's body rates travel with it, in FRD (the PX4 profile's choice, px4.py says why)
    assert wire.type_mask == 0
    np.testing.assert_allclose(setpoint.body_rates_ff, command.body_rates, atol=1e-6)
    assert setpoint.thrust_norm == pytest.approx(float(command.thrust) / vehicle.thrust_max, rel=1e-6)


def test_torque_setpoint_reaches_the_plant_as_commanded_and_thrust_limits_clip():
    vehicle = NominalVehicle()
    _, command = _command("torque")
    setpoint = command_to_setpoint(command, vehicle, (0.0, 0.2))
    msg, clipped = PX4().setpoint_message(SERVICE, setpoint, (1, 1), 3.0), setpoint.clipped
    setpoint = torque_setpoint_from_mavlink(_wire(msg, SERVICE), 1, 1)
    np.testing.assert_allclose(setpoint.torque_norm * vehicle.torque_max, command.torque, atol=1e-6)
    assert setpoint.thrust_norm == pytest.approx(0.2) and clipped


def test_odometry_as_the_plant_sends_it_becomes_the_nwu_flu_state():
    from plant.autopilot.telemetry import ENCODERS

    q = euler_to_quat([0.1, -0.2, 2.0])
    # PX4-style ODOMETRY: pose in LOCAL_NED, velocity and rates in BODY_FRD (plant.autopilot.telemetry)
    position_ned, velocity_ned = np.array([1.0, -2.0, -3.0]), np.array([0.5, 0.2, -0.1])
    from plant.frames import flu_to_frd, ned_to_nwu, quat_nwu_flu_to_ned_frd, quat_to_rotation

    v_nwu = ned_to_nwu(velocity_ned)
    msg = VEHICLE.odometry_encode(
        1_000_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, *position_ned,
        quat_nwu_flu_to_ned_frd(q).tolist(), *flu_to_frd(quat_to_rotation(q).T @ v_nwu),
        *flu_to_frd([0.3, -0.2, 0.1]), [float("nan")] * 21, [float("nan")] * 21)
    state = odometry_to_state(_wire(msg, VEHICLE))
    np.testing.assert_allclose(state.position, [1.0, 2.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(state.velocity, v_nwu, atol=1e-6)
    np.testing.assert_allclose(quat_to_euler(state.quaternion), [0.1, -0.2, 2.0], atol=1e-6)
    np.testing.assert_allclose(state.body_rates, [0.3, -0.2, 0.1], atol=1e-6)
    assert mavlink.MAVLINK_MSG_ID_ODOMETRY in ENCODERS  # the plant speaks the same message
