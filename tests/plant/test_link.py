"""plant.link: URLs, UDP/TCP round trips on loopback, bad bytes, the bounded queue, tlogs."""

from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import common as mavlink

from plant.link import LinkAddress, LinkUrlError, MavlinkLink, TlogWriter, parse_url, read_tlog


def heartbeat(link: MavlinkLink) -> mavlink.MAVLink_message:
    return link.mav.heartbeat_encode(18, 8, 0, 0, 4)


async def next_message(link: MavlinkLink, timeout: float = 2.0):
    async with asyncio.timeout(timeout):
        async for rx in link.messages():
            return rx
    raise AssertionError("link closed")


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("udpin:0.0.0.0:14540", LinkAddress("udpin", "0.0.0.0", 14540)),
        ("udpin://127.0.0.1:0", LinkAddress("udpin", "127.0.0.1", 0)),
        ("udp:127.0.0.1:5", LinkAddress("udpin", "127.0.0.1", 5)),
        ("udpout:plant:14550", LinkAddress("udpout", "plant", 14550)),
        ("udpout:127.0.0.1:14540?bind=0.0.0.0:14580", LinkAddress("udpout", "127.0.0.1", 14540, "0.0.0.0", 14580)),
        ("tcp:localhost:5760", LinkAddress("tcp", "localhost", 5760)),
    ],
)
def test_parse_url_accepts_the_documented_forms(url: str, expected: LinkAddress) -> None:
    assert parse_url(url) == expected


@pytest.mark.parametrize(
    ("url", "words"),
    [
        ("127.0.0.1:14540", "scheme"),
        ("serial:/dev/ttyUSB0:57600", "unknown scheme"),
        ("udpin:14540", "HOST:PORT"),
        ("udpin:host:abc", "not a number"),
        ("udpin:host:70000", "outside"),
        ("udpout:host:0", "cannot be 0"),
        ("udpin:host:1?bind=a:2", "only udpout"),
        ("udpout:host:1?foo=a:2", "only udpout"),
    ],
)
def test_parse_url_rejects_with_a_readable_message(url: str, words: str) -> None:
    with pytest.raises(LinkUrlError, match=words) as info:
        parse_url(url)
    assert isinstance(info.value, ValueError)
    assert url in str(info.value)


async def test_udpout_to_udpin_and_reply_to_the_peer_heard() -> None:
    server = await MavlinkLink.open("udpin:127.0.0.1:0", system=1, component=1)
    port = server.local_address[1]
    client = await MavlinkLink.open(f"udpout:127.0.0.1:{port}", system=1, component=191)
    try:
        client.send(heartbeat(client))
        rx = await next_message(server)
        assert rx.msg.get_type() == "HEARTBEAT"
        assert rx.msg.get_srcComponent() == 191
        assert rx.raw[0] == mavlink.PROTOCOL_MARKER_V2  # MAVLink 2 framing always
        assert rx.addr[1] == client.local_address[1]
        server.send(server.mav.heartbeat_encode(2, 12, 0, 0, 3))  # goes to the peer heard
        back = await next_message(client)
        assert back.msg.get_type() == "HEARTBEAT" and back.msg.get_srcComponent() == 1
        assert server.stats.peers == (rx.addr,)
        assert client.stats.tx_messages == 1 and server.stats.rx_messages == 1
    finally:
        await client.close()
        await server.close()


async def test_bad_bytes_are_counted_and_do_not_hide_the_next_good_frame() -> None:
    server = await MavlinkLink.open("udpin:127.0.0.1:0")
    port = server.local_address[1]
    client = await MavlinkLink.open(f"udpout:127.0.0.1:{port}")
    try:
        good = heartbeat(client).pack(client.mav)
        # A datagram of garbage, one whose header claims more bytes than it has, one with a bad CRC.
        client.send_raw(b"\x01\x02\x03garbage")
        client.send_raw(bytes([0xFD, 200, 0, 0, 0, 1, 1, 0, 0, 0]))
        client.send_raw(good[:-1] + bytes([good[-1] ^ 0xFF]))
        client.send_raw(good)
        rx = await next_message(server)
        assert rx.raw == good
        assert server.stats.rx_messages == 1
        assert server.stats.rx_bad_bytes >= 10 + 10 + len(good)
        assert len(server.stats.peers) == 1  # only the good frame made the sender a peer
    finally:
        await client.close()
        await server.close()


