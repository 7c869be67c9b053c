"""`fcservice demo`: the one command a newcomer runs.

It starts the plant (``fcplant --lockstep``) as a child process on free local ports, runs the
service against it in this process, flies a scenario (``iv-eight`` with NNFOBC by default) and,
a third of the way through, switches law over MAVLink as a ground station would: a second MAVLink
endpoint on the plant's GCS port sends PARAM_SET FC_CTRL to component 191, which the plant
forwards. Then it writes the run folder (``flight.tlog``, ``metrics.json``, the report) and
prints the key figures and where the files are. No broker is needed; ``--mqtt URL`` adds
telemetry; ``--signing-key FILE`` turns MAVLink 2 signing on for the plant, the service and
the ground station alike.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import subprocess
import sys
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from fcservice.control.laws import LAWS, law_id
from fcservice.errors import UserError
from fcservice.service.app import FlightService
from fcservice.service.cli import StopSignals, fly, signing_key_from_args
from fcservice.service.options import ServiceOptions
from fcservice.service.runfiles import evaluate_run, run_folder
from fcservice.service.param_server import decode_int32, encode_int32
from plant.catalogue import TORQUE_EXTENSION
from plant.link import MavlinkLink, free_local_port
from plant.scenario import ScenarioError, load_scenario

DEFAULT_SCENARIO = "iv-eight"
DEFAULT_LAW = "nnfobc"
DEFAULT_SWITCH_TO = "fobc"
DEMO_FIDELITY = "ideal"  # how closely the demo's plant copies PX4 (see _demo)
#: When the ground station switches, as a share of the duration: iv-eight's t = 20 s, 10 s into
#: the eight and 10 s before the wind starts (t = 30 s), so the switch's effect is not the wind's.
SWITCH_AT_FRACTION = 1 / 3
_PLANT_STOP_TIMEOUT = 5.0


def plant_command(api_port: int, gcs_port: int, scenario: str, rate_hz: int,
                  key_file: Path | None = None, extensions: tuple[str, ...] = (),
                  fidelity: str | None = None) -> list[str]:
    """The fcplant command line of a lockstep plant sending to the given local ports (signing
    with the key in `key_file`, when given; with fcplant's non-PX4 `extensions`; at `fidelity`,
    one of `plant.catalogue.FIDELITIES`, when given)."""
    signing = ["--signing-key", str(key_file)] if key_file is not None else []
    fidelity_args = ["--fidelity", fidelity] if fidelity is not None else []
    extension_args = [arg for extension in extensions for arg in ("--extension", extension)]
    return [sys.executable, "-m", "plant", "--lockstep", "--rate", str(rate_hz),
            "--api", f"127.0.0.1:{api_port}", "--api-bind", "127.0.0.1:0",
            "--gcs", f"127.0.0.1:{gcs_port}", "--gcs-bind", "127.0.0.1:0", "--scenario", scenario, *signing,
            *extension_args, *fidelity_args]


async def switch_law_as_gcs(gcs_port: int, service: FlightService, at_scenario_time: float,
                            law: str, signing_key: bytes | None = None) -> str:
    """Wait until scenario time reaches `at_scenario_time`, then PARAM_SET FC_CTRL from a
    ground-station endpoint on the plant's GCS link (signed with `signing_key`, when given);
    returns what happened, in words."""
    gcs = await MavlinkLink.open(f"udpin:127.0.0.1:{gcs_port}", system=255, component=190,
                                 signing_key=signing_key)
    try:
        while service.scenario_time is None or service.scenario_time < at_scenario_time:
            if service.result != "not flown":
                return "flight ended before the switch"
            await asyncio.sleep(0.02)
        value = encode_int32(law_id(law), "bytewise")
        for _ in range(3):
            gcs.send(gcs.mav.param_set_encode(1, 191, b"FC_CTRL", value, mavlink.MAV_PARAM_TYPE_INT32))
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    async for rx in gcs.messages():
                        msg = rx.msg
                        if msg.get_type() == "PARAM_VALUE" and msg.param_id == "FC_CTRL":
                            got = decode_int32(msg.param_value)
                            if got is not None and got[0] == law_id(law):
                                return f"ground station switched FC_CTRL to {law.upper()} at t = {at_scenario_time:g} s"
        return "ground station got no answer to PARAM_SET FC_CTRL"
    finally:
        await gcs.close()


async def _demo(args: argparse.Namespace, run_dir: Path, duration: float, signing_key: bytes | None,
                signals: StopSignals) -> tuple[int, str]:
    api_port, gcs_port = free_local_port(), free_local_port()
    options = ServiceOptions(
        vehicle_url=f"udpin:127.0.0.1:{api_port}", scenario=args.scenario, law=args.law,
        output=args.output, rate_hz=args.rate, duration=args.duration, mqtt_url=args.mqtt,
        out_dir=run_dir.parent, signing_key=signing_key,
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    plant_log = (run_dir / "plant.log").open("wb")
    # The demo flies the thesis's scenario as written, its wind included: the plant's torque
    # extension (not PX4) takes the scenario start, MAV_CMD_USER_1, and --output torque. Its plant
    # is the ideal one: at PX4 fidelity the same demo is not yet repeatable (README, "The demo's
    # vehicle").
    plant = subprocess.Popen(plant_command(api_port, gcs_port, args.scenario, args.rate,
                                           args.signing_key if signing_key is not None else None,
                                           extensions=(TORQUE_EXTENSION,), fidelity=DEMO_FIDELITY),
                             stdout=plant_log, stderr=subprocess.STDOUT)
    switch_note: list[str] = []
    switch_task: list[asyncio.Task[str]] = []

    def started(service: FlightService) -> None:
        if args.switch_to != "none":
            switch_task.append(asyncio.create_task(
                switch_law_as_gcs(gcs_port, service, duration * SWITCH_AT_FRACTION, args.switch_to, signing_key),
                name="gcs-switch"))

    try:
        code = await fly(options, run_dir, lambda text: print(text, flush=True), on_start=started,
                         signals=signals)
        for task in switch_task:
            if task.done() and task.exception() is None:
                switch_note.append(task.result())
            else:
                task.cancel()
    finally:
        plant.terminate()
        try:
            await asyncio.to_thread(plant.wait, _PLANT_STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            plant.kill()
        plant_log.close()
    return code, "; ".join(switch_note)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("runs"), metavar="DIR", help="where run folders go")
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="S", help="scenario to fly")
    parser.add_argument("--law", default=DEFAULT_LAW, type=str.lower, metavar="L",
                        help=f"law to start with ({', '.join(LAWS)})")
    parser.add_argument("--switch-to", default=DEFAULT_SWITCH_TO, type=str.lower, metavar="L",
                        help="law the ground station switches to a third of the way through ('none': no switch)")
    parser.add_argument("--output", choices=("attitude", "torque"), default="attitude")
    parser.add_argument("--rate", type=int, default=250, metavar="HZ", help="control and lockstep rate")
    parser.add_argument("--duration", type=float, metavar="S", help="scenario seconds to fly (default: all)")
    parser.add_argument("--mqtt", metavar="URL", help="MQTT broker for telemetry, mqtt://HOST[:PORT]")
    parser.add_argument("--signing-key", type=Path, metavar="FILE",
                        help="MAVLink 2 signing for the plant, the service and the ground station: "
                             "the 32-byte secret as 64 hex characters")


def _check(args: argparse.Namespace) -> float:
    for option, law in (("--law", args.law), ("--switch-to", args.switch_to)):
        if law not in LAWS and not (option == "--switch-to" and law == "none"):
            raise UserError(f"{option}: unknown law {law!r}; choose one of {', '.join(LAWS)}")
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise UserError(str(exc)) from None
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 s, got {args.duration}")
    if not 20 <= args.rate <= 1000:
        raise UserError(f"--rate must be 20..1000 Hz, got {args.rate}")
    if args.mqtt is not None:
        from fcservice.service.mqtt import parse_broker_url

        try:
            parse_broker_url(args.mqtt)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    return min(args.duration or scenario.duration, scenario.duration)


def _figures(metrics: dict[str, Any]) -> str:
    def show(key: str, unit: str) -> str:
        value = metrics.get(key)
        return f"{key:24s} {value:.4f} {unit}" if isinstance(value, (int, float)) else f"{key:24s} -"

    return "\n".join([show("rmse_position", "m"), show("rmse_position_euclidean", "m"),
                      show("maxae_position", "m"), show("rmse_rotation", "rad"),
                      show("maxae_rotation", "rad")])


def run(args: argparse.Namespace) -> int:
    with StopSignals() as signals:
        return _run(args, signals)


def _run(args: argparse.Namespace, signals: StopSignals) -> int:
    duration = _check(args)
    signing_key = signing_key_from_args(args)
    run_dir = run_folder(args.out, args.scenario, args.law)
    signing = ", MAVLink 2 signing" if signing_key is not None else ""
    print(f"fcservice demo: {args.scenario} with {args.law.upper()} ({args.output}), lockstep plant{signing}",
          flush=True)
    code, switch_note = asyncio.run(_demo(args, run_dir, duration, signing_key, signals))
    if switch_note:
        print(switch_note)
    if code != 0:
        print(f"the flight did not complete; see {run_dir}/run.json and plant.log", file=sys.stderr)
        return 1
    metrics, report = evaluate_run(run_dir)
    print(f"laws flown: {', '.join(metrics.get('laws') or [])}")
    print(_figures(metrics))
    print(f"run folder: {run_dir}")
    print(f"  tlog:    {run_dir / 'flight.tlog'}")
    print(f"  metrics: {run_dir / 'metrics.json'}")
    if report is not None:
        print(f"  report:  {report}")
    return 0
