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

Signing (MAVLink 2): with ``signing_key`` set, every frame sent is signed and a received frame
is accepted only when its signature is good and its timestamp is newer than the last one of
its stream (link id, system, component) — or, for a stream not seen yet, at most a minute
older than our clock. Unsigned frames are accepted only for :data:`UNSIGNED_ALLOWED`
(HEARTBEAT, RADIO_STATUS — as PX4 allows), and MAVLink 1 frames not at all, so nobody can
downgrade the link to skip the check. One signing state (key, clock, stream timestamps) is
shared by the codec and every per-peer parser, so a replay from a new source port is as old
as it was from the first. What is refused is counted in :class:`LinkStats`.

Rate limit: with ``rx_rate_limit`` set, each peer may send at most that many frames per
second (a token bucket holding one second's worth); the rest is dropped before decoding and
counted (``stats.rx_rate_limited``), so a flood costs little and reaches nobody downstream.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import math
import socket
import struct
import time
from collections import Counter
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
    "SigningKeyError",
    "TlogWriter",
    "UNSIGNED_ALLOWED",
    "load_signing_key",
    "parse_url",
    "read_tlog",
]

Address = tuple[str, int]
LinkKind = Literal["udpin", "udpout", "tcp"]

_MAX_PEERS = 16  # a udpin link replies to at most this many recent peers
_READ_BUDGET = 256  # datagrams read per wake-up of the event loop
_MAX_BUCKETS = 256  # rate-limit state kept for at most this many recent senders
_TCP_RETRY_S = 1.0
_RESOLVE_RETRY_S = 1.0


UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
_SIGNING_EPOCH = 1420070400.0  # 2015-01-01 00:00 UTC, the MAVLink signing clock's zero
_NEW_STREAM_WINDOW = 60 * 100_000  # a stream first heard may be this far (10 µs units) behind us


class LinkUrlError(ValueError):
    """A link URL that cannot be used; the message says what a valid one looks like."""


class SigningKeyError(ValueError):
    """A signing key file that does not hold a 32-byte key as 64 hexadecimal characters."""


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing secret from a file holding it as 64 hex characters.

    Surrounding whitespace (a trailing newline) is ignored.

    Raises
    ------
    SigningKeyError
        When the file cannot be read or does not hold exactly 64 hexadecimal characters.
    """
    try:
        text = Path(path).read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else "not a text file"
        raise SigningKeyError(f"signing key {str(path)!r}: cannot read it ({reason})") from None
    if len(text) != 64:
        raise SigningKeyError(f"signing key {str(path)!r}: expected 64 hexadecimal characters (32 bytes), "
                              f"found {len(text)}")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:  # fromhex also skips inner spaces
        raise SigningKeyError(f"signing key {str(path)!r}: holds characters that are not hexadecimal")
    return key


def _signing_clock(wall_time: float) -> int:
    """The MAVLink signing timestamp for a UNIX time: 10 µs units since 2015-01-01."""
    return int((wall_time - _SIGNING_EPOCH) * 100_000)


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
    rx_bad_bytes: int      # bytes that were not a frame we accept (garbage, bad CRC, refused below)
    rx_dropped: int
    tx_messages: int
    tx_errors: int
    peers: tuple[Address, ...]
    rx_unsigned: int = 0        # signing on: unsigned frames refused (not in UNSIGNED_ALLOWED)
    rx_bad_signature: int = 0   # signing on: signature wrong (wrong key, altered frame)
    rx_replayed: int = 0        # signing on: good signature, timestamp not newer than its stream's
    rx_mavlink1: int = 0        # signing on: MAVLink 1 frames refused
    rx_rate_limited: int = 0    # frames over a peer's rate limit, dropped undecoded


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


def free_local_port(transport: Literal["udp", "tcp"] = "udp", host: str = "127.0.0.1") -> int:
    """A port on `host` that nothing is bound to right now (bound, read, released).

    For starting child processes on ports of their own (the demo, tests, benchmarks); another
    program may still take it before the child binds it, so callers bind promptly.
    """
    kind = socket.SOCK_DGRAM if transport == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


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


class _Codec(mavlink.MAVLink):
    """pymavlink's codec, with the signing checks made strict once a key is set.

    pymavlink records a stream's timestamp before it compares the signature, so one forged
    frame with a far-future timestamp would lock the real sender out; here the signature is
    checked first. Frames pymavlink does not know (``MAVLink_unknown``) and MAVLink 1 frames
    would skip its check altogether; here they are refused like any other unsigned frame.
    Each refusal is counted in ``refusals`` (shared by every codec of a link).
    """

    def __init__(self, file: object, system: int, component: int,
                 signing: mavlink.MAVLinkSigning, refusals: Counter[str]) -> None:
        super().__init__(file, srcSystem=system, srcComponent=component)
        self.signing = signing
        self._refusals = refusals

    def allow_unsigned(self, message_id: int) -> bool:
        """pymavlink's ``allow_unsigned_callback`` (called with the codec): only what radios cannot sign."""
        allowed = message_id in UNSIGNED_ALLOWED
        if not allowed:
            self._refusals["unsigned"] += 1
        return allowed

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        key = self.signing.secret_key
        assert key is not None
        expected = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            self._refusals["bad_signature"] += 1
            raise mavlink.MAVError("bad signature")
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        if timestamp <= (last if last is not None else self.signing.timestamp - _NEW_STREAM_WINDOW):
            self._refusals["replayed"] += 1
            raise mavlink.MAVError("signed frame replayed or too old")
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        return True

    def decode(self, msgbuf: bytearray) -> mavlink.MAVLink_message:
        if self.signing.secret_key is None:
            return super().decode(msgbuf)
        if msgbuf[0] == mavlink.PROTOCOL_MARKER_V1:
            self._refusals["mavlink1"] += 1
            raise mavlink.MAVError("MAVLink 1 frame refused: signing needs MAVLink 2")
        msg = super().decode(msgbuf)
        if isinstance(msg, mavlink.MAVLink_unknown):
            # decode() has checked the length, so a signed frame does hold its signature block.
            if not msgbuf[2] & mavlink.MAVLINK_IFLAG_SIGNED:
                self.allow_unsigned(msg.get_msgId())
                raise mavlink.MAVError("unsigned frame refused")
            self.check_signature(msgbuf, msgbuf[5], msgbuf[6])
        return msg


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
            self._signing.timestamp = _signing_clock(time.time())
            self._signing.allow_unsigned_callback = _Codec.allow_unsigned
            if signing_streams is not None:
                self._signing.stream_timestamps = signing_streams
        self._refusals: Counter[str] = Counter()
        self.mav = _Codec(_Transmitter(self), system, component, self._signing, self._refusals)
        self._rx_rate_limit = rx_rate_limit
        self._buckets: dict[Address, _TokenBucket] = {}
        self._rx_rate_limited = 0
        self._tlog = tlog
        self._queue: asyncio.Queue[Received | None] = asyncio.Queue(maxsize=queue_size)
        self._parsers: dict[Address, _Codec] = {}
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
        link = cls(address, system, component, tlog, queue_size, signing_key, signing_link_id, signing_streams,
                   rx_rate_limit)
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
            self._signing.timestamp = max(self._signing.timestamp, _signing_clock(time.time()))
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

    def _parser_for(self, addr: Address) -> _Codec:
        parser = self._parsers.get(addr)
        if parser is None:
            parser = _Codec(None, 0, 0, self._signing, self._refusals)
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
            self._signing.timestamp = max(self._signing.timestamp, _signing_clock(now))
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
