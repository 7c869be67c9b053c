"""Hold mode: a ground station moves the vehicle with SET_POSITION_TARGET_LOCAL_NED, then
SIGINT stops the service, which hands the vehicle to the autopilot's landing."""

from __future__ import annotations

import asyncio
import signal

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.flightlog import read_flight_log
from plant.link import MavlinkLink

from .conftest import run_folder_of, run_summary, start_service
from .test_e2e_params import Gcs

pytestmark = pytest.mark.e2e
TARGET_NED = (1.0, -0.5, -2.5)  # 1 m north, 0.5 m east, 2.5 m up
POSITION_ONLY = 0b0000110111111000  # ignore velocity, acceleration, yaw rate
SETTLED_SPEED = 0.05  # m/s: the transit to the target has ended (it ends at rest)


async def test_gcs_position_target_is_followed_and_sigint_leaves_the_vehicle_landing(plant_factory, tmp_path):
    plant = plant_factory("iv-hover")
    out = tmp_path / "runs"
    service = start_service(plant, out, "--hold", "--law", "pid", "--quiet")
    gcs = Gcs(await MavlinkLink.open(f"udpin:127.0.0.1:{plant.gcs_port}", system=255, component=190))
    try:
        # GIVEN the service holding
        await gcs.expect(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("holding"), 180.0)
        # WHEN the ground station streams a position target to component 191 (2 Hz, as PX4 wants)
        async def stream_target() -> None:
            while True:
                gcs.send(gcs.link.mav.set_position_target_local_ned_encode(
                    0, 1, 191, mavlink.MAV_FRAME_LOCAL_NED, POSITION_ONLY, *TARGET_NED, 0, 0, 0, 0, 0, 0, 0.0, 0.0))
                await asyncio.sleep(0.5)
        streaming = asyncio.create_task(stream_target())
        # THEN the vehicle (as the autopilot reports it) gets there and comes to rest. Near alone
        # is not arrival: on a loaded machine the plant flies on in real time while the service
        # waits for a core, and the vehicle can pass within 0.1 m of the target ahead of the
        # reference, whose transit has not ended yet (seen: vehicle 0.096 m, reference 0.114 m).
        await gcs.expect(lambda m: m.get_type() == "ODOMETRY"
                         and np.linalg.norm(np.subtract((m.x, m.y, m.z), TARGET_NED)) < 0.1
                         and np.linalg.norm((m.vx, m.vy, m.vz)) < SETTLED_SPEED, 180.0)
        streaming.cancel()
        # WHEN the service is interrupted
        service.send_signal(signal.SIGINT)
        code = await asyncio.to_thread(service.wait, 60)
        # THEN the autopilot is landing (PX4 AUTO.LAND: main mode 4, sub mode 6)
        beat = await gcs.expect(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                                and (m.custom_mode >> 16) & 0xFF == 4 and m.custom_mode >> 24 == 6, 30.0)
        assert beat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        gcs.task.cancel()
        await gcs.link.close()
        if service.poll() is None:
            service.kill()
    assert code == 0, service.stdout.read()
    folder = run_folder_of(out)
    summary = run_summary(folder)
    assert summary["result"] == "stopped"
    assert any(e["event"].startswith("stop requested: landing handed to the autopilot (NAV_LAND")
               for e in summary["events"])
    log = read_flight_log(folder / "flight.tlog")
    assert log.meta["scenario"] is None
    target_nwu = [1.0, 0.5, 2.5]  # NED (1, −0.5, −2.5)
    assert np.linalg.norm(log.y_ref[-1, :3] - target_nwu) < 0.1
    assert np.linalg.norm(log.y[-1, :3] - target_nwu) < 0.15
