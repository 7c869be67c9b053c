"""`fcservice flights`: laws × scenarios flown through the real service against real vehicles,
as one markdown table and a CSV.

Each flight is ``fcservice run`` as a user runs it (its own process, its own run folder, the
same take-off, reference, landing and metrics), against a vehicle a `fcservice.launchers`
launcher starts: real PX4 SITL (``--px4-sitl RUN``), fcplant at PX4 fidelity, or both. Beside
the laws, the autopilot's own position controller flies each scenario (``fcservice run
--baseline autopilot``). No vehicle applies scenario disturbances here (PX4 cannot, fcplant is
given no scenario), so every vehicle flies the same thing.

Per flight the table gives the exit code, who landed and disarmed the vehicle (the service's own
sequence, or the autopilot after NAV_LAND), the position RMSE — J_x + J_y + J_z (the spec's
``rmse_position``, thesis IV.6) and the euclidean ``rmse_position_euclidean`` — and two ratios
of ``rmse_position``: this vehicle against the other (``px4-sitl/fcplant``) and this law
against the baseline on the same vehicle and scenario. A progress line per flight goes to
stderr. Flights already in the output folder are read, not flown again (``--again`` flies them
anew), so a table can be resumed or put together from runs made one vehicle at a time.

Files in ``--out``: ``flights.csv`` (one row per flight), ``table.md`` (one row per scenario ×
controller), and ``<vehicle>/<scenario>/<controller>/`` with each flight's run folder, its
console (``console.log``) and ``flight.json`` (exit code, wall time).
"""

from __future__ import annotations

import csv
import io
import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fcservice.flightlog import AUTOPILOT_BASELINE
from fcservice.launchers import (
    Launcher,
    LaunchError,
)

__all__ = [
    "Flight",
    "FlightResult",
    "fly_flights",
    "landed_by",
    "with_ratios",
    "format_table",
    "VEHICLES",
]

VEHICLES = ("px4-sitl", "fcplant", "ardupilot-sitl", "fcplant-ardupilot")
#: The ArduCopter vehicles (ArduCopter SITL and fcplant as an ArduCopter; docs/ardupilot.md): flown at
#: 100 Hz (the state rate ArduCopter SITL kept up on the loaded machine) with raw thrust, which the
#: SITL is started with and fcplant is set to by the user's consent (--set-raw-thrust).
ARDUPILOT_RATE_HZ = 100
_SERVICE_ARGS = {
    "ardupilot-sitl": ("--rate", str(ARDUPILOT_RATE_HZ), "--set-raw-thrust"),
    "fcplant-ardupilot": ("--rate", str(ARDUPILOT_RATE_HZ), "--set-raw-thrust"),
}
#: The other vehicle a vehicle's flights are compared with (its ratio column).
_COUNTERPART = {
    "px4-sitl": "fcplant",
    "fcplant": "px4-sitl",
    "ardupilot-sitl": "fcplant-ardupilot",
    "fcplant-ardupilot": "ardupilot-sitl",
}
DEFAULT_SCENARIOS = ("iv-hover", "iv-circle")
# PX4 SIH runs on the wall clock: at 1 the service read its 125 Hz ODOMETRY at 111 Hz with a
# 2.25 s gap (load 7), at 0.5 at 123 Hz, 60 ms at most (load 9; docs/px4.md)
PX4_SPEED_FACTOR = 0.5
_FLIGHT_FILE = "flight.json"
_STOP_GRACE_S = 90.0  # s a flight stopped at its time-out may take to land (SIGTERM: NAV_LAND)
CSV_FIELDS = (
    "vehicle",
    "scenario",
    "controller",
    "exit_code",
    "result",
    "landed_by",
    "rmse_position",
    "rmse_position_euclidean",
    "rmse_x",
    "rmse_y",
    "rmse_z",
    "state_rate_hz",
    "vehicle_speed",
    "wall_s",
    "ratio_to_baseline",
    "ratio_to_other_vehicle",
    "run_dir",
)


