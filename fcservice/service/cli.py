"""`fcservice run`: the command line of the flight-control service (options, signals, exit).

`configure` declares the options, `options_from_args` checks them (one line and exit 2 for a
user's mistake), `run` flies one `FlightService` with SIGINT/SIGTERM routed to it, then prints
the figures and where the run folder and its report are.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fcservice.control.laws import LAWS, PRESETS, UnknownLawError, law_name
from fcservice.errors import UserError
from fcservice.service.app import FlightService
from fcservice.service.options import (
    BASELINES,
    DEFAULT_CONNECT_TIMEOUT,
    DEFAULT_VEHICLE_URL,
    ServiceOptions,
    initial_store,
    scenario_of,
)
from fcservice.service.params import ParamFileError
from fcservice.service.runfiles import RUN_FILE, evaluate_run, run_folder
from fcservice.service.vehicle.profile import PROFILE_NAMES
from fcservice.setpoint import OUTPUTS
from plant.link import LinkUrlError, SigningKeyError, load_signing_key, parse_url
from plant.scenario import ScenarioError, load_scenario, scenario_names

if TYPE_CHECKING:
    from fcservice.service.mqtt import BrokerSecurity

__all__ = [
    "SIGNING_KEY_ENV",
    "configure",
    "run",
    "fly",
    "StopSignals",
    "options_from_args",
    "signing_key_from_args",
    "mqtt_security_from_args",
]

SIGNING_KEY_ENV = "FC_SIGNING_KEY_FILE"  # the --signing-key of fcservice run and fcplant when not given


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--vehicle",
        default=DEFAULT_VEHICLE_URL,
        metavar="URL",
        help="MAVLink link to the vehicle: udpin:HOST:PORT (default "
        f"{DEFAULT_VEHICLE_URL}), udpout:HOST:PORT or tcp:HOST:PORT",
    )
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--scenario", metavar="S", help=f"scenario to fly: {', '.join(scenario_names())}")
    what.add_argument(
        "--hold", action="store_true", help="take off and hold (following SET_POSITION_TARGET_LOCAL_NED) until stopped"
    )
    parser.add_argument("--law", type=str.lower, metavar="L", help=f"control law (FC_CTRL): {', '.join(LAWS)}")
    parser.add_argument("--output", choices=OUTPUTS, help="setpoint type (FC_OUTPUT)")
    parser.add_argument(
        "--baseline",
        choices=BASELINES,
        help="no thesis law: the autopilot's own position controller flies the same take-off, "
        "reference and landing (SET_POSITION_TARGET_LOCAL_NED with position, velocity, "
        "acceleration and yaw at the control rate), for comparison",
    )
    parser.add_argument("--preset", choices=PRESETS, help="gain preset (FC_PRESET)")
    parser.add_argument("--rate", type=int, metavar="HZ", help="control rate (FC_RATE_HZ)")
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="scenario seconds to fly (default: the whole scenario; hold: until stopped)",
    )
    parser.add_argument(
        "--mqtt",
        metavar="URL",
        help="MQTT broker for telemetry: mqtt://HOST[:PORT] (1883), mqtts://HOST[:PORT] (TLS, 8883)",
    )
    parser.add_argument("--mqtt-user", metavar="NAME", help="MQTT user name")
    parser.add_argument(
        "--mqtt-password-file",
        type=Path,
        metavar="FILE",
        help="file holding the MQTT password (default: the FCS_MQTT_PASSWORD environment variable)",
    )
    parser.add_argument(
        "--mqtt-ca",
        type=Path,
        metavar="FILE",
        help="mqtts: PEM CA certificate(s) to trust for the broker (default: the system's)",
    )
    parser.add_argument("--mqtt-cert", type=Path, metavar="FILE", help="mqtts: client certificate (PEM)")
    parser.add_argument("--mqtt-key", type=Path, metavar="FILE", help="mqtts: the client certificate's key (PEM)")
    parser.add_argument("--name", default="1", help="vehicle name in the MQTT topics fcs/<name>/…")
    parser.add_argument("--params", type=Path, metavar="FILE", help="JSON parameter file, kept up to date")
    parser.add_argument("--out", type=Path, default=Path("runs"), metavar="DIR", help="where run folders go")
    parser.add_argument("--quiet", action="store_true", help="print only the result")
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=DEFAULT_CONNECT_TIMEOUT,
        metavar="S",
        help="seconds to wait for the vehicle's heartbeat before giving up "
        f"(default {DEFAULT_CONNECT_TIMEOUT:g}; 0: wait forever)",
    )
    parser.add_argument(
        "--autopilot",
        choices=("auto", *PROFILE_NAMES),
        default="auto",
        help="the vehicle's autopilot profile (default auto: from its HEARTBEAT)",
    )
    parser.add_argument(
        "--set-raw-thrust",
        action="store_true",
        help="ArduPilot: when the vehicle's GUID_OPTIONS reads SET_ATTITUDE_TARGET's thrust as a "
        "climb rate, set its bit 3 (raw thrust) on the vehicle; without this flag the flight "
        "is refused (the service changes no vehicle parameter unasked)",
    )
    parser.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        default=os.environ.get(SIGNING_KEY_ENV) or None,
        help="MAVLink 2 signing: the 32-byte secret as 64 hex characters; frames are then "
        "signed, and unsigned or badly signed ones (but heartbeats) refused "
        f"(default: ${SIGNING_KEY_ENV}, if set)",
    )


def signing_key_from_args(args: argparse.Namespace) -> bytes | None:
    """The key of ``--signing-key FILE`` (None without it); UserError (one line) for a bad file."""
    if args.signing_key is None:
        return None
    try:
        return load_signing_key(args.signing_key)
    except SigningKeyError as exc:
        raise UserError(str(exc)) from None


def mqtt_security_from_args(args: argparse.Namespace) -> BrokerSecurity | None:
    """The ``--mqtt-*`` options, checked against ``--mqtt`` (password read, TLS files loaded)."""
    given = [
        f"--{name.replace('_', '-')}"
        for name in ("mqtt_user", "mqtt_password_file", "mqtt_ca", "mqtt_cert", "mqtt_key")
        if getattr(args, name) is not None
    ]
    if args.mqtt is None:
        if given:
            raise UserError(f"{', '.join(given)}: needs a broker (--mqtt URL)")
        return None
    from fcservice.service.mqtt import BrokerConfigError, BrokerSecurity, broker_config

    security = BrokerSecurity(args.mqtt_user, args.mqtt_password_file, args.mqtt_ca, args.mqtt_cert, args.mqtt_key)
    try:
        broker_config(args.mqtt, security)
    except BrokerConfigError as exc:
        raise UserError(str(exc)) from None
    return security


def options_from_args(args: argparse.Namespace) -> ServiceOptions:
    """Validated options; UserError (one line) for anything a user got wrong."""
    try:
        parse_url(args.vehicle)
    except LinkUrlError as exc:
        raise UserError(str(exc)) from None
    if args.scenario is not None:
        try:
            load_scenario(args.scenario)
        except ScenarioError as exc:
            raise UserError(str(exc)) from None
    mqtt_security = mqtt_security_from_args(args)
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 s, got {args.duration}")
    if not args.connect_timeout >= 0:
        raise UserError(f"--connect-timeout must be >= 0 s (0: forever), got {args.connect_timeout}")
    signing_key = signing_key_from_args(args)
    if args.law is not None and args.law not in LAWS:
        raise UserError(f"unknown law {args.law!r}; choose one of {', '.join(LAWS)}")
    if args.baseline is not None:
        given = [
            option
            for option, value in (("--law", args.law), ("--output", args.output), ("--preset", args.preset))
            if value is not None
        ]
        if given:
            raise UserError(
                f"--baseline {args.baseline}: the autopilot flies the reference; {', '.join(given)} would not be used"
            )
        if args.scenario is not None and load_scenario(args.scenario).rig == "gimbal":
            raise UserError(
                f"--baseline {args.baseline}: {args.scenario} is flown on the attitude rig, "
                "where there is no position for the autopilot to fly"
            )
    options = ServiceOptions(
        vehicle_url=args.vehicle,
        scenario=args.scenario,
        law=args.law,
        output=args.output,
        hold=args.hold,
        preset=args.preset,
        rate_hz=args.rate,
        duration=args.duration,
        mqtt_url=args.mqtt,
        mqtt_security=mqtt_security,
        vehicle_name=args.name,
        params_file=args.params,
        out_dir=args.out,
        quiet=args.quiet,
        signing_key=signing_key,
        connect_timeout=args.connect_timeout,
        autopilot=args.autopilot,
        set_raw_thrust=args.set_raw_thrust,
        baseline=args.baseline,
    )
    try:
        initial_store(options)
    except (ParamFileError, UnknownLawError, ValueError) as exc:
        raise UserError(str(exc)) from None
    return options


class StopSignals:
    """SIGINT and SIGTERM for the whole life of a command (enter it first, in the main thread).

    While a service is attached a signal asks it to stop (land, or leave the vehicle safe); one
    that comes before is kept for the service to stop at once, one after it has flown is
    ignored: the run folder and the metrics are always written, the exit is always clean.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: list[int] = []
        self._stop: Callable[[], object] | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.received.append(signum)
        if self._stop is not None:
            self._stop()

    def attach(self, service: FlightService) -> None:
        """Route signals to `service` (from inside its event loop) until :meth:`detach`."""
        loop = asyncio.get_running_loop()
        # A Python signal handler runs between two bytecodes of the loop's thread: hand the
        # stop to the loop, which also wakes it.
        self._stop = lambda: loop.call_soon_threadsafe(service.stop)
        if self.received:
            service.stop()

    def detach(self) -> None:
        self._stop = None


