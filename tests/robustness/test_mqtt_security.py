"""MQTT credentials and TLS against a real mosquitto (``allow_anonymous false``, a password file).

The telemetry client (`fcservice.service.mqtt.Telemetry`) runs in this process against the
broker; a flight with a wrong password runs as processes (``fcplant`` and ``fcservice run
--hold``), watched on the plant's ground-station link.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal

import aiomqtt
import pytest

from support.broker import USER, Broker, make_tls
from fcservice.service.mqtt import BrokerSecurity, Telemetry, broker_config
from plant.link import MavlinkLink, free_local_port
from support.processes import flying, start_fcplant, start_service, steady

NO_ENV: dict[str, str] = {}  # the tests' own environment must not lend a password


@pytest.fixture
def broker(tmp_path):
    broker = Broker(free_local_port("tcp"), tmp_path / "broker", password="right horse battery")
    broker.start()
    yield broker
    broker.kill()


@pytest.fixture
def tls_broker(tmp_path):
    broker = Broker(free_local_port("tcp"), tmp_path / "broker", password="staple", tls=make_tls(tmp_path))
    broker.start()
    yield broker
    broker.kill()


async def _first_status(broker: Broker, security: BrokerSecurity, timeout: float = 10.0) -> dict:
    """What a subscriber with the broker's credentials (and CA) hears on fcs/1/status first."""
    config = broker_config(broker.url, BrokerSecurity(USER, broker.password_file, broker.tls and broker.tls.ca),
                           environ=NO_ENV)
    async with aiomqtt.Client("127.0.0.1", broker.port, username=config.user, password=config.password,
                              tls_context=config.tls, timeout=5) as client:
        await client.subscribe("fcs/1/status")
        async with asyncio.timeout(timeout):
            async for message in client.messages:
                return json.loads(message.payload)
    raise AssertionError("no status")


@contextlib.asynccontextmanager
async def _telemetry(broker: Broker, security: BrokerSecurity):
    """A Telemetry publishing to `broker`, its events collected."""
    events: list[str] = []
    telemetry = Telemetry(broker_config(broker.url, security, environ=NO_ENV), "1", rate_hz=20.0,
                          on_event=lambda text: (events.append(text), telemetry.status(text)))
    task = asyncio.create_task(telemetry.run())
    try:
        yield telemetry, events
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def _until(condition, timeout: float) -> None:
    async with asyncio.timeout(timeout):
        while not condition():
            await asyncio.sleep(0.05)


async def test_right_credentials_publish_wrong_ones_are_refused_and_said_once(broker: Broker, tmp_path) -> None:
    # GIVEN the right user and password (from a file): the status arrives, retained
    async with _telemetry(broker, BrokerSecurity(USER, broker.password_file)) as (telemetry, events):
        await _until(lambda: telemetry.published["status"] >= 1, 10.0)
        assert events == [f"MQTT connected to mqtt://127.0.0.1:{broker.port}"]
    status = await _first_status(broker, BrokerSecurity(USER, broker.password_file))
    assert status["state"] == "online" and status["event"].startswith("MQTT connected")
    # WHEN the password is wrong THEN the broker refuses, it is said once however often retried
    wrong = tmp_path / "wrong"
    wrong.write_text("wrong horse\n")
    async with _telemetry(broker, BrokerSecurity(USER, wrong)) as (telemetry, events):
        # back-off 0.2, 0.4, 0.8 s …: several attempts, each refused by mosquitto (CONNACK code 5)
        await _until(lambda: broker.log().count("disconnected, not authorised") >= 3, 15.0)
        assert telemetry.connects == 0 and not telemetry.connected
        assert events == [f"MQTT broker mqtt://127.0.0.1:{broker.port} refused the connection: not authorised; "
                          "retrying"], events
    # AND anonymous clients are refused
    with pytest.raises(aiomqtt.MqttCodeError, match="Not authori"):
        async with aiomqtt.Client("127.0.0.1", broker.port, timeout=5):
            pass