@dataclass(frozen=True)
class Flight:
    """One flight of the table: a vehicle, a scenario, a law or the `AUTOPILOT_BASELINE`."""

    vehicle: str
    scenario: str
    controller: str

    @property
    def label(self) -> str:
        return f"{self.vehicle} {self.scenario} {self.controller}"


@dataclass(frozen=True)
class FlightResult:
    """What one flight did (NaN where a figure does not exist, e.g. nothing was flown)."""

    vehicle: str
    scenario: str
    controller: str
    exit_code: int
    result: str
    landed_by: str
    rmse_position: float
    rmse_position_euclidean: float
    rmse_x: float
    rmse_y: float
    rmse_z: float
    state_rate_hz: float
    wall_s: float
    run_dir: str
    ratio_to_baseline: float = math.nan
    ratio_to_other_vehicle: float = math.nan
    vehicle_speed: float = math.nan  # vehicle seconds per wall second over the flight (run.json's timing)


def landed_by(run: dict[str, Any] | None) -> str:
    """Who landed and disarmed the vehicle, from run.json: "service" (its own sequence),
    "autopilot (NAV_LAND)" (the landing handed over), "autopilot (LAND)" (an autopilot whose
    landing mode is the service's landing: ArduCopter), "autopilot (Failsafe: …)" when the vehicle
    said its failsafe took over (the service's own sequence then proves nothing), else what is
    known."""
    if run is None:
        return "no run folder"
    result, events = str(run.get("result", "")), [str(e.get("event", "")) for e in run.get("events", [])]
    failsafe = next((e for e in events if e.startswith("vehicle: Failsafe")), None)
    if failsafe is not None:  # the vehicle said so (fcplant does; PX4 SITL sends no STATUSTEXT)
        return f"autopilot ({failsafe.removeprefix('vehicle: ')})"
    if result == "landed" and events and events[-1] == "disarmed":
        return "service"
    if result == "landed" and events and events[-1].startswith("disarmed by the autopilot"):
        return "autopilot (LAND)"  # an autopilot that lands by itself (ArduCopter's LAND mode)
    if "landing handed to the autopilot" in result:
        return "autopilot (NAV_LAND)" if "the autopilot disarmed" in result else "nobody: still armed"
    if not run.get("flown"):
        return "not flown"
    return "unknown (see run.json)"


def _number(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) and value is not None else math.nan


def _flight_dir(out: Path, flight: Flight) -> Path:
    return out / flight.vehicle / flight.scenario / flight.controller


def read_result(out: Path, flight: Flight) -> FlightResult | None:
    """The recorded result of `flight` in `out`, None when it was not flown there."""
    folder = _flight_dir(out, flight)
    record_file = folder / _FLIGHT_FILE
    if not record_file.is_file():
        return None
    record = json.loads(record_file.read_text())
    runs = sorted(folder.glob("runs/*/run.json"))
    run = json.loads(runs[-1].read_text()) if runs else None
    metrics_file = runs[-1].parent / "metrics.json" if runs else None
    metrics = json.loads(metrics_file.read_text()) if metrics_file is not None and metrics_file.is_file() else {}
    return FlightResult(
        vehicle=flight.vehicle,
        scenario=flight.scenario,
        controller=flight.controller,
        exit_code=int(record["exit_code"]),
        result=str(run.get("result")) if run else record.get("why", "?"),
        landed_by=landed_by(run),
        rmse_position=_number(metrics.get("rmse_position")),
        rmse_position_euclidean=_number(metrics.get("rmse_position_euclidean")),
        rmse_x=_number(metrics.get("rmse_x")),
        rmse_y=_number(metrics.get("rmse_y")),
        rmse_z=_number(metrics.get("rmse_z")),
        state_rate_hz=_number(run.get("state_rate_hz") if run else None),
        wall_s=float(record["wall_s"]),
        run_dir=str(runs[-1].parent) if runs else "",
        vehicle_speed=_vehicle_speed(run),
    )


