"""The service trusts only the vehicle: what only the vehicle may say, from anywhere else, is spoofed.

Unsigned MAVLink lets anyone write system 1, component 1 into a frame; what a spoofer on
another port cannot fake is the address the vehicle's heartbeats come from. Here: the rules on
single frames (``FlightService._dispatch``), the service's own long STATUSTEXTs sent as chunks
and a ground station putting them back together, and a flight that a spoofer on another UDP
port tries to disturb during its take-off (COMMAND_ACK DENIED, ODOMETRY far away, HEARTBEAT
disarmed).
"""

from __future__ import annotations

import asyncio
import json
import signal

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.app import FlightService
from fcservice.service.options import ServiceOptions
from fcservice.service.statustext import printable, statustext_messages
from plant.autopilot.modes import Mode
from plant.autopilot.server import PlantConfig, PlantServer
from plant.link import MavlinkLink, Received, free_local_port
from support.processes import start_service
from support.ground_station import KEY, reassemble, signer

VEHICLE = ("127.0.0.1", 40001)
SPOOFER = ("127.0.0.1", 40002)


def received(msg: mavlink.MAVLink_message, addr, system: int = 1, component: int = 1,
             key: bytes | None = None) -> Received:
    """`msg` as the link hands it over: decoded from its frame (signed with `key`), with who sent it."""
    codec = signer(key, system, component)
    raw = bytes(msg.pack(codec))
    return Received(codec.decode(bytearray(raw)), raw, addr, 0.0)


def heartbeat(armed: bool) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def odometry(time_s: float, north: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_odometry_message(
        int(time_s * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, north, 0.0, -1.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [float("nan")] * 21, [float("nan")] * 21)


@pytest.fixture
def service(tmp_path) -> FlightService:
    service = FlightService(ServiceOptions(hold=True), tmp_path)
    service._dispatch(received(heartbeat(armed=True), VEHICLE))
    return service


def test_the_first_autopilot_heartbeat_names_the_vehicle_and_its_address(service) -> None:
    assert (service.status.system, service.status.component, service.status.address) == (1, 1, VEHICLE)
    assert service.status.armed


def test_what_only_the_vehicle_may_say_is_ignored_and_counted_from_another_address(service) -> None:
    service._dispatch(received(odometry(5.0, 0.0), VEHICLE))
    for msg in (heartbeat(armed=False), odometry(6.0, 1000.0),
                mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND),
                mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, b"Failsafe: land now")):
        service._dispatch(received(msg, SPOOFER))
    assert service.status.armed and service.status.state_time == 5.0
    assert float(service.status.state.position[0]) == 0.0
    assert service.status.landed_state == mavlink.MAV_LANDED_STATE_UNDEFINED
    assert not any("Failsafe" in event["event"] for event in service.events)
    assert service.refused == {"spoofed HEARTBEAT": 1, "spoofed ODOMETRY": 1, "spoofed EXTENDED_SYS_STATE": 1,
                               "spoofed STATUSTEXT": 1}
    # A ground station's heartbeat (its own ids, from anywhere) is nobody's spoof.
    service._dispatch(received(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4, 3), SPOOFER,
                               system=255, component=190))
    assert sum(service.refused.values()) == 4


def test_after_a_link_loss_the_vehicle_may_come_back_from_a_new_address(service) -> None:
    restarted = ("127.0.0.1", 40003)
    service.status.heartbeat_wall -= 1.0  # the vehicle silent for 1 s: restarting elsewhere
    service._dispatch(received(heartbeat(armed=False), restarted))  # before the loss is declared: not yet believed
    assert service.status.address == VEHICLE and service.status.armed
    service._declare_lost()
    service._dispatch(received(heartbeat(armed=False), restarted))
    assert service.status.address == restarted and not service.status.armed and not service.lost
    assert service.events[-1]["event"] == "vehicle heard from 127.0.0.1:40003 now"


def test_after_a_link_loss_an_address_caught_spoofing_is_still_not_the_vehicle(service) -> None:
    service._dispatch(received(odometry(1.0, 1000.0), SPOOFER))
    service._declare_lost()
    service._dispatch(received(heartbeat(armed=False), SPOOFER))
    assert service.status.address == VEHICLE and service.lost and service.status.armed
    service._dispatch(received(heartbeat(armed=True), VEHICLE))
    assert not service.lost


class SigningLink:
    """What the service uses of a MavlinkLink that signs (the frames it sends are kept)."""

    signing = True

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.sent: list = []

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sent.append(msg)


def test_with_signing_only_signed_frames_are_the_vehicle_s(tmp_path) -> None:
    service = FlightService(ServiceOptions(hold=True, signing_key=KEY), tmp_path)
    service.link = SigningLink()
    service._dispatch(received(heartbeat(armed=True), VEHICLE))  # unsigned: anyone's
    assert service.status.system is None
    service._dispatch(received(heartbeat(armed=True), VEHICLE, key=KEY))
    assert service.status.address == VEHICLE and service.status.armed
    service._dispatch(received(heartbeat(armed=False), VEHICLE))
    service._dispatch(received(odometry(1.0, 1000.0), VEHICLE))
    assert service.status.armed and service.status.state is None
    assert service.refused == {"spoofed HEARTBEAT": 1, "spoofed ODOMETRY": 1}


