"""One MAVLink 2 endpoint on one asyncio socket, with pymavlink's generated dialect as the codec.

The shell both processes share (the plant's two SITL links, the service's link to the vehicle).
pymavlink is used only to encode and decode frames (``MAVLink.parse_buffer``); sockets are
asyncio datagram protocols or streams, so nothing here polls and nothing blocks the event loop.

URLs: :mod:`plant.link.urls`.

Received frames go into a bounded queue; when the consumer falls behind, the oldest frame is
dropped and counted (``stats.rx_dropped``) — the freshest state is what a controller needs.

Signing (MAVLink 2): with ``signing_key`` set, every frame sent is signed and every frame
received checked (:mod:`plant.link.signing`). One signing state (key, clock, stream timestamps)
is shared by the codec and every per-peer parser, so a replay from a new source port is as old
as it was from the first. What is refused is counted in :class:`LinkStats`.

Rate limit: with ``rx_rate_limit`` set, each peer may send at most that many frames per
second (a token bucket holding one second's worth); the rest is dropped before decoding and
counted (``stats.rx_rate_limited``), so a flood costs little and reaches nobody downstream.
"""

from __future__ import annotations

import asyncio
import math
import socket
import time
from collections import Counter
from collections.abc import AsyncIterator, Coroutine
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from plant.link.signing import Codec, SigningKeyError, signing_clock
from plant.link.tlog import TlogWriter
from plant.link.urls import Address, LinkAddress, LinkUrlError, parse_url

__all__ = ["LinkStats", "MavlinkLink", "Received"]

_MAX_PEERS = 16  # a udpin link replies to at most this many recent peers
_READ_BUDGET = 256  # datagrams read per wake-up of the event loop
_MAX_BUCKETS = 256  # rate-limit state kept for at most this many recent senders
_TCP_RETRY_S = 1.0
_RESOLVE_RETRY_S = 1.0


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
    rx_bad_bytes: int  # bytes that were not a frame we accept (garbage, bad CRC, refused below)
    rx_dropped: int
    tx_messages: int
    tx_errors: int
    peers: tuple[Address, ...]
    rx_unsigned: int = 0  # signing on: unsigned frames refused (not in UNSIGNED_ALLOWED)
    rx_bad_signature: int = 0  # signing on: signature wrong (wrong key, altered frame)
    rx_replayed: int = 0  # signing on: good signature, timestamp not newer than its stream's
    rx_mavlink1: int = 0  # signing on: MAVLink 1 frames refused
    rx_rate_limited: int = 0  # frames over a peer's rate limit, dropped undecoded


class _TokenBucket:
    """Frames a peer may still send: refills at ``rate`` per second up to one second's worth."""

    def __init__(self, rate: float, now: float) -> None:
        self.rate = rate
        self.tokens = rate
        self.stamp = now

    def refill(self, now: float) -> float:
        self.tokens = min(self.rate, self.tokens + max(now - self.stamp, 0.0) * self.rate)
        self.stamp = now
        return self.tokens


