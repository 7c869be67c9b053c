"""MAVLink 2 signing in plant.link and the plant: what is refused, counted, and what still flies."""

from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.autopilot_client import Client, attitude_hover
from plant.autopilot import params as plant_params
from plant.autopilot.server import PlantConfig, PlantServer
from plant.cli import build_parser, config_from_args, main
from plant.link import MavlinkLink, SigningKeyError, load_signing_key
from support.ground_station import KEY, OTHER_KEY, Sender, signer


def arm_command(codec: mavlink.MAVLink) -> bytes:
    return codec.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(codec)


def heartbeat(codec: mavlink.MAVLink) -> bytes:
    return codec.heartbeat_encode(6, 8, 0, 0, 4).pack(codec)


async def received(link: MavlinkLink, sender: Sender, *frames: bytes) -> list[str]:
    """Send ``frames`` then a marker HEARTBEAT (always allowed); the types that got through before it."""
    marker = signer(KEY, system=77)
    sender.send(*frames, heartbeat(marker))
    types: list[str] = []
    async with asyncio.timeout(5.0):
        async for rx in link.messages():
            if rx.msg.get_srcSystem() == 77:
                return types
            types.append(rx.msg.get_type())
    raise AssertionError("link closed")


# ---------------------------------------------------------------- the key file


def test_load_signing_key_reads_64_hex_characters(tmp_path) -> None:
    path = tmp_path / "key"
    path.write_text(KEY.hex().upper() + "\n")
    assert load_signing_key(path) == KEY


@pytest.mark.parametrize(
    ("text", "words"),
    [("00" * 31, "found 62"), ("zz" * 32, "not hexadecimal"), ("", "found 0"), ("00" * 33, "found 66"),
     ("00 " * 21 + "0", "not hexadecimal")],
)
def test_a_bad_key_file_is_a_readable_error(tmp_path, text: str, words: str) -> None:
    path = tmp_path / "key"
    path.write_text(text)
    with pytest.raises(SigningKeyError, match=words):
        load_signing_key(path)


def test_a_missing_or_binary_key_file_is_a_readable_error(tmp_path) -> None:
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_signing_key(tmp_path / "absent")
    binary = tmp_path / "binary"
    binary.write_bytes(bytes(range(128, 192)))
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_signing_key(binary)
    assert issubclass(SigningKeyError, ValueError)


def test_fcplant_signing_key_option(tmp_path, capsys) -> None:
    path = tmp_path / "key"
    path.write_text(KEY.hex())
    config = config_from_args(build_parser().parse_args(["--signing-key", str(path)]))
    assert config.signing_key == KEY
    assert config_from_args(build_parser().parse_args([])).signing_key is None
    path.write_text("not a key")
    assert main(["--signing-key", str(path), "--no-gcs", "--api-bind", "127.0.0.1:0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fcplant: error: signing key")


# ---------------------------------------------------------------- the link


async def test_signed_links_talk_and_every_frame_sent_is_signed() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as server:
        port = server.local_address[1]
        async with await MavlinkLink.open(f"udpout:127.0.0.1:{port}", system=255, component=190,
                                          signing_key=KEY, signing_link_id=3) as client:
            assert client.signing and server.signing
            client.send(client.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            async with asyncio.timeout(5.0):
                rx = await anext(server.messages())
            assert rx.msg.get_type() == "COMMAND_LONG" and rx.msg._signed
            assert rx.raw[2] & mavlink.MAVLINK_IFLAG_SIGNED and rx.raw[-13] == 3
            server.send(server.mav.heartbeat_encode(2, 12, 0, 0, 4))
            async with asyncio.timeout(5.0):
                back = await anext(client.messages())
            assert back.msg._signed
            assert server.stats.rx_unsigned == server.stats.rx_bad_signature == server.stats.rx_replayed == 0


async def test_unsigned_frames_but_heartbeat_are_refused_and_counted() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as link:
        sender = Sender(link.local_address)
        plain = signer(None)
        param_set = plain.param_set_encode(1, 1, b"COM_OF_LOSS_T", 5.0, mavlink.MAV_PARAM_TYPE_REAL32).pack(plain)
        setpoint = plain.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(plain)
        types = await received(link, sender, arm_command(plain), param_set, setpoint, heartbeat(plain))
        assert types == ["HEARTBEAT"]
        assert link.stats.rx_unsigned == 3
        sender.close()


async def test_wrong_key_altered_frame_and_unknown_ids_are_refused() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as link:
        sender = Sender(link.local_address)
        good = signer(KEY)
        altered = bytearray(arm_command(good))
        altered[-1] ^= 0x01  # one bit of the signature
        unknown = bytearray(heartbeat(signer(None)))
        unknown[7:10] = (60000).to_bytes(3, "little")  # a message id the dialect does not have
        types = await received(link, sender, arm_command(signer(OTHER_KEY)), bytes(altered), bytes(unknown))
        assert types == []
        assert link.stats.rx_bad_signature == 2 and link.stats.rx_unsigned == 1
        sender.close()


async def test_replays_are_refused_from_any_source_port() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as link:
        first, second = Sender(link.local_address), Sender(link.local_address)
        codec = signer(KEY)
        frame = arm_command(codec)
        assert await received(link, first, frame) == ["COMMAND_LONG"]
        assert await received(link, first, frame) == []
        assert await received(link, second, frame) == []  # a new port does not make it new
        assert link.stats.rx_replayed == 2
        assert await received(link, second, arm_command(codec)) == ["COMMAND_LONG"]  # the sender goes on
        first.close()
        second.close()


async def test_links_sharing_their_streams_refuse_a_replay_heard_on_the_other() -> None:
    streams: dict = {}
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY, signing_streams=streams) as gcs, \
            await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY, signing_streams=streams) as api:
        to_gcs, to_api = Sender(gcs.local_address), Sender(api.local_address)
        frame = arm_command(signer(KEY))
        assert await received(gcs, to_gcs, frame) == ["COMMAND_LONG"]
        assert await received(api, to_api, frame) == []
        assert api.stats.rx_replayed == 1
        to_gcs.close()
        to_api.close()