def _vehicle_speed(run: dict[str, Any] | None) -> float:
    """Vehicle seconds per wall second: the loop's ticks per wall second over its ticks per
    vehicle second (PX4_SIM_SPEED_FACTOR as achieved; a lockstep plant's pace)."""
    if run is None:
        return math.nan
    per_wall_s, per_vehicle_s = _number(run.get("timing", {}).get("wall_rate_hz")), _number(run.get("state_rate_hz"))
    return per_wall_s / per_vehicle_s if per_vehicle_s > 0 else math.nan


def _service_command(flight: Flight, url: str, runs: Path, duration: float | None) -> list[str]:
    command = [
        sys.executable,
        "-m",
        "fcservice",
        "run",
        "--vehicle",
        url,
        "--scenario",
        flight.scenario,
        "--out",
        str(runs),
        "--connect-timeout",
        "60",
    ]
    command += (
        ["--baseline", AUTOPILOT_BASELINE]
        if flight.controller == AUTOPILOT_BASELINE
        else ["--law", flight.controller, "--output", "attitude"]
    )
    if duration is not None:
        command += ["--duration", f"{duration:g}"]
    return command + list(_SERVICE_ARGS.get(flight.vehicle, ()))


def fly_one(flight: Flight, launcher: Launcher, out: Path, duration: float | None, timeout: float) -> None:
    """Fly `flight` with ``fcservice run`` against `launcher`'s vehicle; record it in its folder."""
    folder = _flight_dir(out, flight)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / _FLIGHT_FILE).unlink(missing_ok=True)
    started = time.monotonic()
    why = ""
    try:
        url = launcher.start()
    except LaunchError as exc:
        code, why = 1, f"the vehicle did not start: {str(exc).splitlines()[0]}"
    else:
        with (folder / "console.log").open("w") as console:
            service = subprocess.Popen(
                _service_command(flight, url, folder / "runs", duration), stdout=console, stderr=subprocess.STDOUT
            )
            try:
                code = service.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                service.send_signal(signal.SIGTERM)  # the service hands the landing to the autopilot
                try:
                    service.wait(timeout=_STOP_GRACE_S)
                except subprocess.TimeoutExpired:
                    service.kill()
                    service.wait()
                code, why = 1, f"stopped after the flight time-out ({timeout:g} s)"
        launcher.after_flight()
    record = {"exit_code": code, "wall_s": time.monotonic() - started, "why": why}
    (folder / _FLIGHT_FILE).write_text(json.dumps(record, indent=1))


def with_ratios(results: Sequence[FlightResult]) -> list[FlightResult]:
    """Each result with its ``rmse_position`` against the baseline on the same vehicle and
    scenario, and against the same flight on the other vehicle (px4-sitl against fcplant; fcplant
    against px4-sitl when it is the only other one)."""
    by_key = {(r.vehicle, r.scenario, r.controller): r for r in results}
    vehicles = list(dict.fromkeys(r.vehicle for r in results))

    def ratio(a: FlightResult | None, b: FlightResult | None) -> float:
        if a is None or b is None or not (b.rmse_position > 0 and math.isfinite(a.rmse_position)):
            return math.nan
        return a.rmse_position / b.rmse_position

    out = []
    for r in results:
        baseline = by_key.get((r.vehicle, r.scenario, AUTOPILOT_BASELINE))
        others = [v for v in vehicles if v != r.vehicle]
        counterpart = _COUNTERPART.get(r.vehicle) if len(others) != 1 else others[0]
        other = by_key.get((counterpart, r.scenario, r.controller)) if counterpart else None
        to_baseline = ratio(r, baseline) if r.controller != AUTOPILOT_BASELINE else math.nan
        out.append(
            FlightResult(**{**asdict(r), "ratio_to_baseline": to_baseline, "ratio_to_other_vehicle": ratio(r, other)})
        )
    return out


