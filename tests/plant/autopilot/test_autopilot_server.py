"""The emulated autopilot over real UDP on loopback, lockstep: OFFBOARD rules, failsafe,
setpoint validation, forwarding, parameters and commands, seen by a pymavlink client.
"""

from __future__ import annotations

import asyncio
import struct

import numpy as np
import pytest
from support.autopilot_client import Client, attitude_hover, is_offboard, start_plant, take_off
from pymavlink.dialects.v20 import common as mavlink

from plant.autopilot.server import PlantConfig, PlantServer, _epoll_sleep
from plant.scenario import scenario_names

HOVER = np.array([0.0, 0.0, 1.0])
PERIOD = 1.0 / 250.0


async def test_offboard_is_refused_without_a_setpoint_stream(client: Client) -> None:
    plant = await start_plant(client)
    try:
        await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT")
        result = await client.command_ack(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
        assert result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        client.link.send(client.attitude_target((1.0, 0.0, 0.0, 0.0), 0.0))  # one setpoint is no stream
        assert await client.command_ack(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        heartbeat = await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT")
        assert not is_offboard(heartbeat.msg)
        assert any("Offboard rejected" in text for _, text in client.statustexts)
    finally:
        await plant.close()


@pytest.mark.realtime
async def test_stopping_the_stream_triggers_the_failsafe_in_time(client: Client) -> None:
    plant = await start_plant(client)
    try:
        setpoint_of = attitude_hover(HOVER)
        await take_off(client, setpoint_of, climb_until=3.0)
        last_answered = client.last_odometry.t
        client.link.send(setpoint_of(client, client.last_odometry))  # the last setpoint, at last_answered
        failsafe = await client.wait_for(
            lambda rx: rx.msg.get_type() == "STATUSTEXT" and "Failsafe" in rx.msg.text, timeout=5.0)
        assert "lost" in failsafe.msg.text
        after = await client.wait_for(lambda rx: rx.msg.get_type() == "ODOMETRY")
        fired_at = after.msg.time_usec * 1e-6  # the state of the control period that fired it
        assert 1.0 < fired_at - last_answered <= 1.0 + 2 * PERIOD
        heartbeat = await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT")
        assert (heartbeat.msg.custom_mode >> 16) & 0xFF == 3  # POSCTL: hold position
        assert heartbeat.msg.system_status == mavlink.MAV_STATE_CRITICAL
        assert abs(plant.core.state.position[2] - HOVER[2]) < 0.2  # still flying, holding
    finally:
        await plant.close()


async def test_invalid_setpoints_are_rejected_counted_and_the_vehicle_flies_on(client: Client) -> None:
    plant = await start_plant(client)
    try:
        setpoint_of = attitude_hover(HOVER)
        await take_off(client, setpoint_of, climb_until=3.0)
        rng = np.random.default_rng(7)
        nan = float("nan")
        invalid = [
            client.mav.set_attitude_target_encode(0, 1, 1, 7, [nan, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.3),
            client.mav.set_attitude_target_encode(0, 1, 1, 7, [1.1, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.3),
            client.mav.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 1.5),
            client.mav.set_attitude_target_encode(0, 2, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.3),
            client.mav.set_actuator_control_target_encode(0, 0, 1, 1, [nan, 0, 0, 0.3, 0, 0, 0, 0]),
            client.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, 2.0, 0, 0, 0, 0]),
        ]
        sent = 0
        errors: list[float] = []

        def setpoint_with_garbage(client: Client, state):
            nonlocal sent
            tick = len(errors)
            if tick % 40 == 5:
                client.link.send(invalid[sent % len(invalid)])
                sent += 1
            if tick % 40 == 25:
                client.link.send_raw(rng.integers(0, 256, size=40, dtype=np.uint8).tobytes())
            return setpoint_of(client, state)

        start = client.last_odometry.t
        await client.fly(lambda s: setpoint_with_garbage(client, s), until=lambda s: s.t >= start + 4.0,
                         on_state=lambda s: errors.append(float(np.max(np.abs(s.position - HOVER)))))
        assert sent >= 20
        assert plant.stats.rejected_setpoints == sent
        assert max(errors) < 0.05  # nothing invalid reached the physics
        assert plant.api_link.stats.rx_bad_bytes > 0
        assert any("Setpoint rejected" in text for _, text in client.statustexts)
        client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
        status = await client.wait_for(lambda rx: rx.msg.get_type() == "SYS_STATUS")
        assert status.msg.errors_count1 == sent
    finally:
        await plant.close()


async def test_gcs_talks_to_component_191_through_the_plant() -> None:
    service = await Client.open(component=191)
    gcs = await Client.open(component=190)

    config = PlantConfig(api=service.url_for_plant, gcs=gcs.url_for_plant, lockstep=True, fidelity="ideal")
    async with PlantServer(config):
        try:
            for peer in (service, gcs):  # a udpin peer learns the plant's address from its first frame
                await peer.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT")
            request = gcs.mav.param_request_read_encode(1, 191, b"FC_CTRL", -1)
            request_frame = request.pack(gcs.mav)
            gcs.link.send_raw(request_frame)
            got = await service.wait_for(lambda rx: rx.msg.get_type() == "PARAM_REQUEST_READ")
            assert got.raw == request_frame  # forwarded untouched
            service.link.send(service.mav.param_value_encode(b"FC_CTRL", 3.0, 6, 1, 0))
            back = await gcs.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE"
                                      and rx.msg.get_srcComponent() == 191)
            assert back.msg.param_id == "FC_CTRL"
            # A command for the autopilot itself is answered, not forwarded.
            assert await gcs.command_ack(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == mavlink.MAV_RESULT_ACCEPTED
            await gcs.wait_for(lambda rx: rx.msg.get_type() == "AUTOPILOT_VERSION")
            service.link.send(service.mav.heartbeat_encode(18, 8, 0, 0, 4))
            await gcs.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT" and rx.msg.get_srcComponent() == 191)
            heard = [rx.msg.get_type() for rx in service.heard]
            assert "COMMAND_LONG" not in heard
        finally:
            await service.close()
            await gcs.close()


async def test_parameters_over_the_parameter_protocol(client: Client) -> None:
    plant = await start_plant(client)
    try:
        client.link.send(client.mav.param_request_list_encode(1, 1))
        values = []
        while not values or len(values) < values[0].param_count:
            rx = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
            values.append(rx.msg)
        names = {v.param_id for v in values}
        assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "SIM_MODEL", "SIM_SCENARIO", "VEH_MASS"} <= names
        client.link.send(client.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, 9))
        echo = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        assert echo.msg.param_id == "COM_OF_LOSS_T" and echo.msg.param_value == 0.5
        assert plant.values["COM_OF_LOSS_T"] == 0.5
        client.link.send(client.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 100.0, 9))
        refused = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        assert refused.msg.param_value == 0.5  # the old value
        error = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_ERROR")
        assert error.msg.error == mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        client.link.send(client.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", 4.0, 6))  # C-cast INT32
        echo = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        assert plant.values["COM_OBL_RC_ACT"] == 4
        assert struct.unpack("<i", struct.pack("<f", echo.msg.param_value))[0] == 4  # sent bytewise
        client.link.send(client.mav.param_set_encode(1, 1, b"SIM_MODEL", struct.unpack("<f", struct.pack("<i", 1))[0], 6))
        await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        assert plant.core.simulator.model == "thesis"  # rebuilt while disarmed
    finally:
        await plant.close()


async def test_commands_are_acknowledged_with_real_results(client: Client) -> None:
    plant = await start_plant(client)
    try:
        assert await client.command_ack(mavlink.MAV_CMD_DO_REPOSITION) == mavlink.MAV_RESULT_UNSUPPORTED
        assert await client.command_ack(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_DENIED  # not armed
        assert await client.command_ack(mavlink.MAV_CMD_DO_SET_MODE, 1, 1) == mavlink.MAV_RESULT_DENIED  # MANUAL
        assert await client.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 331, 1e5) == mavlink.MAV_RESULT_ACCEPTED
        assert await client.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 24, 1e5) == mavlink.MAV_RESULT_DENIED
        assert await client.command_ack(mavlink.MAV_CMD_REQUEST_MESSAGE, 148) == mavlink.MAV_RESULT_ACCEPTED
        version = await client.wait_for(lambda rx: rx.msg.get_type() == "AUTOPILOT_VERSION")
        assert version.msg.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert await client.command_ack(mavlink.MAV_CMD_USER_1, 99) == mavlink.MAV_RESULT_DENIED
        index = scenario_names().index("iv-hover")
        assert await client.command_ack(mavlink.MAV_CMD_USER_1, index) == mavlink.MAV_RESULT_ACCEPTED
        assert plant.core.simulator.scenario.name == "iv-hover"
        assert 0.0 <= plant.core.simulator.scenario_time < 0.5
        assert plant.values["SIM_SCENARIO"] == index
    finally:
        await plant.close()


