"""MQTT telemetry against a real broker (mosquitto, started and killed by the test)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import shutil
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import aiomqtt
import pytest

from fcservice.flightlog import read_flight_log
from plant.link import free_local_port, read_tlog

from .conftest import TRUE_STATE, assert_steady_ticks, run_folder_of, run_summary, start_service
from .test_mqtt_schema import validate

pytestmark = pytest.mark.e2e
MOSQUITTO = "/usr/sbin/mosquitto"


def _start_broker(port: int, log: Path) -> subprocess.Popen:
    if Path(MOSQUITTO).exists():
        command = [MOSQUITTO, "-p", str(port)]
    elif shutil.which("amqtt"):
        config = log.with_suffix(".yaml")
        config.write_text(f"listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:{port}\n")
        command = ["amqtt", "-c", str(config)]
    else:
        pytest.skip("neither mosquitto nor amqtt is installed")
    return subprocess.Popen(command, stdout=log.open("ab"), stderr=subprocess.STDOUT)


async def _subscribe(port: int, heard: dict[str, list], stop: asyncio.Event) -> None:
    """A subscriber that reconnects, as a dashboard would."""
    while not stop.is_set():
        try:
            async with aiomqtt.Client("127.0.0.1", port, timeout=2) as client:
                await client.subscribe("fcs/1/#")
                async for message in client.messages:
                    heard[str(message.topic)].append(message.payload)
        except aiomqtt.MqttError:
            await asyncio.sleep(0.2)


async def _until(condition, timeout: float) -> None:
    async with asyncio.timeout(timeout):
        while not condition():
            await asyncio.sleep(0.05)


async def test_telemetry_reaches_a_subscriber_and_survives_the_broker_dying(plant_factory, tmp_path):
    port = free_local_port("tcp")
    broker = _start_broker(port, tmp_path / "broker.log")
    # on the exact state: the RMSE bound at the end says the flight was normal tracking, which
    # the PX4-like estimate's decimetres of drift would decide instead
    plant = plant_factory("iv-hover", TRUE_STATE)
    out = tmp_path / "runs"
    service = start_service(plant, out, "--scenario", "iv-hover", "--law", "pid", "--duration", "8",
                            "--mqtt", f"mqtt://127.0.0.1:{port}", "--quiet")
    heard: dict[str, list] = defaultdict(list)
    stop = asyncio.Event()
    subscriber = asyncio.create_task(_subscribe(port, heard, stop))
    streams = [f"fcs/1/{t}" for t in ("status", "state", "setpoint", "tracking", "params")]
    try:
        # GIVEN a flight publishing every stream
        await _until(lambda: all(heard[t] for t in streams)
                     and json.loads(heard["fcs/1/tracking"][-1])["rmse_position"] is not None, 180.0)
        tracking = json.loads(heard["fcs/1/tracking"][-1])
        assert len(tracking["error"]) == 6 and tracking["scenario_time"] >= 0
        assert "FC_CTRL" in json.loads(heard["fcs/1/params"][-1])
        # WHEN the broker dies mid-flight and comes back on the same port
        broker.send_signal(signal.SIGKILL)
        broker.wait(10)
        killed = time.time()
        await asyncio.sleep(1.0)
        state_count = len(heard["fcs/1/state"])
        broker = _start_broker(port, tmp_path / "broker.log")
        restarted = time.time()
        # THEN the service reconnects and publishes again
        await _until(lambda: len(heard["fcs/1/state"]) > state_count, 60.0)
        code = await asyncio.to_thread(service.wait, 240)
        output = service.stdout.read()
        # AND says "offline" (retained) when it leaves
        await _until(lambda: heard["fcs/1/status"]
                     and json.loads(heard["fcs/1/status"][-1])["state"] == "offline", 10.0)
    finally:
        stop.set()
        subscriber.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await subscriber
        if service.poll() is None:
            service.kill()
        broker.send_signal(signal.SIGKILL)
        broker.wait(10)
    # AND every message heard obeys its topic's schema
    for topic, payloads in heard.items():
        for payload in payloads:
            validate(topic.rsplit("/", 1)[-1], json.loads(payload))
    # AND the flight and its loop were unaffected
    assert code == 0, output
    summary = run_summary(run_folder_of(out))
    assert summary["result"] == "landed"
    # the loop went on stepping while the broker was gone (publishing never blocks it) ...
    ticks_without_broker = [stamp for stamp, msg in read_tlog(run_folder_of(out) / "flight.tlog")
                            if msg.get_type() == "DEBUG_FLOAT_ARRAY" and killed < stamp < restarted]
    assert ticks_without_broker
    # ... and every state of scenario time got its control step (lockstep: simulation time)
    log = read_flight_log(run_folder_of(out) / "flight.tlog")
    assert_steady_ticks(log.t)
    assert log.t[-1] == pytest.approx(8.0, abs=0.25)
    assert summary["telemetry"]["connects"] >= 2
    assert sum(summary["telemetry"]["dropped"].values()) > 0
    metrics = json.loads((run_folder_of(out) / "metrics.json").read_text())
    assert metrics["rmse_position"] < 0.25


def test_bad_broker_url_is_one_line_exit_2():
    done = subprocess.run([sys.executable, "-m", "fcservice", "run", "--mqtt", "http://x:1"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "MQTT broker" in done.stderr
