"""Fuzzing the service's MAVLink intake over real UDP while it flies: ``fcservice run --hold`` as a subprocess.

The fuzz is aimed at what the service reads (ODOMETRY and HEARTBEAT spoofed as the vehicle,
PARAM_SET on component 191, COMMAND_ACK, SET_POSITION_TARGET_LOCAL_NED, …). The service must
stay up, keep flying, never send the plant a setpoint it refuses (a NaN would be refused and
counted there), keep its memory bounded, and exit cleanly on SIGTERM with the damage counted
in its run.json. SERVICE_FUZZ_INPUTS (default 100 000 per test) sets the size; the figures of
a run are printed (``-s``).
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.modes import Mode
from plant.autopilot.server import PlantConfig, PlantServer
from support.plant_fuzz import SERVICE_MESSAGES, fuzz_inputs
from plant.link import free_local_port
from support.processes import start_service

INPUTS = int(os.environ.get("SERVICE_FUZZ_INPUTS", "100000"))
RSS_GROWTH_MAX_MB = 32.0
PER_DATAGRAM = 4  # inputs strung into one datagram: a quarter of the syscalls on both sides


def udp_drops(port: int) -> int:
    """Datagrams the kernel dropped for the socket bound to 127.0.0.1:`port` (receive buffer full)."""
    local = f"0100007F:{port:04X}"
    with open("/proc/net/udp") as table:
        for line in table.readlines()[1:]:
            fields = line.split()
            if fields[1] == local:
                return int(fields[-1])
    return 0


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


async def until(predicate, timeout: float, poll: float = 0.05) -> None:
    async with asyncio.timeout(timeout):
        while not predicate():
            await asyncio.sleep(poll)


async def fuzz_a_flying_service(tmp_path, seed: int, spoof_vehicle: bool):
    """Start a plant and ``fcservice run --hold``, fuzz the service once it hovers, then SIGTERM it.

    Returns (plant stats before, plant, whether the service was alive at the end, its exit code,
    its stderr, its run.json) — the plant still open; the caller closes it.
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
        started = time.perf_counter()
        rss_warm = None
        drops_before = drops = udp_drops(port)
        pause = 0.002
        sent = 0
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            attacker.setblocking(False)
            while sent < INPUTS:
                for _ in range(100):
                    count = min(PER_DATAGRAM, INPUTS - sent)
                    try:
                        attacker.sendto(b"".join(next(stream) for _ in range(count)), ("127.0.0.1", port))
                    except BlockingIOError:
                        pass
                    sent += count
                await asyncio.sleep(pause)  # the in-process plant flies on meanwhile
                # What the service has no time to read the kernel drops: slow down when it does.
                drops, last = udp_drops(port), drops
                pause = min(2 * pause, 0.1) if drops > last else max(0.9 * pause, 0.001)
                if service.poll() is not None:
                    break  # died: the assertions below say how
                if rss_warm is None and sent >= INPUTS // 10:
                    rss_warm = rss_mb(service.pid)  # after warm-up: allocator pools, caches
                if sent % 1_000_000 < 100 * PER_DATAGRAM:
                    print(f"{sent} inputs, {time.perf_counter() - started:.0f} s, service RSS "
                          f"{rss_mb(service.pid):.1f} MB, {drops - drops_before} datagrams dropped", flush=True)
        await asyncio.sleep(2.0)  # what the service does with the last of it
        seconds = time.perf_counter() - started
        dropped = udp_drops(port) - drops_before
        alive = service.poll() is None
        growth = rss_mb(service.pid) - rss_warm if alive and rss_warm is not None else 0.0
        if alive:
            service.send_signal(signal.SIGTERM)
        _, err = service.communicate(timeout=60)
        (run,) = [json.loads(path.read_text()) for path in tmp_path.glob("*/run.json")]
        link = run["link"]
        print(f"\nservice fuzz (spoof_vehicle={spoof_vehicle}, seed {seed}): {sent} inputs in "
              f"{-(-sent // PER_DATAGRAM)} datagrams, {seconds:.1f} s ({sent / seconds:.0f} inputs/s), "
              f"{dropped} datagrams dropped by the kernel; service decoded {link['rx_messages']} frames, "
              f"{link['rx_bad_bytes']} bad bytes, refused {run['refused']}; RSS growth after warm-up "
              f"{growth:.2f} MB; exit {service.returncode}, result {run['result']!r}")
        assert growth < RSS_GROWTH_MAX_MB
        return before, plant, alive, service.returncode, err, run
    except BaseException:
        await plant.close()
        raise
    finally:
        if service.poll() is None:
            service.kill()
            service.communicate()


@pytest.mark.realtime
async def test_fuzz_from_strangers_the_service_flies_on(tmp_path) -> None:
    before, plant, alive, code, err, run = await fuzz_a_flying_service(tmp_path, seed=11, spoof_vehicle=False)
    try:
        assert alive and code == 0 and "Traceback" not in err, (run["result"], err)
        assert plant.stats.rejected_setpoints == before.rejected_setpoints, plant.stats.last_rejection
        assert run["link"]["rx_bad_bytes"] > 0  # it did eat the fuzz
        assert np.all(np.isfinite(plant.core.state.position))
    finally:
        await plant.close()


@pytest.mark.realtime
async def test_fuzz_spoofing_the_vehicle_is_ignored_and_the_service_flies_on(tmp_path) -> None:
    """Unsigned, anyone can claim to be system 1/1, but not send from the vehicle's address:
    what only the vehicle may say (HEARTBEAT, ODOMETRY, COMMAND_ACK, …) from elsewhere is
    counted as spoofed and ignored, so the flight goes on to a clean stop."""
    before, plant, alive, code, err, run = await fuzz_a_flying_service(tmp_path, seed=12, spoof_vehicle=True)
    try:
        assert alive and code == 0 and "Traceback" not in err, (run["result"], err)
        assert run["result"] == "stopped"
        assert not [e for e in run["events"] if e["event"].startswith(("flight aborted", "vehicle link lost",
                                                                        "vehicle clock restarted"))]
        assert run["refused"].get("spoofed HEARTBEAT", 0) > 0 and run["refused"].get("spoofed ODOMETRY", 0) > 0
        assert plant.stats.rejected_setpoints == before.rejected_setpoints, plant.stats.last_rejection
        state = plant.core.state
        assert np.all(np.isfinite(state.position)) and np.all(np.isfinite(state.velocity))
        # Still flying: the fuzz's SET_POSITION_TARGET_LOCAL_NED may move the hold (never below 0.3 m).
        assert state.position[2] > 0.2
    finally:
        await plant.close()