async def lockstep_flight(seconds: float, fidelity: str = "ideal") -> list[tuple[int, float, float, float]]:
    client = await Client.open()
    plant = await start_plant(client, fidelity=fidelity)
    try:
        setpoint_of = attitude_hover([0.3, -0.2, 0.8])
        trace: list[tuple[int, float, float, float]] = []
        await take_off(client, setpoint_of, climb_until=0.5)
        await client.fly(lambda s: setpoint_of(client, s), until=lambda s: s.t >= seconds,
                         on_state=lambda s: trace.append((round(s.t * 1e6), *s.position.tolist())))
        return trace
    finally:
        await plant.close()
        await client.close()


@pytest.mark.parametrize(("fidelity", "state_period"), [("ideal", PERIOD), ("px4", 0.008)])
async def test_lockstep_runs_are_deterministic(fidelity: str, state_period: float) -> None:
    first, second = await lockstep_flight(1.5, fidelity), await lockstep_flight(1.5, fidelity)
    assert len(first) >= round(1.0 / state_period) - 2   # every state after the 0.5 s take-off
    assert first == second  # bit for bit: the setpoints are the clock (and the estimator's seed)


async def test_message_intervals_are_per_link_and_in_simulation_time(client: Client) -> None:
    plant = await start_plant(client)
    try:
        idle = lambda s: client.attitude_target((1.0, 0.0, 0.0, 0.0), 0.0)  # noqa: E731
        await client.fly(idle, until=lambda s: s.t >= 0.1)
        assert await client.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 1e4) == mavlink.MAV_RESULT_ACCEPTED
        assert await client.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, -1) == mavlink.MAV_RESULT_ACCEPTED
        start = client.last_odometry.t
        client.heard.clear()
        await client.fly(idle, until=lambda s: s.t >= start + 2.0)
        kinds = [rx.msg.get_type() for rx in client.heard]
        assert abs(kinds.count("ATTITUDE") - 200) <= 2  # 100 Hz of simulation time
        assert kinds.count("LOCAL_POSITION_NED") == 0
        assert abs(kinds.count("HEARTBEAT") - 2) <= 1
    finally:
        await plant.close()


