"""The MQTT broker killed (SIGKILL) under a flying ``fcservice run --hold``, and restarted.

The broker is the secured one (password file, TLS): the service connects with
``--mqtt-user``, ``--mqtt-password-file`` and ``--mqtt-ca``. The vehicle is watched as a ground
station would, on the plant's GCS link; the telemetry by a subscriber that reconnects, as a
dashboard would. (tests/fcservice/service/test_e2e_mqtt.py kills a plain broker under a
lockstep scenario flight and checks every scenario tick was flown; this test is the real-time
hold, the events the service writes, and the retained status.)
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import time
from collections import defaultdict

import aiomqtt
import pytest
from pymavlink.dialects.v20 import common as mavlink

from support.broker import USER, Broker, make_tls
from fcservice.service.mqtt import BrokerSecurity, broker_config
from plant.link import MavlinkLink, free_local_port, read_tlog
from support.processes import flying, start_fcplant, start_service, steady

OUTAGE_S = 5.0  # the broker stays dead this long: longer than the 5 s keepalive would need
WINDOW_S = 3.0  # of holding with the broker up, before it is killed


async def _subscribe(broker: Broker, heard: dict[str, list]) -> None:
    """Every fcs/1/# message as (wall time, payload); reconnects while the broker is away."""
    config = broker_config(broker.url, BrokerSecurity(USER, broker.password_file, broker.tls.ca), environ={})
    while True:
        try:
            async with aiomqtt.Client("127.0.0.1", broker.port, username=config.user, password=config.password,
                                      tls_context=config.tls, timeout=2) as client:
                await client.subscribe("fcs/1/#")
                async for message in client.messages:
                    heard[str(message.topic)].append((time.time(), message.payload))
        except aiomqtt.MqttError:
            await asyncio.sleep(0.2)


async def _airborne_for(gcs: MavlinkLink, seconds: float) -> list[float]:
    """Altitudes [m] of the vehicle's GCS ODOMETRY over `seconds`, asserting it stays armed in OFFBOARD."""
    altitudes: list[float] = []
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(seconds):
            async for rx in gcs.messages():
                msg = rx.msg
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    assert msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and (msg.custom_mode >> 16) & 0xFF == 6
                elif msg.get_type() == "ODOMETRY":
                    altitudes.append(-msg.z)
    return altitudes


async def _until(condition, timeout: float) -> None:
    async with asyncio.timeout(timeout):
        while not condition():
            await asyncio.sleep(0.05)


@pytest.mark.realtime
async def test_a_killed_broker_is_reported_the_flight_goes_on_and_telemetry_resumes(tmp_path) -> None:
    broker = Broker(free_local_port("tcp"), tmp_path / "broker", password="hold fast", tls=make_tls(tmp_path))
    broker.start()
    service_port, bind_port = free_local_port(), free_local_port()
    heard: dict[str, list] = defaultdict(list)
    subscriber = asyncio.create_task(_subscribe(broker, heard))
    async with await MavlinkLink.open("udpin:127.0.0.1:0", system=255, component=190) as gcs:
        service = start_service(service_port, tmp_path / "runs", "--mqtt", broker.url, "--mqtt-user", USER,
                                "--mqtt-password-file", str(broker.password_file), "--mqtt-ca", str(broker.tls.ca))
        plant = start_fcplant(service_port, bind_port, gcs.local_address[1])
        try:
            # GIVEN a hover with its telemetry reaching the subscriber over TLS, with credentials
            await flying(gcs, timeout=90.0)
            await _until(lambda: any(json.loads(p)["event"].startswith("holding") for _, p in heard["fcs/1/status"]),
                         60.0)
            await _airborne_for(gcs, WINDOW_S)
            # WHEN the broker is killed
            broker.kill()
            killed_at = time.time()
            # THEN the vehicle flies on, armed in OFFBOARD, holding its altitude
            altitudes = await _airborne_for(gcs, OUTAGE_S)
            assert len(altitudes) > 20 and min(altitudes) > 0.5, altitudes
            # AND once the broker is back the service reconnects, and the retained status says online
            restarted_at = time.time()
            broker.start()
            await _until(lambda: any(at > restarted_at for at, _ in heard["fcs/1/state"]), 30.0)
            await _until(lambda: any(at > restarted_at and json.loads(p)["event"].endswith("again")
                                     for at, p in heard["fcs/1/status"]), 10.0)
            await steady(gcs, timeout=30.0)
            assert service.poll() is None
            service.send_signal(signal.SIGTERM)
            _, err = service.communicate(timeout=60)
        finally:
            subscriber.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await subscriber
            for process in (service, plant):
                if process.poll() is None:
                    process.kill()
                    process.communicate()
            broker.kill()
    assert service.returncode == 0 and "Traceback" not in err, err
    (folder,) = (tmp_path / "runs").iterdir()
    run = json.loads((folder / "run.json").read_text())
    mqtt = [(e["wall_time"], e["event"]) for e in run["events"] if e["event"].startswith("MQTT")]
    assert [text for _, text in mqtt] == [
        f"MQTT connected to {broker.url}",
        f"MQTT broker {broker.url} lost; telemetry dropped until it is back",
        *[text for _, text in mqtt[2:-1]],  # attempts while it is dead: "unreachable: … refused; retrying", once
        f"MQTT connected to {broker.url} again",
    ], mqtt
    assert all("unreachable" in text for _, text in mqtt[2:-1]) and len(mqtt) <= 4, mqtt
    lost_at, back_at = mqtt[1][0], mqtt[-1][0]
    # detected while the broker was dead, not only once it came back
    assert killed_at < lost_at < restarted_at < back_at
    assert run["telemetry"]["connects"] == 2 and sum(run["telemetry"]["dropped"].values()) > 0
    # the control loop ticked on while the broker was gone (publishing never waits for it)
    ticks = [stamp for stamp, msg in read_tlog(folder / "flight.tlog") if msg.get_type() == "DEBUG_FLOAT_ARRAY"]
    before = sum(1 for stamp in ticks if killed_at - WINDOW_S < stamp < killed_at) / WINDOW_S
    during = sum(1 for stamp in ticks if killed_at < stamp < restarted_at) / (restarted_at - killed_at)
    assert during > 0
    print(f"broker killed: said after {lost_at - killed_at:.3f} s; reconnected {back_at - restarted_at:.2f} s after "
          f"the restart; ticks per second {before:.0f} in the {WINDOW_S:g} s before, {during:.0f} during the "
          f"{restarted_at - killed_at:.1f} s outage; late ticks {run['timing']['late_ticks']} of "
          f"{run['timing']['ticks']}, "
          f"jitter rms {run['timing']['jitter_rms_ms']:.2f} ms")