def _f(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "—"


def clock_lines(results: Sequence[FlightResult]) -> str:
    """One line per vehicle: the range over its flights of the state rate the service achieved (per
    vehicle second) and of the vehicle's clock against the wall — what says whether the laws ran
    at their rate (a loaded machine starves a real-time vehicle's client)."""

    def span(values: Sequence[float], digits: int) -> str:
        finite = [v for v in values if math.isfinite(v)]
        return f"{min(finite):.{digits}f}–{max(finite):.{digits}f}" if finite else "—"

    lines = []
    for v in dict.fromkeys(r.vehicle for r in results):
        mine = [r for r in results if r.vehicle == v]
        lines.append(
            f"{v}: {len(mine)} flights; states {span([r.state_rate_hz for r in mine], 0)} Hz of vehicle time, "
            f"vehicle clock {span([r.vehicle_speed for r in mine], 2)}× the wall clock"
        )
    return "\n".join(lines) + "\n"


def format_table(results: Sequence[FlightResult]) -> str:
    """The markdown table: one row per scenario × controller, the vehicles side by side."""
    vehicles = list(dict.fromkeys(r.vehicle for r in results))
    rows = list(dict.fromkeys((r.scenario, r.controller) for r in results))
    by_key = {(r.vehicle, r.scenario, r.controller): r for r in results}
    header = ["scenario", "controller"]
    for v in vehicles:
        header += [f"{v} exit", f"{v} landed by", f"{v} RMSE Σ [m]", f"{v} RMSE ‖·‖ [m]", f"{v} ÷ baseline"]
    if len(vehicles) == 2:
        header.append(f"{vehicles[0]} ÷ {vehicles[1]}")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for scenario, controller in rows:
        cells = [scenario, controller]
        for v in vehicles:
            r = by_key.get((v, scenario, controller))
            cells += [
                "" if r is None else str(r.exit_code),
                "" if r is None else r.landed_by,
                "" if r is None else _f(r.rmse_position),
                "" if r is None else _f(r.rmse_position_euclidean),
                "" if r is None else _f(r.ratio_to_baseline, 2),
            ]
        if len(vehicles) == 2:
            first = by_key.get((vehicles[0], scenario, controller))
            cells.append("" if first is None else _f(first.ratio_to_other_vehicle, 2))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(results: Sequence[FlightResult], path: Path) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in results:
        writer.writerow({key: getattr(r, key) for key in CSV_FIELDS})
    path.write_text(buffer.getvalue())


def fly_flights(
    flights: Sequence[Flight],
    launchers: dict[str, Launcher],
    out: Path,
    duration: float | None,
    timeout: float,
    again: bool,
    progress: Callable[[str], None],
    fly: bool = True,
) -> list[FlightResult]:
    """Fly (or read back) every flight, the vehicles stopped at the end; the results with ratios.
    `fly` False: only read back, leaving out (and saying so) what was not flown."""
    results = []
    try:
        for n, flight in enumerate(flights, 1):
            result = None if again else read_result(out, flight)
            flown_now = result is None
            if result is None and not fly:
                progress(f"[{n}/{len(flights)}] {flight.label}: not in {out}, left out (--read-only)")
                continue
            if result is None:
                progress(f"[{n}/{len(flights)}] {flight.label}: flying ...")
                fly_one(flight, launchers[flight.vehicle], out, duration, timeout)
                result = read_result(out, flight)
                assert result is not None
            progress(
                f"[{n}/{len(flights)}] {flight.label}: exit {result.exit_code}, landed by {result.landed_by}, "
                f"RMSE Σ {_f(result.rmse_position)} m, ‖·‖ {_f(result.rmse_position_euclidean)} m"
                + (f", {result.wall_s:.0f} s" if flown_now else " (already flown)")
                + ("" if result.exit_code == 0 else f" — {result.result}")
            )
            results.append(result)
    finally:
        for launcher in launchers.values():
            launcher.stop()
    return with_ratios(results)
