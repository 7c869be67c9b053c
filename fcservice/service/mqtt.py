"""MQTT telemetry with aiomqtt: never in the control path.

The control loop hands each tick to `Telemetry.tick`, which only keeps a reference to the
latest values and adds the squared tracking errors to running sums (a few float operations).
The ``mqtt`` task wakes at ``FC_TEL_HZ``, turns the latest values into JSON and publishes them,
QoS 0. A stream whose new value arrives while the broker is away (or while the previous
publish is still pending) is counted as dropped, per topic. The connection is retried with
jittered exponential back-off, for ever; the control loop never waits for any of it.

Topics under ``fcs/<vehicle>/``: ``status`` (retained; the last will sets it to ``offline``),
``state``, ``setpoint``, ``tracking`` (errors and running RMSE over scenario time),
``controller`` (law, preset, adaptive-weight norms, loop timing), ``params`` (retained).
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

import aiomqtt
import numpy as np

from plant.frames import quat_to_euler, wrap_angle

STREAMS = ("state", "setpoint", "tracking", "controller")
BACKOFF_MIN_S = 0.2
BACKOFF_MAX_S = 5.0
_PUBLISH_TIMEOUT_S = 1.0


class BrokerUrlError(ValueError):
    """An MQTT broker URL that cannot be used."""


@dataclass(frozen=True)
class BrokerAddress:
    host: str
    port: int


def parse_broker_url(url: str) -> BrokerAddress:
    """``mqtt://HOST[:PORT]`` or ``HOST[:PORT]`` (port 1883 by default)."""
    parts = urlsplit(url if "://" in url else f"mqtt://{url}")
    if parts.scheme not in ("mqtt", "tcp"):
        raise BrokerUrlError(f"MQTT broker {url!r}: scheme must be mqtt://, got {parts.scheme!r}")
    try:
        port = parts.port or 1883
    except ValueError:
        raise BrokerUrlError(f"MQTT broker {url!r}: the port is not a number 0..65535") from None
    if not parts.hostname:
        raise BrokerUrlError(f"MQTT broker {url!r}: no host; expected mqtt://HOST[:PORT]")
    return BrokerAddress(parts.hostname, port)


def backoff_delay(attempt: int, rng: np.random.Generator) -> float:
    """Seconds to wait before reconnect `attempt` (0, 1, …): doubling, capped, ±50 % jitter."""
    base = min(BACKOFF_MAX_S, BACKOFF_MIN_S * 2.0**attempt)
    return float(base * rng.uniform(0.5, 1.5))


def _floats(values: Any) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float).ravel()]


