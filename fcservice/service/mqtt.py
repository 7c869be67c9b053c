"""MQTT telemetry with aiomqtt: never in the control path.

The control loop hands each tick to `Telemetry.tick`, which only keeps a reference to the
latest values and adds the squared tracking errors to running sums (a few float operations).
The ``mqtt`` task wakes at ``FC_TEL_HZ``, turns the latest values into JSON and publishes them,
QoS 0. A stream whose new value arrives while the broker is away (or while the previous
publish is still pending) is counted as dropped, per topic. The connection is retried with
jittered exponential back-off, for ever; the control loop never waits for any of it.

Topics under ``fcs/<vehicle>/``: ``status`` (retained; the last will sets it to
``{"state": "offline", ...}``), ``state``, ``setpoint``, ``tracking`` (errors and running RMSE
over scenario time), ``controller`` (law, preset, adaptive-weight norms, loop timing),
``params`` (retained). Each topic's payload is a JSON object described by a JSON Schema in
``fcservice/service/schemas/<topic>.schema.json`` (`topic_schema`): every field, its unit and
frame (world NWU, body FLU, SI), enums as names; the tests validate every message published.

Security: ``mqtts://`` connects over TLS (port 8883 by default), verifying the broker's
certificate against ``--mqtt-ca`` (or the system's trust store) and its host name; a client
certificate is optional. A user name comes with ``--mqtt-user``, its password from
``--mqtt-password-file`` or else the ``FCS_MQTT_PASSWORD`` environment variable — never from
the command line or the URL, where ``ps`` would show it. A refused connection (bad
credentials, an untrusted certificate) is an event, said once per reason, and retried with
the same back-off: the broker may be fixed while the vehicle flies.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import ssl
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiomqtt
import numpy as np
from aiomqtt.exceptions import MqttConnectError  # a refused CONNECT (not exported at the top)

from fcservice.control.laws import PRESETS
from fcservice.flightlog import TickSample
from plant.frames import quat_to_euler, wrap_angle

STREAMS = ("state", "setpoint", "tracking", "controller")
TOPICS = ("status", *STREAMS, "params")
#: The retained status the broker publishes for us when the connection is lost (the last will).
LAST_WILL = {"state": "offline", "event": "connection to the service lost"}
BACKOFF_MIN_S = 0.2
BACKOFF_MAX_S = 5.0
_PUBLISH_TIMEOUT_S = 1.0
DEFAULT_PORTS = {"mqtt": 1883, "tcp": 1883, "mqtts": 8883}
PASSWORD_ENV = "FCS_MQTT_PASSWORD"


class BrokerConfigError(ValueError):
    """MQTT connection settings that cannot be used (the message names what and why)."""


class BrokerUrlError(BrokerConfigError):
    """An MQTT broker URL that cannot be used."""


@dataclass(frozen=True)
class BrokerAddress:
    host: str
    port: int
    tls: bool = False

    def __str__(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"


def parse_broker_url(url: str) -> BrokerAddress:
    """``mqtt://HOST[:PORT]`` (1883), ``mqtts://HOST[:PORT]`` (TLS, 8883) or ``HOST[:PORT]``."""
    parts = urlsplit(url if "://" in url else f"mqtt://{url}")
    if parts.scheme not in DEFAULT_PORTS:
        raise BrokerUrlError(f"MQTT broker {url!r}: scheme must be mqtt:// or mqtts://, got {parts.scheme!r}")
    if "@" in parts.netloc:
        raise BrokerUrlError(
            f"MQTT broker {url!r}: no user or password in the URL (ps shows it); use "
            f"--mqtt-user and --mqtt-password-file or {PASSWORD_ENV}"
        )
    try:
        port = parts.port or DEFAULT_PORTS[parts.scheme]
    except ValueError:
        raise BrokerUrlError(f"MQTT broker {url!r}: the port is not a number 0..65535") from None
    if not parts.hostname:
        raise BrokerUrlError(f"MQTT broker {url!r}: no host; expected mqtt://HOST[:PORT] or mqtts://HOST[:PORT]")
    return BrokerAddress(parts.hostname, port, tls=parts.scheme == "mqtts")


@dataclass(frozen=True)
class BrokerSecurity:
    """Where the credentials and certificates come from (paths only: no secret in here)."""

    user: str | None = None
    password_file: Path | None = None
    ca_file: Path | None = None  # PEM CA bundle to trust instead of the system's
    cert_file: Path | None = None  # client certificate (PEM; may hold the key too)
    key_file: Path | None = None


@dataclass(frozen=True)
class BrokerConfig:
    """Everything needed to connect: the address, the credentials read, the TLS context."""

    address: BrokerAddress
    user: str | None = None
    password: str | None = field(default=None, repr=False)
    tls: ssl.SSLContext | None = field(default=None, repr=False, compare=False)


