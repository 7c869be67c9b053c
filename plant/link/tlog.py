"""Telemetry logs: the standard ``.tlog`` framing (8-byte big-endian µs UNIX timestamp + raw frame)."""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["TlogWriter", "read_tlog"]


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
        return int(mavlink.HEADER_LEN_V2 + header[1] + 2 + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0))
    if header[0] == mavlink.PROTOCOL_MARKER_V1:
        return int(mavlink.HEADER_LEN_V1 + header[1] + 2)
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
