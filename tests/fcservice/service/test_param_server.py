"""The parameter protocol as a ground station sees it: frames encoded and decoded by pymavlink."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.param_server import decode_int32, encode_int32, handle_param_message
from fcservice.service.params import INDEX, PARAMETERS, ParamStore

GCS = mavlink.MAVLink(None, 255, 190)
SERVICE = mavlink.MAVLink(None, 1, 191)


def _wire(msg, codec=GCS):
    """The message as a peer receives it (header filled in)."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(codec)))


def _answer(store, msg):
    reply = handle_param_message(store, _wire(msg))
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
        (b"FC_CTRL", 8.0, mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        (b"FC_CTRL", 3.0, mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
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
