"""One MAVLink 2 endpoint on one asyncio socket, with pymavlink's generated dialect as the codec.

The shell both processes share (the plant's two SITL links, the service's link to the vehicle).
pymavlink is used only to encode and decode frames (``MAVLink.parse_buffer``); sockets are
asyncio datagram protocols or streams, so nothing here polls and nothing blocks the event loop.

URLs::

    udpin:HOST:PORT                 bind HOST:PORT, reply to every peer heard
    udpout:HOST:PORT[?bind=H:P]     send to HOST:PORT (and reply to every peer heard); the
                                    local side is H:P, or an ephemeral port
    tcp:HOST:PORT                   TCP client, reconnects when the server goes away

Example::

    link = await MavlinkLink.open("udpin:127.0.0.1:14540", system=1, component=191)
    link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
    async for rx in link.messages():
        print(rx.msg.get_type(), rx.addr)

Received frames go into a bounded queue; when the consumer falls behind, the oldest frame is
dropped and counted (``stats.rx_dropped``) — the freshest state is what a controller needs.

Signing (MAVLink 2) is not enabled yet; the place for a key is pymavlink's ``signing`` state
of ``link.mav`` (outgoing) and of the per-peer parsers, all created in ``_parser_for``.
"""

from __future__ import annotations

import asyncio
import socket
import struct
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from urllib.parse import parse_qs

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "LinkAddress",
    "LinkStats",
    "LinkUrlError",
    "MavlinkLink",
    "Received",
    "TlogWriter",
    "parse_url",
    "read_tlog",
]

Address = tuple[str, int]
LinkKind = Literal["udpin", "udpout", "tcp"]

_MAX_PEERS = 16  # a udpin link replies to at most this many recent peers
_TCP_RETRY_S = 1.0
_RESOLVE_RETRY_S = 1.0


class LinkUrlError(ValueError):
    """A link URL that cannot be used; the message says what a valid one looks like."""


@dataclass(frozen=True)
class LinkAddress:
    """A parsed link URL: ``kind`` with the remote (udpout, tcp) or local (udpin) host and port."""

    kind: LinkKind
    host: str
    port: int
    bind_host: str | None = None
    bind_port: int | None = None

    def __str__(self) -> str:
        text = f"{self.kind}:{self.host}:{self.port}"
        if self.kind == "udpout" and self.bind_host is not None:
            text += f"?bind={self.bind_host}:{self.bind_port}"
        return text


@dataclass(frozen=True)
class Received:
    """One frame received: the decoded message, its exact bytes, who sent it, and when (UNIX s)."""

    msg: mavlink.MAVLink_message
    raw: bytes
    addr: Address
    wall_time: float


@dataclass(frozen=True)
class LinkStats:
    """Counters of one link, a snapshot."""

    rx_messages: int
    rx_bad_bytes: int
    rx_dropped: int
    tx_messages: int
    tx_errors: int
    peers: tuple[Address, ...]


_URL_HELP = "expected udpin:HOST:PORT, udpout:HOST:PORT[?bind=HOST:PORT] or tcp:HOST:PORT"


def _parse_host_port(text: str, url: str) -> tuple[str, int]:
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise LinkUrlError(f"link {url!r}: {text!r} is not HOST:PORT; {_URL_HELP}")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkUrlError(f"link {url!r}: port {port_text!r} is not a number; {_URL_HELP}") from None
    if not 0 <= port <= 65535:
        raise LinkUrlError(f"link {url!r}: port {port} is outside 0..65535")
    return host, port


def parse_url(url: str) -> LinkAddress:
    """Parse a link URL (see the module docstring); ``udp:`` is accepted as ``udpin:``.

    Raises
    ------
    LinkUrlError
        With a message that names the bad part and shows the accepted forms.
    """
    scheme, sep, rest = url.partition(":")
    rest = rest.removeprefix("//")  # MAVSDK spells it udpin://HOST:PORT
    if not sep:
        raise LinkUrlError(f"link {url!r} has no scheme; {_URL_HELP}")
    scheme = {"udp": "udpin"}.get(scheme, scheme)
    if scheme not in ("udpin", "udpout", "tcp"):
        raise LinkUrlError(f"link {url!r}: unknown scheme {scheme!r}; {_URL_HELP}")
    target, _, query = rest.partition("?")
    host, port = _parse_host_port(target, url)
    bind_host: str | None = None
    bind_port: int | None = None
    if query:
        options = parse_qs(query, strict_parsing=False)
        unknown = set(options) - {"bind"}
        if unknown or scheme != "udpout":
            raise LinkUrlError(f"link {url!r}: only udpout takes an option, and only ?bind=HOST:PORT")
        bind_host, bind_port = _parse_host_port(options["bind"][-1], url)
    if scheme in ("udpout", "tcp") and port == 0:
        raise LinkUrlError(f"link {url!r}: a remote port cannot be 0")
    return LinkAddress(scheme, host, port, bind_host, bind_port)  # type: ignore[arg-type]


