"""Flood: 20 000 messages/s at the GCS port while the vehicle flies in OFFBOARD on the API link.

The plant keeps its clock and the offboard stream (no failsafe), the hover stays within its
bound, and the flood is rate-limited per peer (1000 frames/s on the GCS link) and counted.
CI floods for FLOOD_SECONDS (default 3 s); the documented figure is FLOOD_SECONDS=30.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.autopilot_client import Client, attitude_hover, is_offboard, take_off
from plant.autopilot.server import PlantConfig, PlantServer
from plant.cli import build_parser, config_from_args, main
from plant.link import MavlinkLink

FLOOD = Path(__file__).with_name("flood.py")
FLOOD_SECONDS = float(os.environ.get("FLOOD_SECONDS", "3"))
TARGET = np.array([0.0, 0.0, 1.0])


@pytest.mark.realtime
async def test_a_gcs_flood_while_flying_is_limited_counted_and_harmless() -> None:
    client = await Client.open()
    # the exact state: "harmless" is judged by the hover error, which the PX4-like estimate's drift would decide
    config = PlantConfig(api=client.url_for_plant, gcs="udpin:127.0.0.1:0", lockstep=False, estimator="truth")
    plant = PlantServer(config)
    await plant.__aenter__()
    try:
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT")
        setpoint = attitude_hover(TARGET)
        await take_off(client, setpoint, climb_until=4.0)
        assert plant.modes.armed and is_offboard(client.heartbeat)
        gcs = plant.gcs_link
        before = gcs.stats
        sim_before = plant.core.state.t
        wall_before = time.monotonic()
        flooder = await asyncio.create_subprocess_exec(
            sys.executable, str(FLOOD), "127.0.0.1", str(gcs.local_address[1]), "--rate", "20000",
            "--seconds", str(FLOOD_SECONDS), stdout=subprocess.PIPE)
        worst = 0.0
        flood_done = asyncio.ensure_future(flooder.communicate())

        def track(state) -> None:
            nonlocal worst
            worst = max(worst, float(np.linalg.norm(state.position - TARGET)))

        while not flood_done.done():
            deadline = client.last_odometry.t + 0.5
            await client.fly(lambda s: setpoint(client, s), until=lambda s: s.t >= deadline or flood_done.done(),
                             on_state=track)
        wall = time.monotonic() - wall_before
        output = (await flood_done)[0].decode()
        after = gcs.stats
        sim = plant.core.state.t - sim_before
        sent = int(output.split()[1])
        print(f"flood: {output.strip()}; plant: {sim:.2f} s simulated in {wall:.2f} s, "
              f"GCS decoded {after.rx_messages - before.rx_messages}, rate-limited "
              f"{after.rx_rate_limited - before.rx_rate_limited}, worst hover error {worst:.3f} m")
        # The flood reached the plant and was cut to the per-peer limit (1000/s, one second of burst).
        assert sent > 2_000 * FLOOD_SECONDS
        decoded = after.rx_messages - before.rx_messages
        assert after.rx_rate_limited - before.rx_rate_limited > 0
        assert decoded <= config.gcs_rx_limit_hz * (wall + 1.0)
        # The vehicle kept flying its offboard hover: no failsafe, no loss, within 0.3 m.
        assert plant.modes.armed and is_offboard(client.heartbeat) and not plant.modes.failsafe
        assert not any("Failsafe" in text for _, text in client.statustexts)
        assert worst < 0.3
    finally:
        await plant.close()
        await client.close()


async def test_the_rate_limit_is_per_peer_and_drops_before_decoding() -> None:
    async with await MavlinkLink.open("udpin:127.0.0.1:0", rx_rate_limit=100.0) as link:
        codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        frame = codec.heartbeat_encode(6, 8, 0, 0, 4).pack(codec)
        started = time.monotonic()
        for k in range(1_000):  # one datagram at a time, as a flood arrives
            link._on_bytes(frame, ("127.0.0.1", 40000), whole_frames=True)
        link._on_bytes(frame, ("127.0.0.1", 40001), whole_frames=True)  # another peer has its own budget
        elapsed = time.monotonic() - started
        stats = link.stats
        assert stats.rx_messages + stats.rx_rate_limited == 1_001
        assert 101 <= stats.rx_messages <= 101 + 100.0 * elapsed + 1
        assert ("127.0.0.1", 40001) in stats.peers


def test_fcplant_rate_limit_options(capsys) -> None:
    config = config_from_args(build_parser().parse_args([]))
    assert config.api_rx_limit_hz == 20_000.0 and config.gcs_rx_limit_hz == 1_000.0
    off = config_from_args(build_parser().parse_args(["--gcs-rate-limit", "0", "--api-rate-limit", "500"]))
    assert off.gcs_rx_limit_hz is None and off.api_rx_limit_hz == 500.0
    assert main(["--gcs-rate-limit", "0.5", "--no-gcs", "--api-bind", "127.0.0.1:0"]) == 2
    assert "--gcs-rate-limit 0.5" in capsys.readouterr().err
