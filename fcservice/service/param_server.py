"""The MAVLink parameter protocol of component 191, as a pure handler: message in, messages out.

`handle_param_message(store, msg, ...)` answers PARAM_REQUEST_LIST, PARAM_REQUEST_READ and
PARAM_SET the way QGroundControl and MAVProxy expect:

- a list request is answered with every PARAM_VALUE (index, count), which the shell paces;
- a read by name or index with that PARAM_VALUE, or PARAM_ERROR when there is no such one;
- a write with the new PARAM_VALUE when accepted; when refused (unknown, wrong type, out of
  range) nothing changes, and the answer is the old PARAM_VALUE (when the name exists),
  PARAM_ERROR with the reason's code and a STATUSTEXT saying why.

INT32 values travel in a float field. PX4 and QGroundControl put the integer's bytes there
("bytewise"); ArduPilot and MAVProxy convert the number ("C-cast"). Both are accepted: a value
that is a whole number is read as C-cast, anything else (a denormal, a NaN) as bytewise — the
two readings overlap only at 0, where they agree. A write is answered in the encoding it came in;
lists and reads use bytewise, as PX4 does.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.params import (
    INDEX,
    PARAMETERS,
    Parameter,
    ParamRejected,
    ParamStore,
    Value,
    lookup,
)

Encoding = Literal["bytewise", "ccast"]
MAV_COMP_ID_ALL = 0
#: Parameters fixed for a flight: the loop's rate, the setpoint type, what is flown, and the
#: tilt limit (part of the controller's nominal vehicle).
NOT_IN_FLIGHT = frozenset({"FC_RATE_HZ", "FC_OUTPUT", "FC_SCENARIO", "FC_TILT_MAX"})
_STATUSTEXT_LENGTH = 50


@dataclass(frozen=True)
class ParamReply:
    """What a parameter message leads to: the store after it, the replies, the names changed."""

    store: ParamStore
    messages: tuple[Any, ...]
    changed: tuple[str, ...] = ()


def _param_id(msg: Any) -> str:
    raw = msg.param_id
    text = raw.decode("ascii", errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]


def encode_int32(value: int, encoding: Encoding) -> float:
    """The float that carries an INT32 in PARAM_VALUE/PARAM_SET."""
    if encoding == "bytewise":
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_int32(carried: float) -> tuple[int, Encoding] | None:
    """The INT32 a float field carries and how it was encoded; None when it carries none."""
    if math.isfinite(carried) and carried.is_integer() and abs(carried) < 2**24 and (
        carried == 0.0 or abs(carried) >= 1.1754943508222875e-38  # normal float32: C-cast
    ):
        return int(carried), "ccast"
    try:
        return struct.unpack("<i", struct.pack("<f", carried))[0], "bytewise"
    except OverflowError:
        return None


def param_value_message(param: Parameter, value: Value, encoding: Encoding = "bytewise") -> Any:
    """PARAM_VALUE for one parameter."""
    carried = encode_int32(int(value), encoding) if param.type == "INT32" else float(value)
    return mavlink.MAVLink_param_value_message(
        param.name.encode(), carried, param.mav_type, len(PARAMETERS), INDEX[param.name]
    )


def _statustext(text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> Any:
    return mavlink.MAVLink_statustext_message(severity, text[:_STATUSTEXT_LENGTH].encode())


def _param_error(msg: Any, name: str, index: int, error: int) -> Any:
    header = msg.get_header()
    return mavlink.MAVLink_param_error_message(
        header.srcSystem, header.srcComponent, name.encode()[:16], index, error
    )


def _addressed_to_us(msg: Any, system: int, component: int) -> bool:
    return msg.target_system in (0, system) and msg.target_component in (MAV_COMP_ID_ALL, component)


def list_replies(store: ParamStore) -> tuple[Any, ...]:
    """Every PARAM_VALUE in index order (the answer to PARAM_REQUEST_LIST)."""
    return tuple(param_value_message(p, store[p.name]) for p in PARAMETERS)


def _read(store: ParamStore, msg: Any) -> ParamReply:
    name = _param_id(msg)
    if msg.param_index >= 0:
        if msg.param_index >= len(PARAMETERS):
            return ParamReply(store, (_param_error(
                msg, name, msg.param_index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST),))
        param = PARAMETERS[msg.param_index]
    else:
        try:
            param = lookup(name)
        except ParamRejected as rejected:
            return ParamReply(store, (_param_error(msg, name, -1, rejected.error),))
    return ParamReply(store, (param_value_message(param, store[param.name]),))


def _decode_set_value(param: Parameter, msg: Any) -> tuple[Value, Encoding]:
    if msg.param_type != param.mav_type:
        raise ParamRejected(
            f"{param.name}: wrong type, it is {param.type}",
            mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
        )
    if param.type == "REAL32":
        return float(msg.param_value), "bytewise"
    decoded = decode_int32(float(msg.param_value))
    if decoded is None:
        raise ParamRejected(f"{param.name}: not an INT32", mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
    return decoded


def _set(store: ParamStore, msg: Any, flying: bool) -> ParamReply:
    name = _param_id(msg)
    try:
        param = lookup(name)
    except ParamRejected as rejected:
        return ParamReply(store, (
            _param_error(msg, name, -1, rejected.error),
            _statustext(f"param {name}: no such parameter"),
        ))
    encoding: Encoding = "bytewise"
    try:
        value, encoding = _decode_set_value(param, msg)
        if flying and param.name in NOT_IN_FLIGHT:
            raise ParamRejected(f"{param.name}: not while flying", mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED)
        new_store = store.with_value(param.name, value)
    except ParamRejected as rejected:
        return ParamReply(store, (
            param_value_message(param, store[param.name], encoding),
            _param_error(msg, param.name, INDEX[param.name], rejected.error),
            _statustext(f"param refused: {rejected}"),
        ))
    changed = tuple(p.name for p in PARAMETERS if new_store[p.name] != store[p.name])
    replies = [param_value_message(param, new_store[param.name], encoding)]
    # Other parameters a write changed (FC_PRESET loads gains): tell the ground station too.
    replies += [param_value_message(lookup(n), new_store[n]) for n in changed if n != param.name]
    return ParamReply(new_store, tuple(replies), changed)


def handle_param_message(store: ParamStore, msg: Any, system: int = 1, component: int = 191,
                         flying: bool = False) -> ParamReply | None:
    """Answer one parameter-protocol message; None when it is not one addressed to us.

    `flying` refuses writes that cannot take effect mid-flight (`NOT_IN_FLIGHT`).
    """
    kind = msg.get_type()
    if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
        return None
    if not _addressed_to_us(msg, system, component):
        return None
    if kind == "PARAM_REQUEST_LIST":
        return ParamReply(store, list_replies(store))
    if kind == "PARAM_REQUEST_READ":
        return _read(store, msg)
    return _set(store, msg, flying)
