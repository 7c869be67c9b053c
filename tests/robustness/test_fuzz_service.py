"""Fuzzing the service's MAVLink intake over real UDP while it flies: ``fcservice run --hold`` as a subprocess.

The fuzz is aimed at what the service reads (ODOMETRY and HEARTBEAT spoofed as the vehicle,
PARAM_SET on component 191, COMMAND_ACK, SET_POSITION_TARGET_LOCAL_NED, …). The service must
stay up, keep flying, never send the plant a setpoint it refuses (a NaN would be refused and
counted there), and exit cleanly on SIGTERM with the damage counted in its run.json.
SERVICE_FUZZ_INPUTS (default 20 000) sets the size.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.modes import Mode
from plant.autopilot.server import PlantConfig, PlantServer
from plant_fuzz import SERVICE_MESSAGES, fuzz_inputs
from plant.link import free_local_port
from processes import start_service

INPUTS = int(os.environ.get("SERVICE_FUZZ_INPUTS", "20000"))


async def until(predicate, timeout: float, poll: float = 0.05) -> None:
    async with asyncio.timeout(timeout):
        while not predicate():
            await asyncio.sleep(poll)


async def fuzz_a_flying_service(tmp_path, seed: int, spoof_vehicle: bool):
    """Start a plant and ``fcservice run --hold``, fuzz the service once it hovers, then SIGTERM it.

    Returns (plant stats before, plant, service process, its stderr, its run.json) — the plant
    still open; the caller closes it.
    """
    port = free_local_port()
    plant = PlantServer(PlantConfig(api=f"udpout:127.0.0.1:{port}?bind=127.0.0.1:0", gcs=None))
    await plant.__aenter__()
    service = start_service(port, tmp_path)
    try:
        await until(lambda: plant.modes.armed and plant.modes.mode is Mode.OFFBOARD
                    and plant.core.state.position[2] > 0.5, timeout=90.0)
        before = plant.stats
        stream = fuzz_inputs(np.random.default_rng(seed), mavlink.MAVLink(None), corpus_size=512,
                             aimed=SERVICE_MESSAGES, spoof_vehicle=spoof_vehicle)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            attacker.setblocking(False)
            for k in range(INPUTS):
                try:
                    attacker.sendto(next(stream), ("127.0.0.1", port))
                except BlockingIOError:
                    pass
                if k % 100 == 0:
                    await asyncio.sleep(0.005)  # the in-process plant flies on meanwhile
        await asyncio.sleep(2.0)  # what the service does with the last of it
        alive = service.poll() is None
        if alive:
            service.send_signal(signal.SIGTERM)
        _, err = service.communicate(timeout=60)
        (run,) = [json.loads(path.read_text()) for path in tmp_path.glob("*/run.json")]
        return before, plant, alive, service.returncode, err, run
    except BaseException:
        await plant.close()
        raise
    finally:
        if service.poll() is None:
            service.kill()
            service.communicate()


async def test_fuzz_from_strangers_the_service_flies_on(tmp_path) -> None:
    before, plant, alive, code, err, run = await fuzz_a_flying_service(tmp_path, seed=11, spoof_vehicle=False)
    try:
        assert alive and code == 0 and "Traceback" not in err, (run["result"], err)
        assert plant.stats.rejected_setpoints == before.rejected_setpoints, plant.stats.last_rejection
        assert run["link"]["rx_bad_bytes"] > 0  # it did eat the fuzz
        assert np.all(np.isfinite(plant.core.state.position))
    finally:
        await plant.close()


async def test_fuzz_spoofing_the_vehicle_never_crashes_the_service_nor_reaches_a_setpoint(tmp_path) -> None:
    """Unsigned, anyone can claim to be system 1: the service may abort (and land), but never crash or send NaN.

    Known (docs/robustness.md): a spoofed COMMAND_ACK or HEARTBEAT can make today's service abort
    the flight; MAVLink 2 signing is the cure, and the service does not take a key yet.
    """
    before, plant, alive, code, err, run = await fuzz_a_flying_service(tmp_path, seed=12, spoof_vehicle=True)
    try:
        print(f"spoofed-vehicle fuzz: service alive {alive}, exit {code}, result {run['result']!r}")
        assert "Traceback" not in err, err
        assert run["result"]  # a result it wrote, not a crash
        assert plant.stats.rejected_setpoints == before.rejected_setpoints, plant.stats.last_rejection
        state = plant.core.state
        assert np.all(np.isfinite(state.position)) and np.all(np.isfinite(state.velocity))
        assert state.position[2] > 0.2 or state.landed  # holding, landing or landed: not a fall
    finally:
        await plant.close()
