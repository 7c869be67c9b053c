"""A ground station's side of a link, bare: signing what it packs with a key, writing frames
from a UDP port of its own, and putting the chunks of long STATUSTEXTs back together."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterable

from pymavlink.dialects.v20 import common as mavlink

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
SIGNING_EPOCH = 1420070400.0


def signer(key: bytes | None, system: int = 255, component: int = 190, link_id: int = 0) -> mavlink.MAVLink:
    """A bare pymavlink codec that signs what it packs, as a ground station with ``key`` would."""
    codec = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        codec.signing.secret_key = key
        codec.signing.sign_outgoing = True
        codec.signing.link_id = link_id
        codec.signing.timestamp = int((time.time() - SIGNING_EPOCH) * 100_000)
    return codec


class Sender:
    """A plain UDP socket on its own port, writing frames at a link."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.target = target

    def send(self, *frames: bytes) -> None:
        for frame in frames:
            self.socket.sendto(frame, self.target)

    def close(self) -> None:
        self.socket.close()


def reassemble(messages: Iterable[mavlink.MAVLink_statustext_message]) -> list[str]:
    """What a ground station shows: chunked STATUSTEXTs (id ≠ 0) joined until a short chunk."""
    texts: list[str] = []
    pending: dict[int, dict[int, str]] = {}
    for msg in messages:
        if msg.id == 0:
            texts.append(msg.text)
            continue
        pending.setdefault(msg.id, {})[msg.chunk_seq] = msg.text
        if len(msg.text) < 50:
            chunks = pending.pop(msg.id)
            texts.append("".join(chunks[k] for k in range(len(chunks))))
    return texts
