"""STATUSTEXT both ways: our events cut into MAVLink's chunks, the vehicle's text made printable."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["printable", "statustext_messages"]

_STATUSTEXT_CHUNK = 50  # characters of text in one STATUSTEXT
_STATUSTEXT_MAX_CHUNKS = 20


def printable(text: str) -> str:
    """Received text made safe to log and publish: what is not printable (control characters,
    terminal escapes, a byte pymavlink could not decode) becomes U+FFFD."""
    return "".join(char if char.isprintable() else "\ufffd" for char in text)


def statustext_messages(text: str, severity: int, chunk_id: int) -> list[Any]:
    """The STATUSTEXT messages of `text` (ASCII, anything else becomes '?').

    Up to 50 characters: one message, id 0. Longer (cut at 1000): chunks of 50 with id
    `chunk_id` (1..65535) and chunk_seq 0, 1, …; the last holds fewer than 50 characters — an
    empty one follows a text that fills its chunks — because a NUL ends a long STATUSTEXT
    (MAVLink common.xml).
    """
    data = text.encode("ascii", "replace")[: _STATUSTEXT_CHUNK * _STATUSTEXT_MAX_CHUNKS]
    if len(data) <= _STATUSTEXT_CHUNK:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[k : k + _STATUSTEXT_CHUNK] for k in range(0, len(data), _STATUSTEXT_CHUNK)]
    if len(chunks[-1]) == _STATUSTEXT_CHUNK:
        chunks.append(b"")
    return [mavlink.MAVLink_statustext_message(severity, chunk, chunk_id, seq) for seq, chunk in enumerate(chunks)]