async def test_an_old_frame_of_a_stream_never_heard_is_refused() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as link:
        sender = Sender(link.local_address)
        old = signer(KEY, link_id=9)
        old.signing.timestamp -= 2 * 60 * 100_000  # two minutes ago
        assert await received(link, sender, arm_command(old)) == []
        assert link.stats.rx_replayed == 1
        sender.close()


async def test_a_forged_far_future_frame_does_not_lock_out_the_real_sender() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as link:
        sender = Sender(link.local_address)
        forger = signer(OTHER_KEY)
        forger.signing.timestamp += 10**12  # same stream (link 0, 255/190), far future, wrong key
        real = signer(KEY)
        assert await received(link, sender, arm_command(forger), arm_command(real)) == ["COMMAND_LONG"]
        assert link.stats.rx_bad_signature == 1
        sender.close()


async def test_mavlink1_frames_are_refused_even_heartbeats() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY) as link:
        sender = Sender(link.local_address)
        plain = signer(None)
        v1 = [plain.heartbeat_encode(6, 8, 0, 0, 4).pack(plain, force_mavlink1=True),
              plain.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(plain, force_mavlink1=True)]
        assert v1[0][0] == mavlink.PROTOCOL_MARKER_V1
        assert await received(link, sender, *v1) == []
        assert link.stats.rx_mavlink1 == 2
        sender.close()


async def test_without_a_key_signed_and_unsigned_frames_both_pass() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0") as link:
        sender = Sender(link.local_address)
        assert not link.signing
        types = await received(link, sender, arm_command(signer(OTHER_KEY)), arm_command(signer(None)))
        assert types == ["COMMAND_LONG", "COMMAND_LONG"]
        sender.close()


# ---------------------------------------------------------------- the plant


async def test_a_signing_plant_obeys_only_signed_commands_setpoints_and_parameters() -> None:
    client = Client(await MavlinkLink.open("udpin:127.0.0.1:0", signing_key=KEY))
    plant = PlantServer(PlantConfig(api=client.url_for_plant, gcs="udpin:127.0.0.1:0", lockstep=True,
                                    signing_key=KEY))
    await plant.__aenter__()
    try:
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT" and rx.msg._signed)
        # An intruder on the GCS port, unsigned: arm, OFFBOARD, a full-thrust setpoint, a parameter.
        intruder = Sender(plant.gcs_link.local_address)
        plain = signer(None)
        intruder.send(
            arm_command(plain),
            plain.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0).pack(plain),
            plain.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 1.0).pack(plain),
            plain.param_set_encode(1, 1, b"COM_OF_LOSS_T", 9.0, mavlink.MAV_PARAM_TYPE_REAL32).pack(plain),
        )
        # The signed client flies; its first ARM reply proves the intruder's frames were handled first.
        setpoint = attitude_hover([0.0, 0.0, 1.0])
        await client.fly(lambda s: setpoint(client, s), until=lambda s: s.t >= 0.2)
        assert plant.gcs_link.stats.rx_unsigned == 4
        assert not plant.modes.armed and plant.stats.accepted_setpoints > 0
        assert plant.values["COM_OF_LOSS_T"] == plant_params.default_values()["COM_OF_LOSS_T"]
        assert await client.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert plant.modes.armed
        intruder.close()
    finally:
        await plant.close()
        await client.close()
