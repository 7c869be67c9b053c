"""``--fidelity px4`` over real UDP, lockstep: what differs from ``ideal``, each as PX4 SITL does it.

The same rules, judged against real PX4 too, are in tests/conformance; here they run fast and
deterministically, with the plant in process so the truth can be compared with the estimate.
"""

from __future__ import annotations


import numpy as np
import pytest
from support.autopilot_client import Client, attitude_hover, start_plant, take_off
from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.fidelity import EXTENSION_CAPABILITY
from plant.autopilot.server import PlantConfig
from plant.cli import build_parser, config_from_args

HOVER = np.array([0.0, 0.0, 1.5])
LEVEL = (1.0, 0.0, 0.0, 0.0)


async def _acks(client: Client, command: int, *params: float) -> list[int]:
    client.command(command, *params)
    first = await client.wait_for(lambda rx: rx.msg.get_type() == "COMMAND_ACK" and rx.msg.command == command)
    results = [first.msg.result]
    try:
        while True:
            rx = await client.wait_for(lambda rx: rx.msg.get_type() == "COMMAND_ACK" and rx.msg.command == command,
                                       timeout=0.3)
            results.append(rx.msg.result)
    except TimeoutError:
        return results


async def _version(client: Client) -> mavlink.MAVLink_autopilot_version_message:
    client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    return (await client.wait_for(lambda rx: rx.msg.get_type() == "AUTOPILOT_VERSION")).msg


async def test_px4_commands_boot_mode_and_version(client: Client) -> None:
    plant = await start_plant(client, fidelity="px4")
    try:
        assert client.heartbeat.custom_mode == 0x03040000 and client.heartbeat.base_mode == 29   # AUTO.LOITER
        assert await _acks(client, mavlink.MAV_CMD_USER_1) == [mavlink.MAV_RESULT_UNSUPPORTED]
        assert await _acks(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == [mavlink.MAV_RESULT_ACCEPTED] * 2
        version = await _version(client)
        assert version.flight_sw_version >> 16 == 0x0112 and not version.capabilities & EXTENSION_CAPABILITY
        # no torque setpoints: dropped (PX4 has no handler), never flown, never a stream
        for _ in range(5):
            client.link.send(client.actuator_target((0.0, 0.0, 0.0), 0.5))
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT", timeout=3.0)
        assert plant.stats.ignored_setpoints == 5 and plant.stats.accepted_setpoints == 0
        # OFFBOARD is taken disarmed without a stream; arming is refused, in PX4's words
        assert await _acks(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == [mavlink.MAV_RESULT_ACCEPTED] * 2
        assert await _acks(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
        assert any("Resolve system health failures" in text for _, text in client.statustexts)
    finally:
        await plant.close()


async def test_the_torque_extension_brings_back_torque_setpoints_and_the_scenario_command(client: Client) -> None:
    plant = await start_plant(client, fidelity="px4", extensions=("torque",))
    try:
        assert (await _version(client)).capabilities & EXTENSION_CAPABILITY
        assert await _acks(client, mavlink.MAV_CMD_USER_1, -1) == [mavlink.MAV_RESULT_ACCEPTED]
        client.link.send(client.actuator_target((0.0, 0.0, 0.0), 0.0))
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT", timeout=3.0)
        assert plant.stats.accepted_setpoints == 1 and plant.stats.ignored_setpoints == 0
    finally:
        await plant.close()


async def test_ideal_keeps_todays_answers_and_advertises_its_torque_setpoints(client: Client) -> None:
    plant = await start_plant(client, fidelity="ideal")
    try:
        assert (client.heartbeat.custom_mode >> 16) & 0xFF == 3            # POSCTL, as before
        assert await _acks(client, mavlink.MAV_CMD_DO_SET_MODE, 1, 3) == [mavlink.MAV_RESULT_ACCEPTED]
        assert (await _version(client)).capabilities & EXTENSION_CAPABILITY
    finally:
        await plant.close()


async def test_px4_flight_estimate_cycle_and_landing_by_the_land_detector(client: Client) -> None:
    plant = await start_plant(client, fidelity="px4")
    try:
        states = []
        await take_off(client, attitude_hover(HOVER), climb_until=4.0)
        await client.fly(lambda s: attitude_hover(HOVER)(client, s), until=lambda s: s.t >= 6.0, on_state=states.append)
        steps = np.diff([s.t for s in states])
        assert np.allclose(steps, 0.008, atol=1e-6)   # one ODOMETRY per estimator cycle, lockstep too
        odometry = next(rx.msg for rx in reversed(client.heard) if rx.msg.get_type() == "ODOMETRY")
        assert odometry.child_frame_id == mavlink.MAV_FRAME_LOCAL_NED
        truth = plant.core.state
        estimate_error = states[-1].position - truth.position
        assert 0.0 < np.linalg.norm(estimate_error) < 3.0   # the estimate, not the truth
        # held by the estimate: the truth sits off the target by the estimator's error
        assert abs(truth.position[2] + estimate_error[2] - HOVER[2]) < 0.2

        assert await _acks(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == [mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
        assert any(text == "Disarming denied: not landed" for _, text in client.statustexts)
        cut = lambda s: client.attitude_target(LEVEL, 0.05)  # noqa: E731
        touched = await client.fly(cut, until=lambda s: plant.core.state.landed, timeout=30.0)
        assert not plant.landed
        landed = await client.fly(cut, until=lambda s: plant.landed, timeout=30.0)
        # contact, maybe landed, landed: LNDMC_TRIG_TIME / 3 each, tripled with SIH's range finder
        assert landed.t - touched.t == pytest.approx(3.0, abs=0.1)
        assert await _acks(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == [mavlink.MAV_RESULT_ACCEPTED]
    finally:
        await plant.close()


def test_cli_fidelity_extension_estimator_and_ports_follow_the_api_port() -> None:
    args = build_parser().parse_args(["--fidelity", "px4", "--extension", "torque", "--estimator", "truth",
                                      "--api", "127.0.0.1:14541"])
    config = config_from_args(args)
    assert (config.fidelity, config.extensions, config.estimator_kind) == ("px4", ("torque",), "truth")
    assert config.api == "udpout:127.0.0.1:14541?bind=0.0.0.0:14581"
    assert config.gcs == "udpout:127.0.0.1:14550?bind=0.0.0.0:18571"   # PX4 SITL instance 1's ports
    assert PlantConfig(fidelity="px4").estimator_kind == "model"
    assert PlantConfig(fidelity="ideal").estimator_kind == "truth"
    with pytest.raises(ValueError, match="fidelity"):
        PlantConfig(fidelity="betaflight")