async def fly(
    options: ServiceOptions,
    run_dir: Path,
    progress: Callable[[str], None] | None = None,
    on_start: Callable[[FlightService], None] | None = None,
    signals: StopSignals | None = None,
) -> int:
    """Run one service until it has flown (or is stopped by SIGINT/SIGTERM).

    `signals`: the command's own :class:`StopSignals` (installed for its whole life); without,
    they are installed for the flight only.
    """
    service = FlightService(options, run_dir, progress)
    with contextlib.ExitStack() as stack:
        if signals is None:
            signals = stack.enter_context(StopSignals())
        signals.attach(service)
        stack.callback(signals.detach)
        if on_start is not None:
            on_start(service)
        return await service.run()


def run(args: argparse.Namespace) -> int:
    with StopSignals() as signals:
        return _run(args, signals)


def _run(args: argparse.Namespace, signals: StopSignals) -> int:
    options = options_from_args(args)
    store = initial_store(options)
    scenario = scenario_of(options, store)
    run_dir = run_folder(
        options.out_dir, scenario and Path(scenario).stem, options.baseline or law_name(int(store["FC_CTRL"]))
    )
    progress = None if options.quiet else (lambda text: print(text, flush=True))
    code = asyncio.run(fly(options, run_dir, progress, signals=signals))
    if not (run_dir / RUN_FILE).is_file():
        print("nothing was flown: the vehicle was never heard; no run folder kept", file=sys.stderr)
        return code
    summary = json.loads((run_dir / RUN_FILE).read_text())
    report = None
    if summary["scenario"] is not None and summary.get("flown"):
        try:
            metrics, report = evaluate_run(run_dir, report=True)
        except ValueError as exc:
            print(f"no metrics: {exc}", file=sys.stderr)
        else:
            print(
                "  ".join(
                    f"{key} {metrics[key]:.4f}"
                    for key in ("rmse_position", "rmse_rotation")
                    if isinstance(metrics.get(key), float)
                ),
                flush=True,
            )
    print(f"{summary['result']}; run folder {run_dir}" + (f"; report {report}" if report else ""))
    return code
