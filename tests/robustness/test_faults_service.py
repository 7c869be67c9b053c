"""The plant killed (SIGKILL) under a flying ``fcservice run --hold``, and restarted: the service notices and resumes.

Both are subprocesses; the test watches the vehicle as a ground station would, on the plant's
GCS link.
"""

from __future__ import annotations

import asyncio
import json
import signal
import time

import pytest

from plant.link import MavlinkLink
from plant.link import free_local_port
from support.processes import flying, start_fcplant, start_service


@pytest.mark.realtime
async def test_a_killed_plant_is_detected_and_the_service_flies_the_restarted_one(tmp_path) -> None:
    service_port, bind_port = free_local_port(), free_local_port()
    async with await MavlinkLink.open("udpin:127.0.0.1:0", system=255, component=190) as gcs:
        gcs_port = gcs.local_address[1]
        service = start_service(service_port, tmp_path)
        plants = [start_fcplant(service_port, bind_port, gcs_port)]
        try:
            await flying(gcs, timeout=90.0)
            plants[0].send_signal(signal.SIGKILL)
            plants[0].wait(timeout=10)
            killed_at = time.time()
            await asyncio.sleep(5.0)  # longer than the service's 3 s heartbeat timeout
            restarted_at = time.time()
            plants.append(start_fcplant(service_port, bind_port, gcs_port))
            restarted_t = await flying(gcs, timeout=90.0)
            assert restarted_t < 60.0  # a fresh vehicle's clock: the service took off again with it
            assert service.poll() is None
            service.send_signal(signal.SIGTERM)
            _, err = service.communicate(timeout=60)
            assert "Traceback" not in err, err
            (run,) = [json.loads(path.read_text()) for path in tmp_path.glob("*/run.json")]
            lost = [event["wall_time"] for event in run["events"] if "link lost" in event["event"]]
            # Detected while the plant was dead (3 s heartbeat timeout), not only once it came back.
            assert len(lost) == 1 and killed_at < lost[0] < restarted_at, run["events"]
            print(f"plant killed: the service said so after {lost[0] - killed_at:.2f} s")
        finally:
            for process in (service, *plants):
                if process.poll() is None:
                    process.kill()
                    process.communicate()
