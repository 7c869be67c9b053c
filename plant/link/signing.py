"""MAVLink 2 signing: the key file, the signing clock, and pymavlink's codec with strict checks.

With a key, a received frame is accepted only when its signature is good and its timestamp is
newer than the last one of its stream (link id, system, component) — or, for a stream not seen
yet, at most a minute older than our clock. Unsigned frames are accepted only for
:data:`UNSIGNED_ALLOWED` (HEARTBEAT, RADIO_STATUS — as PX4 allows), and MAVLink 1 frames not
at all, so nobody can downgrade the link to skip the check.
"""

from __future__ import annotations

import hashlib
import hmac
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["Codec", "SigningKeyError", "UNSIGNED_ALLOWED", "load_signing_key", "signing_clock"]

UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
_SIGNING_EPOCH = 1420070400.0  # 2015-01-01 00:00 UTC, the MAVLink signing clock's zero
_NEW_STREAM_WINDOW = 60 * 100_000  # a stream first heard may be this far (10 µs units) behind us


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
        raise SigningKeyError(
            f"signing key {str(path)!r}: expected 64 hexadecimal characters (32 bytes), found {len(text)}"
        )
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:  # fromhex also skips inner spaces
        raise SigningKeyError(f"signing key {str(path)!r}: holds characters that are not hexadecimal")
    return key


def signing_clock(wall_time: float) -> int:
    """The MAVLink signing timestamp for a UNIX time: 10 µs units since 2015-01-01."""
    return int((wall_time - _SIGNING_EPOCH) * 100_000)


class Codec(mavlink.MAVLink):  # type: ignore[misc]  # pymavlink ships no types: its MAVLink is Any
    """pymavlink's codec, with the signing checks made strict once a key is set.

    pymavlink records a stream's timestamp before it compares the signature, so one forged
    frame with a far-future timestamp would lock the real sender out; here the signature is
    checked first. Frames pymavlink does not know (``MAVLink_unknown``) and MAVLink 1 frames
    would skip its check altogether; here they are refused like any other unsigned frame.
    Each refusal is counted in ``refusals`` (shared by every codec of a link).
    """

    def __init__(
        self, file: object, system: int, component: int, signing: mavlink.MAVLinkSigning, refusals: Counter[str]
    ) -> None:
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
