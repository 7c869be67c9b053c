"""A MAVLink flood from its own process: ``python tests/robustness/flood.py HOST PORT [--rate N] [--seconds S]``.

Not a test module (test_flood.py starts it). One UDP socket sends a mix a busy or hostile
ground station would send — HEARTBEATs, COMMAND_LONGs to the autopilot (each answered),
PARAM_REQUEST_READs, and frames addressed to the flight-control service (forwarded by the
plant) — paced to ``rate`` messages per second in bursts of 1 ms. Prints one line at the end:
``sent N in S s (R/s)``; the rate it reaches is the machine's, so the caller reports it.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink


def flood_frames() -> list[bytes]:
    codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    messages = [
        codec.heartbeat_encode(6, 8, 0, 0, 4),
        codec.command_long_encode(1, 1, mavlink.MAV_CMD_DO_REPOSITION, 0, 1, 0, 0, 0, 0, 0, 0),
        codec.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1),
        codec.command_long_encode(1, 191, mavlink.MAV_CMD_DO_REPOSITION, 0, 1, 0, 0, 0, 0, 0, 0),
    ]
    frames = []
    for seq in range(256):
        codec.seq = seq
        frames.append(messages[seq % len(messages)].pack(codec))
    return frames


def flood(host: str, port: int, rate: float, seconds: float) -> tuple[int, float]:
    """Send at ``rate`` messages/s for ``seconds``; return (sent, elapsed)."""
    frames = flood_frames()
    target = (host, port)
    attempts = sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        start = time.perf_counter()
        while (elapsed := time.perf_counter() - start) < seconds:
            due = int(rate * (elapsed + 1e-3))
            while attempts < due:
                attempts += 1
                try:
                    sock.sendto(frames[attempts % len(frames)], target)
                    sent += 1
                except OSError:  # ICMP refusal reported on the socket, or buffer full: keep going
                    pass
            time.sleep(5e-4)
        return sent, time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Flood a MAVLink UDP port.")
    parser.add_argument("host")
    parser.add_argument("port", type=int)
    parser.add_argument("--rate", type=float, default=20_000.0, help="messages per second (default %(default)g)")
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args(argv)
    sent, elapsed = flood(args.host, args.port, args.rate, args.seconds)
    print(f"sent {sent} in {elapsed:.2f} s ({sent / elapsed:.0f}/s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