def read_password_file(path: Path) -> str:
    """The password in `path`: its first line, without the line end."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise BrokerConfigError(f"MQTT password file {path}: cannot read it ({why})") from None
    password = text.splitlines()[0] if text else ""
    if not password:
        raise BrokerConfigError(f"MQTT password file {path}: it is empty")
    return password


def tls_context(address: BrokerAddress, security: BrokerSecurity) -> ssl.SSLContext | None:
    """A verifying client context for ``mqtts://`` (None for plain MQTT, which takes no TLS options)."""
    options = {"--mqtt-ca": security.ca_file, "--mqtt-cert": security.cert_file, "--mqtt-key": security.key_file}
    if not address.tls:
        given = [name for name, value in options.items() if value is not None]
        if given:
            raise BrokerConfigError(f"{', '.join(given)}: TLS options need an mqtts:// broker URL, got {address}")
        return None
    if security.key_file is not None and security.cert_file is None:
        raise BrokerConfigError("--mqtt-key needs --mqtt-cert (the client certificate it belongs to)")
    for name, value in options.items():
        if value is not None and not Path(value).is_file():
            raise BrokerConfigError(f"{name} {value}: no such file")
    try:
        context = ssl.create_default_context(cafile=None if security.ca_file is None else str(security.ca_file))
    except (ssl.SSLError, OSError) as exc:
        raise BrokerConfigError(f"--mqtt-ca {security.ca_file}: not PEM CA certificates ({_ssl_reason(exc)})") from None
    if security.cert_file is not None:
        try:
            context.load_cert_chain(
                str(security.cert_file), None if security.key_file is None else str(security.key_file)
            )
        except (ssl.SSLError, OSError) as exc:
            raise BrokerConfigError(
                f"--mqtt-cert {security.cert_file}: not a PEM certificate with its key ({_ssl_reason(exc)})"
            ) from None
    return context


def _ssl_reason(exc: OSError) -> str:
    return str(getattr(exc, "reason", None) or exc.strerror or exc)


def broker_config(
    url: str, security: BrokerSecurity = BrokerSecurity(), environ: Mapping[str, str] = os.environ
) -> BrokerConfig:
    """Check the URL and the security options and read the password; BrokerConfigError (one
    line) for anything a user got wrong."""
    address = parse_broker_url(url)
    password = None
    if security.password_file is not None:
        password = read_password_file(security.password_file)
    elif environ.get(PASSWORD_ENV):
        password = environ[PASSWORD_ENV]
    if password is not None and not security.user:
        source = "--mqtt-password-file" if security.password_file is not None else PASSWORD_ENV
        raise BrokerConfigError(f"{source}: a password needs a user name (--mqtt-user)")
    return BrokerConfig(address, security.user or None, password, tls_context(address, security))


def describe_failure(exc: BaseException, tls: bool = False) -> str:
    """Why a connection attempt failed, in a user's words (what follows the broker's address)."""
    if isinstance(exc, MqttConnectError):
        rc: Any = exc.rc  # a paho ReasonCode or a number (None: 0)
        code = int(getattr(rc, "value", rc) or 0)
        reason = {
            4: "bad user name or password",
            5: "not authorised",
            134: "bad user name or password",
            135: "not authorised",
        }.get(code, str(exc))
        return f"refused the connection: {reason}"
    text = str(exc) or type(exc).__name__
    if "SSL" in text or "certificate" in text:
        return f"TLS handshake failed: {text}"
    if tls and "timed out" in text:
        # TLS 1.3: a broker that wants a client certificate drops the session after the
        # handshake, so the client only sees that no CONNACK comes.
        return f"no answer after the TLS handshake ({text}): does it want a client certificate (--mqtt-cert)?"
    return f"unreachable: {text}"


def backoff_delay(attempt: int, rng: np.random.Generator) -> float:
    """Seconds to wait before reconnect `attempt` (0, 1, …): doubling, capped, ±50 % jitter."""
    base = min(BACKOFF_MAX_S, BACKOFF_MIN_S * 2.0**attempt)
    return float(base * rng.uniform(0.5, 1.5))


def topic_schema(topic: str) -> dict[str, Any]:
    """The JSON Schema of one topic's payload (`TOPICS`)."""
    if topic not in TOPICS:
        raise ValueError(f"no MQTT topic {topic!r}; topics: {', '.join(TOPICS)}")
    text = files("fcservice.service").joinpath("schemas", f"{topic}.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


def _floats(values: Any) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float).ravel()]


def _finite_or_none(values: Mapping[str, float | int]) -> dict[str, float | int | None]:
    """A flat dict of numbers for JSON, which has no NaN or infinity (timing before two ticks)."""
    return {k: v if isinstance(v, int) or math.isfinite(v) else None for k, v in values.items()}