class TlogWriter:
    """Writes the standard ``.tlog`` framing: 8-byte big-endian µs UNIX timestamp + raw frame.

    Flushed on every write, so a flight that is killed is readable up to the kill.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()

    def write(self, frame: bytes, wall_time: float | None = None) -> None:
        stamp = time.time() if wall_time is None else wall_time
        self._file.write(struct.pack(">Q", int(stamp * 1e6)) + bytes(frame))
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _frame_length(header: bytes) -> int | None:
    """Length of the frame that starts with ``header`` (≥ 3 bytes), or None when not a frame."""
    if header[0] == mavlink.PROTOCOL_MARKER_V2:
        signed = header[2] & mavlink.MAVLINK_IFLAG_SIGNED
        return mavlink.HEADER_LEN_V2 + header[1] + 2 + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
    if header[0] == mavlink.PROTOCOL_MARKER_V1:
        return mavlink.HEADER_LEN_V1 + header[1] + 2
    return None


def read_tlog(path: str | Path) -> Iterator[tuple[float, mavlink.MAVLink_message]]:
    """Yield ``(timestamp_s, msg)`` for each frame of a ``.tlog``; stops at a truncated tail.

    Frames that do not decode (bad CRC, garbage) are skipped.
    """
    decoder = mavlink.MAVLink(None)
    data = Path(path).read_bytes()
    offset = 0
    while offset + 8 + 3 <= len(data):
        (stamp_us,) = struct.unpack_from(">Q", data, offset)
        length = _frame_length(data[offset + 8 : offset + 11])
        if length is None or offset + 8 + length > len(data):
            return
        frame = bytearray(data[offset + 8 : offset + 8 + length])
        offset += 8 + length
        try:
            msg = decoder.decode(frame)
        except mavlink.MAVError:
            continue
        yield stamp_us * 1e-6, msg


class _Transmitter:
    """The ``file`` pymavlink's ``MAVLink.send`` writes to: hands each frame to the link."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def write(self, frame: bytes) -> None:
        self._link.send_raw(frame)


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self._link._on_bytes(data, (addr[0], addr[1]), whole_frames=True)

    def error_received(self, exc: Exception) -> None:
        # ICMP "port unreachable" after a send to where nobody listens yet: expected in SITL.
        self._link._tx_errors += 1


