"""The parameter protocol as a ground station sees it: frames encoded and decoded by pymavlink."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.laws import LAWS
from fcservice.service.param_server import decode_int32, encode_int32, handle_param_message
from fcservice.service.params import INDEX, PARAMETERS, ParamStore

GCS = mavlink.MAVLink(None, 255, 190)
SERVICE = mavlink.MAVLink(None, 1, 191)


def _wire(msg, codec=GCS):
    """The message as a peer receives it (header filled in)."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(codec)))


def _answer(store, msg, codec=GCS):
    reply = handle_param_message(store, _wire(msg, codec))
    assert reply is not None
    return reply, [_wire(m, SERVICE) for m in reply.messages]


def test_list_gives_every_parameter_with_index_and_count():
    reply, out = _answer(ParamStore.defaults(), GCS.param_request_list_encode(1, 191))
    assert [m.param_id for m in out] == [p.name for p in PARAMETERS]
    assert [m.param_index for m in out] == list(range(len(PARAMETERS)))
    assert {m.param_count for m in out} == {len(PARAMETERS)}


def test_messages_for_someone_else_are_ignored():
    assert handle_param_message(ParamStore.defaults(), _wire(GCS.param_request_list_encode(1, 1))) is None
    assert handle_param_message(ParamStore.defaults(), _wire(GCS.heartbeat_encode(6, 8, 0, 0, 4))) is None


def test_read_by_name_and_index_bytewise_int32():
    store = ParamStore.defaults()
    _, (by_name,) = _answer(store, GCS.param_request_read_encode(1, 191, b"FC_CTRL", -1))
    _, (by_index,) = _answer(store, GCS.param_request_read_encode(1, 191, b"", INDEX["FC_CTRL"]))
    for m in (by_name, by_index):
        assert m.param_id == "FC_CTRL" and m.param_type == mavlink.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == store["FC_CTRL"]
    _, (err,) = _answer(store, GCS.param_request_read_encode(1, 191, b"NOPE", -1))
    assert err.get_type() == "PARAM_ERROR" and err.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert err.target_system == 255 and err.target_component == 190


@pytest.mark.parametrize("encoding", ["bytewise", "ccast"])
def test_int32_set_in_either_encoding_is_answered_in_the_same(encoding):
    set_msg = GCS.param_set_encode(1, 191, b"FC_CTRL", encode_int32(1, encoding), mavlink.MAV_PARAM_TYPE_INT32)
    reply, (value,) = _answer(ParamStore.defaults(), set_msg)
    assert reply.store["FC_CTRL"] == 1 and reply.changed == ("FC_CTRL",)
    assert value.get_type() == "PARAM_VALUE" and decode_int32(value.param_value) == (1, encoding)


def test_negative_int32_round_trips_bytewise():
    assert decode_int32(encode_int32(-1, "bytewise")) == (-1, "bytewise")
    assert decode_int32(encode_int32(-1, "ccast")) == (-1, "ccast")