class _Transmitter:
    """The ``file`` pymavlink's ``MAVLink.send`` writes to: hands each frame to the link."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def write(self, frame: bytes) -> None:
        self._link.send_raw(frame)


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
        signing_key: bytes | None,
        signing_link_id: int,
        signing_streams: dict[tuple[int, int, int], int] | None,
        rx_rate_limit: float | None,
    ) -> None:
        self.address = address
        self._signing = mavlink.MAVLinkSigning()
        if signing_key is not None:
            if len(signing_key) != 32:
                raise SigningKeyError(f"a MAVLink 2 signing key has 32 bytes, this one {len(signing_key)}")
            self._signing.secret_key = bytes(signing_key)
            self._signing.sign_outgoing = True
            self._signing.link_id = signing_link_id
            self._signing.timestamp = signing_clock(time.time())
            self._signing.allow_unsigned_callback = Codec.allow_unsigned
            if signing_streams is not None:
                self._signing.stream_timestamps = signing_streams
        self._refusals: Counter[str] = Counter()
        self.mav = Codec(_Transmitter(self), system, component, self._signing, self._refusals)
        self._rx_rate_limit = rx_rate_limit
        self._buckets: dict[Address, _TokenBucket] = {}
        self._rx_rate_limited = 0
        self._tlog = tlog
        self._queue: asyncio.Queue[Received | None] = asyncio.Queue(maxsize=queue_size)
        self._parsers: dict[Address, Codec] = {}
        self._peers: dict[Address, None] = {}  # insertion-ordered set
        self._remote: Address | None = None
        self._udp: socket.socket | None = None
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
        signing_key: bytes | None = None,
        signing_link_id: int = 0,
        signing_streams: dict[tuple[int, int, int], int] | None = None,
        rx_rate_limit: float | None = None,
    ) -> MavlinkLink:
        """Open the endpoint named by ``url`` (see :func:`parse_url`).

        ``signing_key`` (32 bytes, see :func:`load_signing_key`) turns MAVLink 2 signing on,
        outgoing frames carrying ``signing_link_id``. Links of one vehicle pass the same
        ``signing_streams`` dict (as ArduPilot shares its streams across channels), so a
        frame heard on one is a replay on the others. ``rx_rate_limit`` [frames/s per peer]
        bounds what each sender may make us decode (None: no limit).

        Raises
        ------
        LinkUrlError
            When the URL is malformed or its local address cannot be bound.
        SigningKeyError
            When the key is not 32 bytes.
        """
        address = parse_url(url)
        if rx_rate_limit is not None and not (math.isfinite(rx_rate_limit) and rx_rate_limit >= 1.0):
            raise ValueError(f"a receive rate limit must be at least 1 frame/s, got {rx_rate_limit:g}")
        if not 0 <= signing_link_id <= 255:
            raise ValueError(f"a signing link id is 0..255, got {signing_link_id}")
        link = cls(
            address, system, component, tlog, queue_size, signing_key, signing_link_id, signing_streams, rx_rate_limit
        )
        loop = asyncio.get_running_loop()
        if address.kind == "tcp":
            link._spawn(link._tcp_loop(), f"link-tcp-{address.host}:{address.port}")
            return link
        if address.kind == "udpin":
            local = (address.host, address.port)
        else:
            local = (address.bind_host or "0.0.0.0", address.bind_port or 0)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            infos = await loop.getaddrinfo(local[0], local[1], family=socket.AF_INET, type=socket.SOCK_DGRAM)
            udp.setblocking(False)
            udp.bind(infos[0][4])
        except OSError as err:
            udp.close()
            raise LinkUrlError(f"link {url!r}: cannot bind {local[0]}:{local[1]} ({err.strerror or err})") from None
        link._udp = udp
        # Our own reader, not a DatagramProtocol: asyncio reads one datagram per loop turn, so
        # under a flood the socket buffer would fill and drop the good frames with the bad.
        loop.add_reader(udp.fileno(), link._read_datagrams)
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
            rx_unsigned=self._refusals["unsigned"],
            rx_bad_signature=self._refusals["bad_signature"],
            rx_replayed=self._refusals["replayed"],
            rx_mavlink1=self._refusals["mavlink1"],
            rx_rate_limited=self._rx_rate_limited,
        )

    @property
    def signing(self) -> bool:
        """Whether frames are signed and checked (a key was given)."""
        return self._signing.secret_key is not None

    @property
    def local_address(self) -> Address | None:
        """The bound local (host, port): how a test finds the ephemeral port it got."""
        if self._udp is not None:
            host, port = self._udp.getsockname()[:2]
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
        """Encode ``msg`` as MAVLink 2 with our ids and next sequence number (signed with a key), and send it."""
        if self._signing.sign_outgoing:
            # The signing clock follows the wall clock, so a restarted sender is newer than its past.
            self._signing.timestamp = max(self._signing.timestamp, signing_clock(time.time()))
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
                try:
                    self._udp.sendto(frame, peer)
                    sent = True
                except OSError:  # buffer full (a peer not reading), or an ICMP error reported here
                    self._tx_errors += 1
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

    def _read_datagrams(self) -> None:
        """Drain the socket (up to a budget, so the clock still gets its turn)."""
        assert self._udp is not None
        for _ in range(_READ_BUDGET):
            try:
                data, addr = self._udp.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # ICMP "port unreachable" after a send to where nobody listens yet: expected in SITL.
                self._tx_errors += 1
                continue
            self._on_bytes(data, (addr[0], addr[1]), whole_frames=True)

    async def messages(self) -> AsyncIterator[Received]:
        """Yield received frames until the link is closed."""
        while True:
            item = await self._queue.get()
            if item is None:
                return
            yield item

    def _parser_for(self, addr: Address) -> Codec:
        parser = self._parsers.get(addr)
        if parser is None:
            parser = Codec(None, 0, 0, self._signing, self._refusals)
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

    def _bucket_for(self, addr: Address, now: float) -> _TokenBucket | None:
        if self._rx_rate_limit is None:
            return None
        bucket = self._buckets.pop(addr, None) or _TokenBucket(self._rx_rate_limit, now)
        self._buckets[addr] = bucket  # re-inserted: the dict's order is most recent last
        while len(self._buckets) > _MAX_BUCKETS:
            del self._buckets[next(iter(self._buckets))]
        bucket.refill(now)
        return bucket

    def _on_bytes(self, data: bytes, addr: Address, whole_frames: bool) -> None:
        if self._closed:
            return
        now = time.time()
        bucket = self._bucket_for(addr, now)
        if bucket is not None and bucket.tokens < 1.0:
            self._rx_rate_limited += 1  # at least one frame; not decoded, so not known how many
            return
        if self._signing.secret_key is not None:
            self._signing.timestamp = max(self._signing.timestamp, signing_clock(now))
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
        good = False
        for msg in messages:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                self._rx_bad_bytes += len(msg.data)
                continue
            if bucket is not None:
                bucket.tokens -= 1.0
                if bucket.tokens < 0.0:
                    self._rx_rate_limited += 1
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

    def _spawn(self, coro: Coroutine[None, None, None], name: str) -> None:
        task = asyncio.get_running_loop().create_task(coro, name=name)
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
            asyncio.get_running_loop().remove_reader(self._udp.fileno())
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