async def test_a_full_queue_drops_the_oldest_and_counts_it() -> None:
    server = await MavlinkLink.open("udpin:127.0.0.1:0", queue_size=3)
    client = await MavlinkLink.open(f"udpout:127.0.0.1:{server.local_address[1]}")
    try:
        for _ in range(5):
            client.send(heartbeat(client))
        async with asyncio.timeout(2.0):
            while server.stats.rx_messages < 5:
                await asyncio.sleep(0.01)
        assert server.stats.rx_dropped == 2
        first = await next_message(server)
        assert first.msg.get_seq() == 2  # 0 and 1 were dropped
    finally:
        await client.close()
        await server.close()


async def test_udpin_without_peers_counts_what_it_could_not_send() -> None:
    link = await MavlinkLink.open("udpin:127.0.0.1:0")
    try:
        link.send(heartbeat(link))
        assert link.stats.tx_messages == 0 and link.stats.tx_errors == 1
    finally:
        await link.close()


async def test_close_ends_the_message_stream() -> None:
    link = await MavlinkLink.open("udpin:127.0.0.1:0")
    await link.close()
    assert [rx async for rx in link.messages()] == []
    link.send(heartbeat(link))  # a send after close is a no-op, not an error
    assert link.closed


async def test_binding_a_port_in_use_is_a_readable_error() -> None:
    first = await MavlinkLink.open("udpin:127.0.0.1:0")
    try:
        with pytest.raises(LinkUrlError, match="cannot bind"):
            await MavlinkLink.open(f"udpin:127.0.0.1:{first.local_address[1]}")
    finally:
        await first.close()


async def test_tcp_client_round_trip() -> None:
    received: list[bytes] = []

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        data = await reader.read(280)
        received.append(data)
        writer.write(data)  # echo
        await writer.drain()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    link = await MavlinkLink.open(f"tcp:127.0.0.1:{port}")
    try:
        async with asyncio.timeout(2.0):
            while link.local_address is None:
                await asyncio.sleep(0.01)
        link.send(heartbeat(link))
        rx = await next_message(link)
        assert rx.msg.get_type() == "HEARTBEAT"
        assert received and received[0] == rx.raw
    finally:
        await link.close()
        server.close()
        await server.wait_closed()


async def test_tlog_records_both_directions_and_reads_back(tmp_path) -> None:
    path = tmp_path / "flight.tlog"
    server = await MavlinkLink.open("udpin:127.0.0.1:0", system=1, component=1)
    with TlogWriter(path) as tlog:
        client = await MavlinkLink.open(f"udpout:127.0.0.1:{server.local_address[1]}", tlog=tlog)
        try:
            client.send(heartbeat(client))
            client.send(client.mav.statustext_encode(6, b"hello"))
            await next_message(server)
            server.send(server.mav.heartbeat_encode(2, 12, 0, 0, 3))
            await next_message(client)
        finally:
            await client.close()
            await server.close()
    with open(path, "ab") as tail:
        tail.write(b"\x00\x00\x00\x00\x00\x00\x00\x01\xfd\x09")  # a flight killed mid-write
    records = list(read_tlog(path))
    assert [msg.get_type() for _, msg in records] == ["HEARTBEAT", "STATUSTEXT", "HEARTBEAT"]
    assert [msg.get_srcComponent() for _, msg in records] == [191, 191, 1]
    stamps = [t for t, _ in records]
    assert stamps == sorted(stamps) and stamps[0] > 1.6e9
