"""Helpers for the robustness tests that run ``fcplant`` and ``fcservice run`` as processes (not a test module)."""

from __future__ import annotations

import asyncio
import subprocess
import sys

from pymavlink.dialects.v20 import common as mavlink

from plant.link import MavlinkLink


def start_fcplant(service_port: int, bind_port: int, gcs_port: int | None = None, key_file=None,
                  tlog=None) -> subprocess.Popen:
    """``fcplant`` in real time: API link to the service's port from ``bind_port``; GCS link to ``gcs_port`` or none."""
    argv = [sys.executable, "-m", "plant", "--api", f"127.0.0.1:{service_port}", "--api-bind", f"127.0.0.1:{bind_port}"]
    argv += ["--no-gcs"] if gcs_port is None else ["--gcs", f"127.0.0.1:{gcs_port}", "--gcs-bind", "127.0.0.1:0"]
    if key_file is not None:
        argv += ["--signing-key", str(key_file)]
    if tlog is not None:
        argv += ["--tlog", str(tlog)]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


async def flying(gcs: MavlinkLink, timeout: float) -> float:
    """Wait until the vehicle is armed in OFFBOARD above 0.5 m; its simulation time then."""
    armed_offboard = False
    async with asyncio.timeout(timeout):
        async for rx in gcs.messages():
            msg = rx.msg
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                armed_offboard = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) and (
                    (msg.custom_mode >> 16) & 0xFF == 6)
            elif msg.get_type() == "ODOMETRY" and armed_offboard and -msg.z > 0.5:
                return msg.time_usec * 1e-6
    raise AssertionError("link closed")


async def steady(gcs: MavlinkLink, timeout: float) -> None:
    """Wait for 1 s (10 GCS ODOMETRY) of vertical speed under 0.1 m/s."""
    calm = 0
    async with asyncio.timeout(timeout):
        async for rx in gcs.messages():
            if rx.msg.get_type() == "ODOMETRY":
                calm = calm + 1 if abs(rx.msg.vz) < 0.1 else 0
                if calm >= 10:
                    return
    raise AssertionError("link closed")


def start_service(service_port: int, out, *options: str) -> subprocess.Popen:
    """``fcservice run --hold [OPTIONS]`` listening on ``service_port``, its run folder under ``out``."""
    return subprocess.Popen(
        [sys.executable, "-m", "fcservice", "run", "--vehicle", f"udpin:127.0.0.1:{service_port}", "--hold",
         "--out", str(out), "--quiet", *options],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
