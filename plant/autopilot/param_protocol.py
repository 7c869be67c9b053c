"""The MAVLink parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET.

Wiring only: the parameters, their ranges and their encodings are :mod:`plant.autopilot.params`';
the vehicle applies a value (:meth:`Vehicle.set_parameter`). Every PARAM_SET is answered with
the parameter's PARAM_VALUE, a refused one also with PARAM_ERROR and a STATUSTEXT saying why.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot import params as plant_params
from plant.autopilot.vehicle import Vehicle
from plant.link import MavlinkLink

__all__ = ["on_param_request_list", "on_param_request_read", "on_param_set"]


def _send_value(link: MavlinkLink, vehicle: Vehicle, index: int) -> None:
    spec = vehicle.parameters[index]
    value = plant_params.encode_param_value(spec, vehicle.values[spec.name], bytewise=not vehicle.fidelity.ardupilot)
    link.send(link.mav.param_value_encode(spec.name.encode(), value, spec.mav_type, len(vehicle.parameters), index))


def _send_error(link: MavlinkLink, msg: mavlink.MAVLink_message, name: str, index: int, error: int) -> None:
    link.send(
        link.mav.param_error_encode(msg.get_srcSystem(), msg.get_srcComponent(), name.encode()[:16], index, error)
    )


def _name(raw: bytes | str) -> str:
    return (raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw).rstrip("\x00")


def on_param_request_list(link: MavlinkLink, vehicle: Vehicle, msg: mavlink.MAVLink_message) -> None:
    for index in range(len(vehicle.parameters)):
        _send_value(link, vehicle, index)


def on_param_request_read(link: MavlinkLink, vehicle: Vehicle, msg: mavlink.MAVLink_message) -> None:
    names = [spec.name for spec in vehicle.parameters]
    name = _name(msg.param_id)
    if 0 <= msg.param_index < len(names):
        _send_value(link, vehicle, msg.param_index)
    elif msg.param_index < 0 and name in names:
        _send_value(link, vehicle, names.index(name))
    else:
        _send_error(link, msg, name, msg.param_index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)


def on_param_set(link: MavlinkLink, vehicle: Vehicle, msg: mavlink.MAVLink_message) -> None:
    names = [spec.name for spec in vehicle.parameters]
    name = _name(msg.param_id)
    if name not in names:
        _send_error(link, msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
        vehicle.say(mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {name}")
        return
    index = names.index(name)
    try:
        vehicle.set_parameter(name, msg.param_value)
    except ValueError as why:  # ParamError, or a vehicle the physics refuses
        rebuild = vehicle.parameters[index].applies == "rebuild"
        error = (
            mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED
            if vehicle.modes.armed and rebuild
            else mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        )
        _send_value(link, vehicle, index)
        _send_error(link, msg, name, index, error)
        vehicle.say(mavlink.MAV_SEVERITY_WARNING, str(why))
        return
    _send_value(link, vehicle, index)
