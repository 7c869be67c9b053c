"""The command line of `fcservice flights` (the flights themselves, their table and CSV:
`fcservice.evaluation.flights`): which laws, scenarios and vehicles, the launchers they need,
one line and exit 2 for a user's mistake."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from fcservice.control.laws import LAWS
from fcservice.errors import UserError
from fcservice.evaluation.flights import (
    ARDUPILOT_RATE_HZ,
    DEFAULT_SCENARIOS,
    PX4_SPEED_FACTOR,
    VEHICLES,
    Flight,
    clock_lines,
    fly_flights,
    format_table,
    write_csv,
)
from fcservice.flightlog import AUTOPILOT_BASELINE
from fcservice.launchers import (
    ArduPilotSitl,
    Fcplant,
    Launcher,
    PX4Sitl,
    ardupilot_sitl_script,
    px4_sitl_script,
)
from plant.scenario import ScenarioError, load_scenario

__all__ = ["configure", "run"]


def _names(text: str, what: str, known: Sequence[str]) -> list[str]:
    names = [name.strip().lower() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in known]
    if unknown or not names:
        raise UserError(
            f"--{what} {text!r}: {'unknown ' + ', '.join(unknown) if unknown else 'empty'}; "
            f"choose from {', '.join(known)}"
        )
    return names


def _scenarios(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise UserError("--scenarios: empty")
    for name in names:
        try:
            scenario = load_scenario(name)
        except ScenarioError as exc:
            raise UserError(f"--scenarios: {exc}") from None
        if scenario.rig == "gimbal":
            raise UserError(f"--scenarios: {name} is flown on the attitude rig, which no autopilot here flies")
    return names


def configure(parser: argparse.ArgumentParser) -> None:
    parser.description = (__doc__ or "").split("\n\n")[0].replace("\n", " ").split(": ", 1)[1]
    parser.add_argument(
        "--px4-sitl",
        metavar="RUN",
        help="a PX4 SITL run script (run WORKDIR [INSTANCE]), e.g. ../shared/px4-sitl/run: flies the px4-sitl vehicle",
    )
    parser.add_argument(
        "--px4-instance",
        type=int,
        default=0,
        metavar="N",
        help="PX4 SITL instance (its API link on UDP 14540+N; default 0)",
    )
    parser.add_argument(
        "--px4-reuse",
        action="store_true",
        help="one PX4 for all its flights (faster; but what its estimator drifted to in one flight, and a vehicle "
        "left tilted, carry into the next: default a fresh PX4 for every flight)",
    )
    parser.add_argument(
        "--px4-speed-factor",
        type=float,
        default=PX4_SPEED_FACTOR,
        metavar="N",
        help=f"PX4_SIM_SPEED_FACTOR for the SITL (default {PX4_SPEED_FACTOR:g}: PX4 at half speed, so the service "
        "gets twice the wall time per state on a loaded machine; 1: real time)",
    )
    parser.add_argument(
        "--ardupilot-sitl",
        metavar="RUN",
        help="an ArduCopter SITL run script (run WORKDIR INSTANCE UDP_PORT), e.g. ../shared/ardupilot-sitl/run: "
        "flies the ardupilot-sitl vehicle (ArduPilot's defaults with ARMING_SKIPCHK -1, GUID_OPTIONS 8)",
    )
    parser.add_argument("--ardupilot-instance", type=int, default=6, metavar="N", help="its instance (default 6)")
    parser.add_argument(
        "--ardupilot-speedup",
        type=float,
        default=1.0,
        metavar="X",
        help="its SPEEDUP (default 1: real time; below 1 its clock runs slower, for a loaded machine)",
    )
    parser.add_argument(
        "--vehicles",
        metavar="LIST",
        help=f"comma-separated, of {', '.join(VEHICLES)} (default: px4-sitl,fcplant with --px4-sitl, "
        "ardupilot-sitl,fcplant-ardupilot with --ardupilot-sitl, else fcplant)",
    )
    parser.add_argument(
        "--laws",
        default=",".join(LAWS),
        metavar="LIST",
        help="comma-separated laws, flown in attitude output (default: every law; none: only the baseline)",
    )
    parser.add_argument(
        "--scenarios",
        default=",".join(DEFAULT_SCENARIOS),
        metavar="LIST",
        help=f"comma-separated scenarios (default: {','.join(DEFAULT_SCENARIOS)})",
    )
    parser.add_argument(
        "--no-baseline",
        action="store_true",
        help="leave out the autopilot's own position controller (fcservice run --baseline autopilot)",
    )
    parser.add_argument(
        "--fcplant-realtime",
        action="store_true",
        help="fcplant in real time, as PX4 SITL (default: lockstep, one control period per setpoint: the same "
        "flight in vehicle time whatever the machine's load)",
    )
    parser.add_argument("--duration", type=float, metavar="S", help="scenario seconds per flight (default: whole)")
    parser.add_argument(
        "--flight-timeout",
        type=float,
        default=900.0,
        metavar="S",
        help="wall seconds a flight may take before it is stopped (default 900)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("runs/flights"),
        metavar="DIR",
        help="where the table, the CSV and every flight's run folder go (default runs/flights)",
    )
    parser.add_argument("--again", action="store_true", help="fly again the flights already in --out")
    parser.add_argument(
        "--read-only", action="store_true", help="fly nothing: the table of the flights already in --out"
    )


def _launchers(args: argparse.Namespace, vehicles: Sequence[str]) -> dict[str, Launcher]:
    launchers: dict[str, Launcher] = {}
    if "px4-sitl" in vehicles:
        if args.px4_sitl is None:
            raise UserError(
                "--vehicles px4-sitl needs --px4-sitl RUN (a PX4 SITL run script, e.g. ../shared/px4-sitl/run)"
            )
        if args.px4_instance < 0:
            raise UserError(f"--px4-instance must be >= 0, got {args.px4_instance}")
        if not args.px4_speed_factor > 0:
            raise UserError(f"--px4-speed-factor must be > 0, got {args.px4_speed_factor}")
        launchers["px4-sitl"] = PX4Sitl(
            px4_sitl_script(args.px4_sitl),
            args.out / "px4-sitl" / "vehicle",
            args.px4_instance,
            fresh=not args.px4_reuse,
            speed_factor=args.px4_speed_factor,
        )
    if "fcplant" in vehicles:
        launchers["fcplant"] = Fcplant(args.out / "fcplant" / "vehicle", lockstep=not args.fcplant_realtime)
    if "ardupilot-sitl" in vehicles:
        if args.ardupilot_sitl is None:
            raise UserError(
                "--vehicles ardupilot-sitl needs --ardupilot-sitl RUN (an ArduCopter SITL run script, "
                "e.g. ../shared/ardupilot-sitl/run)"
            )
        if not args.ardupilot_speedup > 0:
            raise UserError(f"--ardupilot-speedup must be > 0, got {args.ardupilot_speedup}")
        launchers["ardupilot-sitl"] = ArduPilotSitl(
            ardupilot_sitl_script(args.ardupilot_sitl),
            args.out / "ardupilot-sitl" / "vehicle",
            args.ardupilot_instance,
            {"ARMING_SKIPCHK": -1, "GUID_OPTIONS": 8},
            speedup=args.ardupilot_speedup,
        )
    if "fcplant-ardupilot" in vehicles:
        launchers["fcplant-ardupilot"] = Fcplant(
            args.out / "fcplant-ardupilot" / "vehicle",
            lockstep=not args.fcplant_realtime,
            rate_hz=ARDUPILOT_RATE_HZ,
            # ArduCopter's LAND and GUIDED's take-off fly with no setpoint: real time again within a
            # second, well before the service's 3 s link watchdog (10 s froze the landing: link lost)
            lockstep_wait=1.0,
            autopilot="ardupilot",
        )
    return launchers


def run(args: argparse.Namespace) -> int:
    default = (
        "px4-sitl,fcplant"
        if args.px4_sitl
        else "ardupilot-sitl,fcplant-ardupilot"
        if args.ardupilot_sitl
        else "fcplant"
    )
    vehicles = _names(args.vehicles or default, "vehicles", VEHICLES)
    laws = [] if args.laws.strip().lower() == "none" else _names(args.laws, "laws", LAWS)
    if not laws and args.no_baseline:
        raise UserError("--laws none with --no-baseline: nothing to fly")
    scenarios = _scenarios(args.scenarios)
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 s, got {args.duration}")
    if not args.flight_timeout > 0:
        raise UserError(f"--flight-timeout must be > 0 s, got {args.flight_timeout}")
    if args.read_only and args.again:
        raise UserError("--read-only and --again: one reads the flights in --out, the other flies them anew")
    launchers = {} if args.read_only else _launchers(args, vehicles)
    controllers = laws + ([] if args.no_baseline else [AUTOPILOT_BASELINE])
    flights = [Flight(v, s, c) for v in vehicles for s in scenarios for c in controllers]
    args.out.mkdir(parents=True, exist_ok=True)
    speed = os.environ.get("PX4_SIM_SPEED_FACTOR")
    if speed and "px4-sitl" in vehicles:
        print(
            f"fcservice flights: PX4_SIM_SPEED_FACTOR={speed} in the environment is not passed on "
            f"(--px4-speed-factor N is; {args.px4_speed_factor:g} now)",
            file=sys.stderr,
        )
    results = fly_flights(
        flights,
        launchers,
        args.out,
        args.duration,
        args.flight_timeout,
        args.again,
        lambda text: print(text, file=sys.stderr, flush=True),
        fly=not args.read_only,
    )
    write_csv(results, args.out / "flights.csv")
    table = clock_lines(results) + "\n" + format_table(results)
    (args.out / "table.md").write_text(table)
    print(table, end="")
    print(f"table {args.out / 'table.md'}; CSV {args.out / 'flights.csv'}", file=sys.stderr)
    return 0 if all(r.exit_code == 0 for r in results) else 1
