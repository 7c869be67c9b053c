"""The service killed (SIGKILL) in flight: the plant's offboard-loss failsafe holds, a restarted service takes over.

Both are subprocesses; the test watches the vehicle on the plant's GCS link.
"""

from __future__ import annotations

import asyncio
import signal
import subprocess

import pytest

from plant.link import MavlinkLink
from plant.link import free_local_port
from support.processes import flying, start_fcplant, start_service, steady


@pytest.mark.realtime
async def test_a_killed_service_leaves_the_vehicle_holding_and_a_restarted_one_takes_over(tmp_path) -> None:
    service_port, bind_port = free_local_port(), free_local_port()
    async with await MavlinkLink.open("udpin:127.0.0.1:0", system=255, component=190) as gcs:
        plant = start_fcplant(service_port, bind_port, gcs.local_address[1])
        services = [start_service(service_port, tmp_path / "first")]
        try:
            await flying(gcs, timeout=90.0)
            await steady(gcs, timeout=60.0)  # holding, not still climbing: the failsafe holds from there
            services[0].send_signal(signal.SIGKILL)
            services[0].wait(timeout=10)
            # The plant: offboard lost after COM_OF_LOSS_T, then it holds where it was, armed.
            altitude = None
            async with asyncio.timeout(30.0):
                async for rx in gcs.messages():
                    if rx.msg.get_type() == "ODOMETRY":
                        altitude = -rx.msg.z
                    if rx.msg.get_type() == "STATUSTEXT" and "Failsafe: offboard lost" in rx.msg.text:
                        break
            held = []
            async with asyncio.timeout(30.0):
                async for rx in gcs.messages():
                    if rx.msg.get_type() == "ODOMETRY":
                        held.append(-rx.msg.z)
                        if len(held) >= 20:  # 2 s of the GCS link's 10 Hz stream
                            break
            assert altitude is not None and altitude > 0.4 and min(held) > altitude - 0.3
            services.append(start_service(service_port, tmp_path / "second"))
            await flying(gcs, timeout=90.0)  # the new service streams, switches to OFFBOARD, flies
            assert services[1].poll() is None and plant.poll() is None
        finally:
            for process in (*services, plant):
                if process.poll() is None:
                    process.terminate()
                    try:
                        process.communicate(timeout=30)
                    except subprocess.TimeoutExpired:
                        process.kill()
                        process.communicate()