@pytest.mark.parametrize(
    "name, value, ptype, error",
    [
        (b"FC_CTRL", float(len(LAWS)), mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        (b"FC_CTRL", 2.5, mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        (b"FC_TILT_MAX", 30.0, mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        (b"FC_TILT_MAX", 90.0, mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        (b"FC_CTRL", 2.5, mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
    ],
)
def test_refused_set_answers_old_value_error_and_statustext(name, value, ptype, error):
    store = ParamStore.defaults()
    reply, out = _answer(store, GCS.param_set_encode(1, 191, name, value, ptype))
    assert reply.store == store and reply.changed == ()
    kinds = [m.get_type() for m in out]
    assert kinds == ["PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"]
    old = out[0]
    if old.param_type == mavlink.MAV_PARAM_TYPE_INT32:
        assert decode_int32(old.param_value)[0] == store[name.decode()]
    else:
        assert old.param_value == pytest.approx(store[name.decode()])
    assert out[1].error == error
    assert "refused" in out[2].text


def test_unknown_set_is_refused_with_error_and_statustext():
    store = ParamStore.defaults()
    reply, out = _answer(store, GCS.param_set_encode(1, 191, b"FC_NOPE", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert reply.store == store
    assert [m.get_type() for m in out] == ["PARAM_ERROR", "STATUSTEXT"]
    assert out[0].error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_preset_write_announces_every_gain_it_changed():
    reply, out = _answer(ParamStore.defaults(), GCS.param_set_encode(
        1, 191, b"FC_PRESET", encode_int32(0, "bytewise"), mavlink.MAV_PARAM_TYPE_INT32))
    assert out[0].param_id == "FC_PRESET"
    assert {m.param_id for m in out[1:]} == set(reply.changed) - {"FC_PRESET"}
    assert len(out) > 1


def test_rate_cannot_change_in_flight():
    msg = _wire(GCS.param_set_encode(1, 191, b"FC_RATE_HZ", 100.0, mavlink.MAV_PARAM_TYPE_INT32))
    reply = handle_param_message(ParamStore.defaults(), msg, flying=True)
    assert reply.store == ParamStore.defaults()
    assert reply.messages[1].error == mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED


MAVPROXY = mavlink.MAVLink(None, 255, 230)  # MAVProxy's default source component


def test_lists_and_reads_are_bytewise_for_qgroundcontrol_and_ccast_for_mavproxy():
    store = ParamStore.defaults()
    for codec, decode in ((GCS, lambda v: struct.unpack("<i", struct.pack("<f", v))[0]), (MAVPROXY, float)):
        _, listed = _answer(store, codec.param_request_list_encode(1, 191), codec)
        _, (read,) = _answer(store, codec.param_request_read_encode(1, 191, b"FC_CTRL", -1), codec)
        for m in (listed[INDEX["FC_CTRL"]], read):
            assert m.param_type == mavlink.MAV_PARAM_TYPE_INT32 and decode(m.param_value) == store["FC_CTRL"]
        tilt = listed[INDEX["FC_TILT_MAX"]]
        assert tilt.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and tilt.param_value == pytest.approx(35.0)


def test_mavproxy_real32_write_of_an_int32_is_the_number_answered_ccast():
    # MAVProxy writes a parameter it decoded C-cast as REAL32 holding the number.
    set_msg = MAVPROXY.param_set_encode(1, 191, b"FC_CTRL", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    reply, (value,) = _answer(ParamStore.defaults(), set_msg, MAVPROXY)
    assert reply.store["FC_CTRL"] == 2 and reply.changed == ("FC_CTRL",)
    assert value.param_type == mavlink.MAV_PARAM_TYPE_INT32 and value.param_value == 2.0


def _ftp(opcode: int, seq: int = 7, data: bytes = b""):
    payload = struct.pack("<HBBBBBxI", seq, 0, opcode, len(data), 0, 0, 0) + data
    return MAVPROXY.file_transfer_protocol_encode(0, 1, 191, payload.ljust(251, b"\x00"))


@pytest.mark.parametrize("opcode, answer, error", [
    (4, 129, 10),   # OpenFileRO "@PARAM/param.pck" -> NAK FileNotFound
    (3, 129, 10),   # ListDirectory -> NAK FileNotFound
    (15, 129, 4),   # BurstReadFile -> NAK InvalidSession
    (1, 128, None),  # TerminateSession -> ACK
    (99, 129, 7),   # not an opcode -> NAK UnknownCommand
])
def test_ftp_requests_are_answered_at_once_to_their_sender(opcode, answer, error):
    store = ParamStore.defaults()
    reply, (out,) = _answer(store, _ftp(opcode, data=b"@PARAM/param.pck"), MAVPROXY)
    assert reply.store == store and out.get_type() == "FILE_TRANSFER_PROTOCOL"
    assert (out.target_system, out.target_component) == (255, 230)
    seq, _, code, size, req_opcode, _, _ = struct.unpack_from("<HBBBBBxI", bytes(out.payload))
    assert (seq, code, req_opcode) == (8, answer, opcode)
    assert list(bytes(out.payload)[12:12 + size]) == ([] if error is None else [error])
