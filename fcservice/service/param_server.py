"""The MAVLink parameter protocol of component 191, as a pure handler: message in, messages out.

`handle_param_message(store, msg, ...)` answers PARAM_REQUEST_LIST, PARAM_REQUEST_READ,
PARAM_SET (and MAVLink FTP, with a refusal) the way QGroundControl and MAVProxy expect:

- a list request is answered with every PARAM_VALUE (index, count), which the shell paces;
- a read by name or index with that PARAM_VALUE, or PARAM_ERROR when there is no such one;
- a write with the new PARAM_VALUE when accepted; when refused (unknown, wrong type, out of
  range) nothing changes, and the answer is the old PARAM_VALUE (when the name exists),
  PARAM_ERROR with the reason's code and a STATUSTEXT saying why.

INT32 values travel in a float field. PX4 puts the integer's bytes there ("bytewise"),
ArduPilot converts the number ("C-cast"), and each ground station decodes one way or the other
by its own rule, so the service chooses per peer and per message:

- QGroundControl, Mission Planner and MAVSDK speak as MAV_COMP_ID_MISSIONPLANNER (190) and
  decode every component of a vehicle by that vehicle's autopilot: PX4 (the plant, a real PX4)
  means bytewise, ArduPilot C-cast. Lists and reads asked by such a peer are answered in the
  vehicle's encoding (`vehicle_encoding`: the autopilot profile's; bytewise before it is known).
- MAVProxy keeps parameters per (system, component) and decodes bytewise only for a component
  whose own heartbeat, sent as component 1, says PX4 — never true of component 191 — so it
  reads C-cast, and writes every parameter whose type it did not learn that way as REAL32
  holding the number. Every other peer (MAVProxy's 230, a pymavlink script) is answered C-cast,
  which is also what a script that prints `param_value` expects.
- A write is decoded from the message alone: an INT32 write is read bytewise or C-cast (a whole
  number is C-cast, a denormal bytewise: the readings overlap only at 0, where they agree); a
  REAL32 write to an INT32 parameter is the number itself (MAVProxy's), refused when it is not
  a whole number. The answer goes in the encoding the write came in.
- A PARAM_VALUE nobody asked for (the guard handing the vehicle to PID) is bytewise; it carries
  FC_CTRL = 0, the same in both encodings.

MAVLink FTP is not served: a request for a file (MAVProxy first asks for ArduPilot's
``@PARAM/param.pck``) gets a NAK at once — FileNotFound — so the ground station falls back
to PARAM_REQUEST_LIST instead of waiting for its FTP time-outs.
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
#: Ground-station components that decode INT32 by the vehicle's autopilot (PX4: bytewise,
#: ArduPilot: C-cast).
VEHICLE_DECODING_PEERS = frozenset({mavlink.MAV_COMP_ID_MISSIONPLANNER})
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
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_int32(carried: float) -> tuple[int, Encoding] | None:
    """The INT32 a float field carries and how it was encoded; None when it carries none."""
    if (
        math.isfinite(carried)
        and carried.is_integer()
        and abs(carried) < 2**24
        and (
            carried == 0.0 or abs(carried) >= 1.1754943508222875e-38  # normal float32: C-cast
        )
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


def peer_encoding(msg: Any, vehicle_encoding: Encoding = "bytewise") -> Encoding:
    """How the sender of a list or read request decodes INT32 values (see the module's rule)."""
    return vehicle_encoding if msg.get_srcComponent() in VEHICLE_DECODING_PEERS else "ccast"


def _statustext(text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> Any:
    return mavlink.MAVLink_statustext_message(severity, text[:_STATUSTEXT_LENGTH].encode())


def _param_error(msg: Any, name: str, index: int, error: int) -> Any:
    header = msg.get_header()
    return mavlink.MAVLink_param_error_message(header.srcSystem, header.srcComponent, name.encode()[:16], index, error)


def _addressed_to_us(msg: Any, system: int, component: int) -> bool:
    return msg.target_system in (0, system) and msg.target_component in (MAV_COMP_ID_ALL, component)


def list_replies(store: ParamStore, encoding: Encoding = "bytewise") -> tuple[Any, ...]:
    """Every PARAM_VALUE in index order (the answer to PARAM_REQUEST_LIST)."""
    return tuple(param_value_message(p, store[p.name], encoding) for p in PARAMETERS)


def _read(store: ParamStore, msg: Any, vehicle_encoding: Encoding) -> ParamReply:
    name = _param_id(msg)
    if msg.param_index >= 0:
        if msg.param_index >= len(PARAMETERS):
            return ParamReply(
                store, (_param_error(msg, name, msg.param_index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST),)
            )
        param = PARAMETERS[msg.param_index]
    else:
        try:
            param = lookup(name)
        except ParamRejected as rejected:
            return ParamReply(store, (_param_error(msg, name, -1, rejected.error),))
    return ParamReply(store, (param_value_message(param, store[param.name], peer_encoding(msg, vehicle_encoding)),))


def _decode_set_value(param: Parameter, msg: Any, vehicle_encoding: Encoding) -> tuple[Value, Encoding]:
    real32 = msg.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    if param.type == "INT32" and real32:
        # The number itself (MAVProxy's write); Parameter.check refuses a fraction.
        return float(msg.param_value), "ccast"
    if msg.param_type != param.mav_type:
        raise ParamRejected(
            f"{param.name}: wrong type, it is {param.type}",
            mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
        )
    if real32:
        return float(msg.param_value), peer_encoding(msg, vehicle_encoding)
    decoded = decode_int32(float(msg.param_value))
    if decoded is None:
        raise ParamRejected(f"{param.name}: not an INT32", mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
    return decoded


def _set(store: ParamStore, msg: Any, flying: bool, vehicle_encoding: Encoding) -> ParamReply:
    name = _param_id(msg)
    try:
        param = lookup(name)
    except ParamRejected as rejected:
        return ParamReply(
            store,
            (
                _param_error(msg, name, -1, rejected.error),
                _statustext(f"param {name}: no such parameter"),
            ),
        )
    encoding = peer_encoding(msg, vehicle_encoding)
    try:
        value, encoding = _decode_set_value(param, msg, vehicle_encoding)
        if flying and param.name in NOT_IN_FLIGHT:
            raise ParamRejected(f"{param.name}: not while flying", mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED)
        new_store = store.with_value(param.name, value)
    except ParamRejected as rejected:
        return ParamReply(
            store,
            (
                param_value_message(param, store[param.name], encoding),
                _param_error(msg, param.name, INDEX[param.name], rejected.error),
                _statustext(f"param refused: {rejected}"),
            ),
        )
    changed = tuple(p.name for p in PARAMETERS if new_store[p.name] != store[p.name])
    replies = [param_value_message(param, new_store[param.name], encoding)]
    # Other parameters a write changed (FC_PRESET loads gains): tell the ground station too.
    replies += [param_value_message(lookup(n), new_store[n], encoding) for n in changed if n != param.name]
    return ParamReply(new_store, tuple(replies), changed)


def handle_param_message(
    store: ParamStore,
    msg: Any,
    system: int = 1,
    component: int = 191,
    flying: bool = False,
    vehicle_encoding: Encoding = "bytewise",
) -> ParamReply | None:
    """Answer one parameter-protocol message; None when it is not one addressed to us.

    `flying` refuses writes that cannot take effect mid-flight (`NOT_IN_FLIGHT`);
    `vehicle_encoding`: how the vehicle's autopilot encodes INT32 (the peers that decode by it).
    """
    kind = msg.get_type()
    if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "FILE_TRANSFER_PROTOCOL"):
        return None
    if not _addressed_to_us(msg, system, component):
        return None
    if kind == "FILE_TRANSFER_PROTOCOL":
        return ParamReply(store, ftp_refusal(msg))
    if kind == "PARAM_REQUEST_LIST":
        return ParamReply(store, list_replies(store, peer_encoding(msg, vehicle_encoding)))
    if kind == "PARAM_REQUEST_READ":
        return _read(store, msg, vehicle_encoding)
    return _set(store, msg, flying, vehicle_encoding)


# MAVLink FTP (https://mavlink.io/en/services/ftp.html): the header of FILE_TRANSFER_PROTOCOL's
# payload, and the opcodes and error codes the refusal uses.
_FTP_HEADER = struct.Struct("<HBBBBBxI")  # seq, session, opcode, size, req_opcode, burst_complete, offset
_FTP_ACK, _FTP_NAK = 128, 129
_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS = 1, 2
_FTP_READS = frozenset({5, 15})  # ReadFile, BurstReadFile: need a session, of which there is none
_FTP_ERR_INVALID_SESSION, _FTP_ERR_UNKNOWN_COMMAND, _FTP_ERR_FILE_NOT_FOUND = 4, 7, 10
_FTP_FILE_REQUESTS = frozenset({3, 4, 6, 11, 14, 16})  # list, open RO/WO, create, CRC32, list+time


def ftp_refusal(msg: Any) -> tuple[Any, ...]:
    """The answer to a MAVLink FTP request when the service serves no files: FileNotFound for a
    file or directory, InvalidSession for a read, an ACK for ending sessions (there are none to
    end), UnknownCommand for anything else. Nothing at all for a payload too short to answer."""
    payload = bytes(msg.payload)
    if len(payload) < _FTP_HEADER.size:
        return ()
    seq, session, opcode, _, _, _, _ = _FTP_HEADER.unpack_from(payload)
    if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
        reply, data = _FTP_ACK, b""
    elif opcode in _FTP_FILE_REQUESTS:
        reply, data = _FTP_NAK, bytes([_FTP_ERR_FILE_NOT_FOUND])
    elif opcode in _FTP_READS:
        reply, data = _FTP_NAK, bytes([_FTP_ERR_INVALID_SESSION])
    else:
        reply, data = _FTP_NAK, bytes([_FTP_ERR_UNKNOWN_COMMAND])
    header = _FTP_HEADER.pack((seq + 1) % 65536, session, reply, len(data), opcode, 0, 0)
    body = (header + data).ljust(251, b"\x00")
    sender = msg.get_header()
    return (mavlink.MAVLink_file_transfer_protocol_message(0, sender.srcSystem, sender.srcComponent, body),)