async def test_set_mode_command_int_timesync_and_parameter_reads(client: Client) -> None:
    plant = await start_plant(client)
    try:
        client.link.send(client.mav.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24)))
        heartbeat = await client.wait_for(lambda rx: rx.msg.get_type() == "HEARTBEAT" and rx.msg.custom_mode >> 16 == 4 | (3 << 8))
        assert heartbeat.msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        client.link.send(client.mav.command_int_encode(1, 1, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0,
                                                       148, 0, 0, 0, 0, 0, 0))
        ack = await client.wait_for(lambda rx: rx.msg.get_type() == "COMMAND_ACK")
        assert ack.msg.result == mavlink.MAV_RESULT_ACCEPTED and ack.msg.target_component == 191
        client.link.send(client.mav.timesync_encode(0, 123456))
        sync = await client.wait_for(lambda rx: rx.msg.get_type() == "TIMESYNC")
        assert sync.msg.ts1 == 123456 and sync.msg.tc1 > 0
        client.link.send(client.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
        value = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        assert value.msg.param_value == 1.0 and value.msg.param_type == mavlink.MAV_PARAM_TYPE_REAL32
        client.link.send(client.mav.param_request_read_encode(1, 1, b"", 0))
        first = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_VALUE")
        assert first.msg.param_index == 0
        client.link.send(client.mav.param_request_read_encode(1, 1, b"NO_SUCH", -1))
        error = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_ERROR")
        assert error.msg.error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST
        assert await client.command_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        client.link.send(client.mav.param_set_encode(1, 1, b"VEH_MASS", 0.8, mavlink.MAV_PARAM_TYPE_REAL32))
        refused = await client.wait_for(lambda rx: rx.msg.get_type() == "PARAM_ERROR")
        assert refused.msg.error == mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED
        assert plant.core.simulator.params.mass == 0.65  # not rebuilt under an armed vehicle
    finally:
        await plant.close()


@pytest.mark.realtime
async def test_stale_answers_alone_let_the_lockstep_clock_fall_back_to_real_time(client: Client) -> None:
    plant = await start_plant(client)
    try:
        idle = lambda s: client.attitude_target((1.0, 0.0, 0.0, 0.0), 0.0)  # noqa: E731
        state = await client.fly(idle, until=lambda s: s.t >= 0.2)
        stale = client.mav.set_attitude_target_encode(round((state.t - 0.1) * 1e3), 1, 1, 7,
                                                      [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0)

        async def keep_answering_stale() -> None:  # like a client whose latest answer was lost
            while True:
                client.link.send(stale)
                await asyncio.sleep(0.02)

        sender = asyncio.create_task(keep_answering_stale())
        try:
            # The clock falls back to real time instead of stalling on answers that never tick.
            await client.wait_for(lambda rx: rx.msg.get_type() == "ODOMETRY"
                                          and rx.msg.time_usec * 1e-6 > state.t + 0.1, timeout=5.0)
        finally:
            sender.cancel()
        assert plant.stats.stale_setpoints >= 5
    finally:
        await plant.close()


@pytest.mark.realtime
def test_the_real_time_clock_sleeps_to_the_nearest_whole_millisecond_epoll_can_give() -> None:
    # epoll rounds a timeout up to whole ms: asking for the nearest ms (minus a margin that
    # cannot round up again) wakes within ±0.5 ms of the tick instead of 0–1 ms late.
    assert _epoll_sleep(0.0032) == pytest.approx(0.00295)
    assert _epoll_sleep(0.0037) == pytest.approx(0.00395)
    assert _epoll_sleep(0.004) == pytest.approx(0.00395)
    assert _epoll_sleep(0.0004) == 0.0 and _epoll_sleep(-0.01) == 0.0