async def test_tls_with_the_ca_works_and_without_trusting_it_is_refused(tls_broker: Broker) -> None:
    address = f"mqtts://127.0.0.1:{tls_broker.port}"
    # GIVEN the CA that signed the broker's certificate
    async with _telemetry(tls_broker, BrokerSecurity(USER, tls_broker.password_file, tls_broker.tls.ca)) \
            as (telemetry, events):
        await _until(lambda: telemetry.published["status"] >= 1, 10.0)
        assert events == [f"MQTT connected to {address}"]
    assert (await _first_status(tls_broker, BrokerSecurity()))["state"] == "online"
    # WHEN the client trusts only the system's CAs THEN the handshake fails and it says why
    async with _telemetry(tls_broker, BrokerSecurity(USER, tls_broker.password_file)) as (telemetry, events):
        await _until(lambda: events, 10.0)
        await asyncio.sleep(1.0)
        assert telemetry.connects == 0
        (event,) = events
        assert event.startswith(f"MQTT broker {address} TLS handshake failed:") and "certificate verify failed" \
            in event and event.endswith("; retrying"), event
    # AND a plain-MQTT client is not let in on the TLS port
    with pytest.raises(aiomqtt.MqttError):
        async with aiomqtt.Client("127.0.0.1", tls_broker.port, username=USER, password=tls_broker.password,
                                  timeout=3):
            pass


async def test_a_broker_asking_for_client_certificates_lets_in_only_their_holders(tmp_path) -> None:
    tls = make_tls(tmp_path)
    broker = Broker(free_local_port("tcp"), tmp_path / "broker", password="cert", tls=tls, client_certificates=True)
    broker.start()
    try:
        with_cert = BrokerSecurity(USER, broker.password_file, tls.ca, tls.client_cert, tls.client_key)
        async with _telemetry(broker, with_cert) as (telemetry, events):
            await _until(lambda: telemetry.published["status"] >= 1, 10.0)
            assert events == [f"MQTT connected to {broker.url}"]
        async with _telemetry(broker, BrokerSecurity(USER, broker.password_file, tls.ca)) as (telemetry, events):
            await _until(lambda: events, 10.0)
            await asyncio.sleep(1.0)
            assert telemetry.connects == 0 and len(events) == 1 and events[0].endswith("; retrying"), events
            assert events[0].startswith(f"MQTT broker {broker.url} no answer after the TLS handshake"), events
            assert "--mqtt-cert" in events[0]
    finally:
        broker.kill()
    print("no client certificate:", events[0])


@pytest.mark.realtime
async def test_a_refused_broker_leaves_the_flight_alone(broker: Broker, tmp_path) -> None:
    wrong = tmp_path / "wrong"
    wrong.write_text("not the password")
    service_port, bind_port = free_local_port(), free_local_port()
    async with await MavlinkLink.open("udpin:127.0.0.1:0", system=255, component=190) as gcs:
        service = start_service(service_port, tmp_path / "runs", "--mqtt", broker.url, "--mqtt-user", USER,
                                "--mqtt-password-file", str(wrong))
        plant = start_fcplant(service_port, bind_port, gcs.local_address[1])
        try:
            await flying(gcs, timeout=90.0)
            await steady(gcs, timeout=30.0)  # a hover, while the broker keeps refusing
            assert service.poll() is None
            service.send_signal(signal.SIGTERM)
            _, err = service.communicate(timeout=60)
        finally:
            for process in (service, plant):
                if process.poll() is None:
                    process.kill()
                    process.communicate()
    assert service.returncode == 0 and "Traceback" not in err, err
    (run,) = [json.loads(path.read_text()) for path in (tmp_path / "runs").glob("*/run.json")]
    refused = [e["event"] for e in run["events"] if e["event"].startswith("MQTT")]
    assert refused == [f"MQTT broker {broker.url} refused the connection: not authorised; retrying"], refused
    assert run["telemetry"]["connects"] == 0 and sum(run["telemetry"]["dropped"].values()) > 0
    assert run["result"] in ("landed", "stopped")
    print("refused broker: loop timing", run["timing"])