class MavlinkLink:
    """A MAVLink 2 endpoint. Create with :meth:`open`; close with :meth:`close`.

    Attributes
    ----------
    mav
        The pymavlink codec with our system/component ids; build messages with
        ``link.mav.xxx_encode(...)`` and send them with :meth:`send`.
    address
        The parsed URL.
    """

    def __init__(
        self,
        address: LinkAddress,
        system: int,
        component: int,
        tlog: TlogWriter | None,
        queue_size: int,
    ) -> None:
        self.address = address
        self.mav = mavlink.MAVLink(_Transmitter(self), srcSystem=system, srcComponent=component)
        self._tlog = tlog
        self._queue: asyncio.Queue[Received | None] = asyncio.Queue(maxsize=queue_size)
        self._parsers: dict[Address, mavlink.MAVLink] = {}
        self._peers: dict[Address, None] = {}  # insertion-ordered set
        self._remote: Address | None = None
        self._udp: asyncio.DatagramTransport | None = None
        self._tcp_writer: asyncio.StreamWriter | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._closed = False
        self._rx_messages = 0
        self._rx_bad_bytes = 0
        self._rx_dropped = 0
        self._tx_messages = 0
        self._tx_errors = 0

    @classmethod
    async def open(
        cls,
        url: str,
        system: int = 1,
        component: int = 191,
        tlog: TlogWriter | None = None,
        queue_size: int = 1000,
    ) -> MavlinkLink:
        """Open the endpoint named by ``url`` (see :func:`parse_url`).

        Raises
        ------
        LinkUrlError
            When the URL is malformed or its local address cannot be bound.
        """
        address = parse_url(url)
        link = cls(address, system, component, tlog, queue_size)
        loop = asyncio.get_running_loop()
        if address.kind == "tcp":
            link._spawn(link._tcp_loop(), f"link-tcp-{address.host}:{address.port}")
            return link
        if address.kind == "udpin":
            local = (address.host, address.port)
        else:
            local = (address.bind_host or "0.0.0.0", address.bind_port or 0)
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _DatagramProtocol(link), local_addr=local, family=socket.AF_INET
            )
        except OSError as err:
            raise LinkUrlError(f"link {url!r}: cannot bind {local[0]}:{local[1]} ({err.strerror or err})") from None
        link._udp = transport
        if address.kind == "udpout":
            await link._resolve_remote()
            if link._remote is None:
                link._spawn(link._resolve_until_known(), f"link-resolve-{address.host}")
        return link

    # ---------------------------------------------------------------- properties

    @property
    def stats(self) -> LinkStats:
        return LinkStats(
            rx_messages=self._rx_messages,
            rx_bad_bytes=self._rx_bad_bytes,
            rx_dropped=self._rx_dropped,
            tx_messages=self._tx_messages,
            tx_errors=self._tx_errors,
            peers=tuple(self._peers),
        )

    @property
    def local_address(self) -> Address | None:
        """The bound local (host, port): how a test finds the ephemeral port it got."""
        if self._udp is not None:
            host, port = self._udp.get_extra_info("sockname")[:2]
            return (host, port)
        if self._tcp_writer is not None:
            host, port = self._tcp_writer.get_extra_info("sockname")[:2]
            return (host, port)
        return None

    @property
    def closed(self) -> bool:
        return self._closed

    # ---------------------------------------------------------------- sending

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode ``msg`` as MAVLink 2 with our ids and next sequence number, and send it."""
        self.mav.send(msg)

    def send_raw(self, frame: bytes) -> None:
        """Send an already-encoded frame untouched (forwarding someone else's message)."""
        if self._closed:
            return
        frame = bytes(frame)
        if self._tlog is not None:
            self._tlog.write(frame)
        sent = False
        if self._udp is not None:
            for peer in self._destinations():
                self._udp.sendto(frame, peer)
                sent = True
        elif self._tcp_writer is not None:
            self._tcp_writer.write(frame)
            sent = True
        if sent:
            self._tx_messages += 1
        else:
            self._tx_errors += 1  # nobody to send to yet (udpin before any peer, TCP down)

    def _destinations(self) -> list[Address]:
        targets = list(self._peers)
        if self._remote is not None and self._remote not in self._peers:
            targets.append(self._remote)
        return targets

    # ---------------------------------------------------------------- receiving

    async def messages(self) -> AsyncIterator[Received]:
        """Yield received frames until the link is closed."""
        while True:
            item = await self._queue.get()
            if item is None:
                return
            yield item

    def _parser_for(self, addr: Address) -> mavlink.MAVLink:
        parser = self._parsers.get(addr)
        if parser is None:
            parser = mavlink.MAVLink(None)
            parser.robust_parsing = True  # bad bytes come back as MAVLink_bad_data, not exceptions
            self._parsers[addr] = parser
        return parser

    def _remember_peer(self, addr: Address) -> None:
        if addr in self._peers:
            return
        self._peers[addr] = None
        while len(self._peers) > _MAX_PEERS:
            oldest = next(iter(self._peers))
            del self._peers[oldest]
            self._parsers.pop(oldest, None)

    def _on_bytes(self, data: bytes, addr: Address, whole_frames: bool) -> None:
        if self._closed:
            return
        parser = self._parser_for(addr)
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a peer's garbage must never kill the link
            messages = []
            self._rx_bad_bytes += len(data)
            self._parsers.pop(addr, None)
        else:
            if whole_frames and parser.buf_len():
                # A datagram carries whole frames: a tail that claims more is garbage, and left
                # in the buffer it would swallow the next good datagram.
                self._rx_bad_bytes += parser.buf_len()
                self._parsers.pop(addr, None)
        now = time.time()
        good = False
        for msg in messages:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self._rx_bad_bytes += len(msg.data)
                continue
            good = True
            raw = bytes(msg.get_msgbuf())
            if self._tlog is not None:
                self._tlog.write(raw, now)
            self._rx_messages += 1
            self._enqueue(Received(msg, raw, addr, now))
        if self._udp is not None:
            if good:
                self._remember_peer(addr)
            elif addr not in self._peers:
                self._parsers.pop(addr, None)  # a stranger sending garbage leaves nothing behind

    def _enqueue(self, item: Received) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self._rx_dropped += 1
        self._queue.put_nowait(item)

    # ---------------------------------------------------------------- background

    def _spawn(self, coro: object, name: str) -> None:
        task = asyncio.get_running_loop().create_task(coro, name=name)  # type: ignore[arg-type]
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _resolve_remote(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            infos = await loop.getaddrinfo(
                self.address.host, self.address.port, family=socket.AF_INET, type=socket.SOCK_DGRAM
            )
        except OSError:
            return
        if infos:
            host, port = infos[0][4][:2]
            self._remote = (host, port)

    async def _resolve_until_known(self) -> None:
        # In docker-compose the peer's name resolves only once its container runs.
        while self._remote is None and not self._closed:
            await asyncio.sleep(_RESOLVE_RETRY_S)
            await self._resolve_remote()

    async def _tcp_loop(self) -> None:
        addr = (self.address.host, self.address.port)
        while not self._closed:
            try:
                reader, writer = await asyncio.open_connection(*addr)
            except OSError:
                await asyncio.sleep(_TCP_RETRY_S)
                continue
            self._tcp_writer = writer
            self._parsers.pop(addr, None)
            try:
                while chunk := await reader.read(65536):
                    self._on_bytes(chunk, addr, whole_frames=False)
            except OSError:
                pass
            finally:
                self._tcp_writer = None
                writer.close()
            await asyncio.sleep(_TCP_RETRY_S)

    async def close(self) -> None:
        """Stop receiving, close the socket, end :meth:`messages` (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            try:
                await task
            except asyncio.CancelledError:
                pass
        if self._udp is not None:
            self._udp.close()
        if self._tcp_writer is not None:
            self._tcp_writer.close()
        if self._queue.full():
            self._queue.get_nowait()
        self._queue.put_nowait(None)

    async def __aenter__(self) -> MavlinkLink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