class Telemetry:
    """The MQTT side of the service: latest-value slots, running sums and the publisher task."""

    def __init__(self, url: str, vehicle: str, rate_hz: float = 10.0,
                 rng: np.random.Generator | None = None) -> None:
        self.address = parse_broker_url(url)
        self.prefix = f"fcs/{vehicle}"
        self.rate_hz = rate_hz
        self.rng = rng if rng is not None else np.random.default_rng()
        self.connected = False
        self.connects = 0
        self.published: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self._latest: tuple[Any, ...] | None = None
        self._fresh = False
        self._status: dict[str, Any] = {"state": "online", "event": "starting"}
        self._status_dirty = True
        self._params: dict[str, Any] | None = None
        self._params_dirty = False
        self._sq_sum = np.zeros(6)
        self._sq_count = 0
        self._client: aiomqtt.Client | None = None

    # ----------------------------------------------------- called from the service (cheap)

    def tick(self, service: Any, state: Any, reference: Any, command: Any) -> None:
        """Keep the latest tick (no copying, no JSON); count a drop when offline."""
        if self._fresh or not self.connected:
            for topic in STREAMS:
                self.dropped[topic] += 1
        self._latest = (service.status.state_time, service.scenario_time, service.phase, state,
                        reference, command, service.timing, service.store)
        self._fresh = True
        if command is not None and reference is not None and service.scenario_time is not None \
                and not reference.is_attitude_only:
            error = np.empty(6)
            error[:3] = reference.position - state.position
            error[3:] = wrap_angle(command.attitude_reference - quat_to_euler(state.quaternion))
            self._sq_sum += error * error
            self._sq_count += 1

    def status(self, event: str) -> None:
        self._status = {"state": "online", "event": event, "wall_time": time.time()}
        self._status_dirty = True

    def params(self, values: dict[str, Any]) -> None:
        self._params = values
        self._params_dirty = True

    def counters(self) -> dict[str, Any]:
        return {"connects": self.connects, "published": dict(self.published), "dropped": dict(self.dropped)}

    # ----------------------------------------------------- the task

    async def run(self) -> None:
        """Connect, publish, reconnect with back-off; ends only when cancelled."""
        attempt = 0
        while True:
            try:
                async with aiomqtt.Client(
                    self.address.host, self.address.port, timeout=2.0, keepalive=5,
                    will=aiomqtt.Will(f"{self.prefix}/status", "offline", qos=1, retain=True),
                ) as client:
                    self._client = client
                    self.connected = True
                    self.connects += 1
                    attempt = 0
                    self._status_dirty = self._params_dirty = True
                    await self._publish_loop(client)
            except (aiomqtt.MqttError, OSError, TimeoutError):
                pass
            finally:
                self.connected = False
                self._client = None
            await asyncio.sleep(backoff_delay(attempt, self.rng))
            attempt += 1

    async def close(self) -> None:
        """Say "offline" (retained) on the way out, as the last will would."""
        client = self._client
        if client is not None and self.connected:
            try:
                await client.publish(f"{self.prefix}/status", "offline", qos=1, retain=True,
                                     timeout=_PUBLISH_TIMEOUT_S)
            except (aiomqtt.MqttError, OSError, TimeoutError):
                pass

    async def _publish(self, client: aiomqtt.Client, topic: str, payload: Any, retain: bool = False,
                       qos: int = 0) -> None:
        async with asyncio.timeout(_PUBLISH_TIMEOUT_S):
            await client.publish(f"{self.prefix}/{topic}", json.dumps(payload), qos=qos, retain=retain,
                                 timeout=_PUBLISH_TIMEOUT_S)
        self.published[topic] += 1

    async def _publish_loop(self, client: aiomqtt.Client) -> None:
        while True:
            if self._status_dirty:
                self._status_dirty = False
                await self._publish(client, "status", self._status, retain=True, qos=1)
            if self._params_dirty and self._params is not None:
                self._params_dirty = False
                await self._publish(client, "params", self._params, retain=True, qos=1)
            if self._fresh and self._latest is not None:
                self._fresh = False
                for topic, payload in self._payloads(self._latest).items():
                    await self._publish(client, topic, payload)
            await asyncio.sleep(1.0 / self.rate_hz)

    def _payloads(self, latest: tuple[Any, ...]) -> dict[str, Any]:
        t, t_scenario, phase, state, reference, command, timing, store = latest
        euler = quat_to_euler(state.quaternion)
        payloads: dict[str, Any] = {
            "state": {"t": t, "position": _floats(state.position), "velocity": _floats(state.velocity),
                      "euler": _floats(euler), "body_rates": _floats(state.body_rates)},
            "controller": {"t": t, "phase": type(phase).__name__, "law": None,
                           "preset": int(store["FC_PRESET"]), "timing": timing.summary()},
        }
        if command is not None:
            diag = command.diagnostics
            payloads["setpoint"] = {
                "t": t, "thrust_n": float(command.thrust), "u": _floats(command.u),
                "attitude": None if command.attitude is None else _floats(command.attitude),
                "torque_nm": None if command.torque is None else _floats(command.torque),
            }
            payloads["controller"].update(law=diag.law, adaptive_norm=_floats(diag.adaptive_norm),
                                          switch_offset=_floats(diag.switch_offset))
        if reference is not None and command is not None and not reference.is_attitude_only:
            error = np.concatenate((reference.position - state.position,
                                    wrap_angle(command.attitude_reference - euler)))
            rmse = np.sqrt(self._sq_sum / self._sq_count) if self._sq_count else np.full(6, np.nan)
            payloads["tracking"] = {
                "t": t, "scenario_time": t_scenario, "reference": _floats(reference.position),
                "error": _floats(error), "rmse": _floats(rmse),
                "rmse_position": float(np.sum(rmse[:3])) if self._sq_count else None,
                "rmse_rotation": float(np.sum(rmse[3:])) if self._sq_count else None,
            }
        return payloads
