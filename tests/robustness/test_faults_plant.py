"""Faults on the plant side: the service goes silent, the plant is killed and restarted, a tlog is cut by SIGKILL."""

from __future__ import annotations

import asyncio
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.autopilot_client import Client, attitude_hover, is_offboard, start_plant, take_off
from plant.link import MavlinkLink, read_tlog
from plant.link import free_local_port
from support.processes import start_fcplant

KEY = bytes(range(32))


@pytest.mark.realtime
async def test_a_silent_service_triggers_the_offboard_loss_failsafe_and_the_vehicle_holds() -> None:
    client = await Client.open()
    plant = await start_plant(client)  # lockstep: when the setpoints stop, real time takes over
    try:
        setpoint = attitude_hover([0.0, 0.0, 1.0])
        await take_off(client, setpoint, climb_until=4.0)
        assert is_offboard(client.heartbeat)
        silent_from = client.last_odometry.t
        # The service says nothing more; the plant must notice on its own.
        loss = await client.wait_for(
            lambda rx: rx.msg.get_type() == "STATUSTEXT" and "Failsafe: offboard lost" in rx.msg.text, timeout=20.0)
        assert "Position" in loss.msg.text
        detected = client.last_odometry.t - silent_from
        assert 0.9 <= detected <= 1.2  # COM_OF_LOSS_T = 1 s, in simulation time
        hold_at = client.last_odometry.position
        await client.wait_for(lambda rx: rx.msg.get_type() == "ODOMETRY" and client.last_odometry.t > silent_from + 4.0,
                              timeout=30.0)
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT" and rx.msg.get_srcComponent() == 1)
        assert not is_offboard(client.heartbeat) and plant.modes.armed and plant.modes.failsafe
        assert np.linalg.norm(client.last_odometry.position - hold_at) < 0.3  # holding, not falling
    finally:
        await plant.close()
        await client.close()


async def heartbeats_from(link: MavlinkLink, count: int, timeout: float) -> list:
    found = []
    async with asyncio.timeout(timeout):
        async for rx in link.messages():
            if rx.msg.get_type() == "HEARTBEAT" and rx.msg.get_srcComponent() == 1:
                found.append(rx)
                if len(found) >= count:
                    return found
    raise AssertionError("link closed")


@pytest.mark.realtime
async def test_a_killed_plant_restarts_on_its_ports_and_signed_links_resume(tmp_path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    bind_port = free_local_port()
    async with await MavlinkLink.open("udpin:127.0.0.1:0", system=1, component=191, signing_key=KEY) as service:
        port = service.local_address[1]
        first = start_fcplant(port, bind_port, key_file=key_file)
        try:
            await heartbeats_from(service, 2, timeout=30.0)
            service.send(service.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                         1, 0, 0, 0, 0, 0, 0))
            first.send_signal(signal.SIGKILL)
            first.wait(timeout=10)
            while not service._queue.empty():  # what the first plant said before it died
                service._queue.get_nowait()
            replayed_before = service.stats.rx_replayed
            second = start_fcplant(port, bind_port, key_file=key_file)
            try:
                beats = await heartbeats_from(service, 2, timeout=30.0)
                # A fresh vehicle: disarmed, and its signed frames are newer than the dead one's.
                assert all(not beat.msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for beat in beats)
                assert all(beat.msg._signed for beat in beats)
                assert service.stats.rx_replayed == replayed_before
                # The service can command it again on the same ports.
                service.send(service.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                             mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                             0, 0, 0, 0, 0, 0))
                async with asyncio.timeout(20.0):
                    async for rx in service.messages():
                        if rx.msg.get_type() == "AUTOPILOT_VERSION":
                            break
            finally:
                second.terminate()
                assert "Traceback" not in second.communicate(timeout=10)[1]
        finally:
            if first.poll() is None:
                first.kill()


WRITER = textwrap.dedent("""
    import sys
    from pymavlink.dialects.v20 import common as mavlink
    from plant.link import TlogWriter
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with TlogWriter(sys.argv[1]) as tlog:
        n = 0
        while True:
            codec.seq = n % 256
            tlog.write(codec.named_value_int_encode(0, b"N", n).pack(codec), 1.7e9 + n * 1e-3)
            n += 1
            if n % 1000 == 0:
                print(n, flush=True)
""")


def test_a_tlog_cut_by_sigkill_mid_write_reads_back_up_to_the_kill(tmp_path) -> None:
    path = tmp_path / "killed.tlog"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        reported = 0
        while reported < 5_000:
            reported = int(writer.stdout.readline())
        writer.send_signal(signal.SIGKILL)  # while it is writing: no close, no atexit
        writer.wait(timeout=10)
    finally:
        if writer.poll() is None:
            writer.kill()
    values = [msg.value for _, msg in read_tlog(path)]
    # Every frame written before the last report is there, in order, each one whole.
    assert len(values) >= reported
    assert values == list(range(len(values)))
    size = path.stat().st_size
    assert size - len(values) * (8 + len(mavlink.MAVLink(None).named_value_int_encode(0, b"N", 1).pack(
        mavlink.MAVLink(None)))) < 64  # at most the tail of one frame is lost


@pytest.mark.realtime
def test_the_tlog_of_a_killed_plant_is_readable_up_to_the_kill(tmp_path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    path = tmp_path / "plant.tlog"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(20.0)
        plant = start_fcplant(listener.getsockname()[1], 0, key_file=key_file, tlog=path)
        try:
            heard = 0
            while heard < 200:  # telemetry flowing: the tlog is being written
                listener.recvfrom(4096)
                heard += 1
            plant.send_signal(signal.SIGKILL)
            plant.wait(timeout=10)
            killed_at = time.time()
        finally:
            if plant.poll() is None:
                plant.kill()
    frames = list(read_tlog(path))
    assert len(frames) >= 200
    kinds = {msg.get_type() for _, msg in frames}
    assert {"HEARTBEAT", "ODOMETRY"} <= kinds
    stamps = [stamp for stamp, _ in frames]
    assert stamps == sorted(stamps) and stamps[-1] <= killed_at
    # Read back without the key: whole frames, and the plant's own carry their signature.
    assert all(msg.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED for _, msg in frames)