async def test_a_command_ack_answers_only_a_command_in_flight_with_a_known_result(service) -> None:
    ack = mavlink.MAVLink_command_ack_message
    service._dispatch(received(ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191),
                               VEHICLE))  # answers nothing we asked
    future = asyncio.get_running_loop().create_future()
    service._acks[mavlink.MAV_CMD_DO_SET_MODE] = future
    service._dispatch(received(ack(mavlink.MAV_CMD_DO_SET_MODE, 79, 0, 0, 1, 191), VEHICLE))  # no such MAV_RESULT
    service._dispatch(received(ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED, 0, 0, 7, 191), VEHICLE))
    service._dispatch(received(ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191), SPOOFER))
    assert not future.done()
    assert service.refused["COMMAND_ACK answering no command of ours"] == 3
    assert service.refused["spoofed COMMAND_ACK"] == 1
    service._dispatch(received(ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191), VEHICLE))
    assert future.result() == mavlink.MAV_RESULT_ACCEPTED


def test_received_statustext_is_made_printable_before_it_is_logged(service) -> None:
    evil = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"ok\x1b[2J\x07\xff\xfe\r\nend")
    service._dispatch(received(evil, VEHICLE))
    text = service.events[-1]["event"]
    assert text == "vehicle: ok\ufffd[2J\ufffd\ufffd\ufffd\ufffd\ufffdend" and text.isprintable()
    assert printable("Takeoff complete") == "Takeoff complete"


@pytest.mark.parametrize("length, chunks", [(0, 1), (50, 1), (51, 2), (100, 3), (120, 3), (5000, 21)])
def test_a_long_statustext_is_sent_in_chunks_a_ground_station_reassembles(length, chunks) -> None:
    text = "".join(chr(ord("a") + k % 26) for k in range(length))
    messages = statustext_messages(text, mavlink.MAV_SEVERITY_INFO, 7)
    codec = mavlink.MAVLink(None)
    decoded = [codec.decode(bytearray(m.pack(codec))) for m in messages]
    assert len(decoded) == chunks
    assert [m.id for m in decoded] == ([0] if chunks == 1 else [7] * chunks)
    assert [m.chunk_seq for m in decoded] == ([0] if chunks == 1 else list(range(chunks)))
    assert reassemble(decoded) == [text[:1000]]
    (wide,) = statustext_messages("wind → 3 m/s", mavlink.MAV_SEVERITY_INFO, 1)
    assert codec.decode(bytearray(wide.pack(codec))).text == "wind ? 3 m/s"


@pytest.mark.realtime
async def test_a_spoofer_on_another_port_does_not_disturb_the_take_off(tmp_path) -> None:
    port = free_local_port()
    # the exact state: the bound below is about the spoofer, not the estimator's drift (0.48 m once in CI)
    plant = PlantServer(PlantConfig(api=f"udpout:127.0.0.1:{port}?bind=127.0.0.1:0", gcs=None, estimator="truth"))
    await plant.__aenter__()
    service = start_service(port, tmp_path)
    spoofer = await MavlinkLink.open(f"udpout:127.0.0.1:{port}", system=1, component=1)
    try:
        async with asyncio.timeout(60.0):
            while plant.modes.mode is not Mode.OFFBOARD:  # the vehicle is found, arming is next
                await asyncio.sleep(0.01)
        hovering_since = None
        async with asyncio.timeout(90.0):
            while hovering_since is None or plant.core.state.t < hovering_since + 3.0:
                for command in (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE,
                                mavlink.MAV_CMD_USER_1):
                    spoofer.send(spoofer.mav.command_ack_encode(command, mavlink.MAV_RESULT_DENIED, 0, 0, 1, 191))
                spoofer.send(heartbeat(armed=False))
                spoofer.send(odometry(plant.core.state.t + 0.01, 1000.0))
                spoofer.send(spoofer.mav.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, b"spoofed"))
                await asyncio.sleep(0.02)
                if hovering_since is None and plant.core.state.position[2] >= 0.5:
                    hovering_since = plant.core.state.t
        position = plant.core.state.position.copy()
        service.send_signal(signal.SIGTERM)
        _, err = service.communicate(timeout=60)
        (run,) = [json.loads(path.read_text()) for path in tmp_path.glob("*/run.json")]
        assert service.returncode == 0 and "Traceback" not in err, err
        assert run["result"] == "stopped"
        assert plant.modes.armed
        assert np.all(np.abs(position[:2]) < 0.3)  # never pulled toward the spoofed 1 km
        for kind in ("HEARTBEAT", "ODOMETRY", "COMMAND_ACK", "STATUSTEXT"):
            assert run["refused"][f"spoofed {kind}"] > 10, run["refused"]
        events = [event["event"] for event in run["events"]]
        assert "armed" in events and "taking off" in events
        assert not [e for e in events if e.startswith(("flight aborted", "vehicle link lost", "vehicle clock",
                                                       "vehicle: spoofed"))]
    finally:
        await spoofer.close()
        if service.poll() is None:
            service.kill()
            service.communicate()
        await plant.close()