class Telemetry:
    """The MQTT side of the service: latest-value slots, running sums and the publisher task."""

    def __init__(
        self,
        broker: BrokerConfig,
        vehicle: str,
        rate_hz: float = 10.0,
        rng: np.random.Generator | None = None,
        on_event: Callable[[str], None] | None = None,
    ) -> None:
        self.broker = broker
        self.address = broker.address
        self.on_event = on_event if on_event is not None else self.status
        self._said: str | None = None  # the last connection event told, so a retry loop says it once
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

    def tick(self, service: Any, state: Any, reference: Any, command: Any, sample: TickSample | None) -> None:
        """Keep the latest tick (no copying, no JSON); count a drop when offline. `sample` is the
        flight log's record of the tick (None outside scenario time): the tracking error and its
        RMSE come from it, so telemetry, the .tlog and the metrics agree."""
        if self._fresh or not self.connected:
            for topic in STREAMS:
                self.dropped[topic] += 1
        error = None
        if sample is not None and not reference.is_attitude_only:
            error = sample.y_ref - sample.y
            error[3:] = wrap_angle(error[3:])
            self._sq_sum += error * error
            self._sq_count += 1
        self._latest = (
            service.status.state_time,
            service.scenario_time,
            service.phase,
            state,
            reference,
            command,
            error,
            service.timing,
            service.store,
        )
        self._fresh = True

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
                    self.address.host,
                    self.address.port,
                    timeout=2.0,
                    keepalive=5,
                    username=self.broker.user,
                    password=self.broker.password,
                    tls_context=self.broker.tls,
                    will=aiomqtt.Will(f"{self.prefix}/status", json.dumps(LAST_WILL), qos=1, retain=True),
                ) as client:
                    self._client = client
                    self.connected = True
                    self.connects += 1
                    attempt = 0
                    self._tell(f"MQTT connected to {self.address}" + (" again" if self.connects > 1 else ""))
                    self._status_dirty = self._params_dirty = True
                    await self._publish_loop(client)
            except (aiomqtt.MqttError, OSError, TimeoutError) as exc:
                if self.connected:
                    self._tell(f"MQTT broker {self.address} lost; telemetry dropped until it is back")
                else:
                    self._tell(f"MQTT broker {self.address} {describe_failure(exc, self.address.tls)}; retrying")
            finally:
                self.connected = False
                self._client = None
            await asyncio.sleep(backoff_delay(attempt, self.rng))
            attempt += 1

    def _tell(self, event: str) -> None:
        if event != self._said:
            self._said = event
            self.on_event(event)

    async def close(self) -> None:
        """Say "offline" (retained) on the way out, as the last will would."""
        client = self._client
        if client is not None and self.connected:
            try:  # bounded: a broker that stopped answering must not hold the exit
                await self._publish(
                    client,
                    "status",
                    {"state": "offline", "event": "service stopped", "wall_time": time.time()},
                    retain=True,
                    qos=1,
                )
            except (aiomqtt.MqttError, OSError, TimeoutError):
                pass

    async def _publish(
        self, client: aiomqtt.Client, topic: str, payload: Any, retain: bool = False, qos: int = 0
    ) -> None:
        async with asyncio.timeout(_PUBLISH_TIMEOUT_S):
            await client.publish(
                f"{self.prefix}/{topic}", json.dumps(payload), qos=qos, retain=retain, timeout=_PUBLISH_TIMEOUT_S
            )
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
        t, t_scenario, phase, state, reference, command, error, timing, store = latest
        euler = quat_to_euler(state.quaternion)
        payloads: dict[str, Any] = {
            "state": {
                "t": t,
                "position": _floats(state.position),
                "velocity": _floats(state.velocity),
                "euler": _floats(euler),
                "body_rates": _floats(state.body_rates),
            },
            "controller": {
                "t": t,
                "phase": type(phase).__name__,
                "law": None,
                "preset": PRESETS[int(store["FC_PRESET"])],
                "timing": _finite_or_none(timing.summary()),
            },
        }
        if command is not None:
            diag = command.diagnostics
            payloads["setpoint"] = {
                "t": t,
                "thrust_n": float(command.thrust),
                "u": _floats(command.u),
                "attitude": None if command.attitude is None else _floats(command.attitude),
                "torque_nm": None if command.torque is None else _floats(command.torque),
            }
            payloads["controller"].update(
                law=diag.law, adaptive_norm=_floats(diag.adaptive_norm), switch_offset=_floats(diag.switch_offset)
            )
        if error is not None:
            rmse = np.sqrt(self._sq_sum / self._sq_count) if self._sq_count else np.full(6, np.nan)
            payloads["tracking"] = {
                "t": t,
                "scenario_time": t_scenario,
                "reference": _floats(reference.position),
                "error": _floats(error),
                "rmse": _floats(rmse),
                "rmse_position": float(np.sum(rmse[:3])) if self._sq_count else None,
                "rmse_rotation": float(np.sum(rmse[3:])) if self._sq_count else None,
            }
        return payloads
