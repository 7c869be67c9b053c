"""Fuzzing the plant's MAVLink intake: no crash, no escaped exception, no NaN in the physics, bounded memory.

The CI run is 100 000 inputs in process (60 000 at an open plant, 40 000 at a signing one) plus
a real-UDP burst; ``python tests/support/plant_fuzz.py --inputs 10000000`` is the long run.
"""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.server import PlantConfig, PlantServer
from plant.link import MavlinkLink
from support.plant_fuzz import fuzz_inputs, fuzz_plant

KEY = bytes(range(32))


async def test_fuzz_an_open_plant() -> None:
    report = await fuzz_plant(60_000, seed=1)
    # The fuzz reached every layer: the decoder refused bytes, validation refused setpoints,
    # valid ones flew, and what was not for the autopilot was forwarded.
    assert report.bad_bytes > 0 and report.rejected_setpoints > 0
    assert report.accepted_setpoints > 0 and report.physics_steps > 0 and report.forwarded > 0
    assert report.max_parsers <= 17 and report.max_queue < 1000
    assert report.rss_growth_mb < 32.0


async def test_fuzz_a_signing_plant_obeys_nothing_unsigned() -> None:
    report = await fuzz_plant(40_000, seed=2, signing_key=KEY)  # asserts: never armed, no setpoint taken
    assert report.accepted_setpoints == 0 and report.signing_refused > 0
    assert report.rss_growth_mb < 32.0


@pytest.mark.realtime
async def test_a_real_udp_burst_of_fuzz_leaves_the_plant_answering() -> None:
    plant = PlantServer(PlantConfig(api="udpin:127.0.0.1:0", gcs="udpin:127.0.0.1:0", api_rx_limit_hz=None,
                                    gcs_rx_limit_hz=None))
    await plant.__aenter__()
    try:
        stream = fuzz_inputs(np.random.default_rng(3), mavlink.MAVLink(None), corpus_size=256)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            attacker.setblocking(False)
            targets = [plant.api_link.local_address, plant.gcs_link.local_address]
            sent = 0
            for k in range(5_000):
                try:
                    attacker.sendto(next(stream), targets[k % 2])
                    sent += 1
                except BlockingIOError:
                    await asyncio.sleep(0)  # let the plant read
                if k % 50 == 0:
                    await asyncio.sleep(0)
        async with await MavlinkLink.open(f"udpout:127.0.0.1:{plant.api_link.local_address[1]}") as gcs:
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
            async with asyncio.timeout(10.0):
                async for rx in gcs.messages():
                    if rx.msg.get_type() == "PARAM_VALUE" and rx.msg.param_id == "COM_OF_LOSS_T":
                        break
        assert plant._task is not None and not plant._task.done()
        stats = [plant.api_link.stats, plant.gcs_link.stats]
        assert sent > 0 and sum(s.rx_bad_bytes for s in stats) > 0 and sum(s.rx_messages for s in stats) > 0
        assert np.all(np.isfinite(plant.core.state.position))
    finally:
        await plant.close()


async def test_a_handler_that_raises_is_counted_and_reported_never_fatal(monkeypatch) -> None:
    plant = PlantServer(PlantConfig(api="udpin:127.0.0.1:0", gcs=None))
    await plant.__aenter__()
    try:
        def broken(*args) -> None:
            raise RuntimeError("a bug")

        monkeypatch.setattr(plant, "_on_setpoint", broken)
        async with await MavlinkLink.open(f"udpout:127.0.0.1:{plant.api_link.local_address[1]}") as client:
            client.send(client.mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
            client.send(client.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
            texts = []
            async with asyncio.timeout(10.0):
                async for rx in client.messages():
                    if rx.msg.get_type() == "STATUSTEXT":
                        texts.append(rx.msg.text)
                    if rx.msg.get_type() == "PARAM_VALUE":
                        break  # answered after the broken frame: the receiver lives
        assert plant.stats.internal_errors == 1 and not plant._task.done()
        assert any(text.startswith("Internal error on SET_ATTITUDE_TARGET") for text in texts)
    finally:
        await plant.close()
