"""`fcservice eval`: the scenario × law matrix of chapters III and IV, beside Table IV.2.

Each cell is one in-process run (`fcservice.evaluation.sim`), run in parallel on the machine's
cores. The output folder holds::

    results.md      the tables (ours beside the thesis), the ranking claims checked, the figures
    results.csv     one row per run: its settings, every metric, the thesis cells
    results.json    the same records plus the command line and the environment
    figures/        <scenario>_responses.png, _trajectory.png, _controls.png (Figs. III.1–IV.16)
    runs/<scenario>/<law>/   flight.npz, run.json, metrics.json of each run (`fcservice report`);
                    ``--runs DIR`` puts them elsewhere (e.g. to keep a published copy small)
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from fcservice.control.cascade import OUTPUTS
from fcservice.control.laws import LAWS, PRESETS
from fcservice.errors import UserError
from fcservice.evaluation.metrics import AXES, HEADLINE_KEYS, compute_metrics, jsonable
from fcservice.evaluation.plots import plot_controls, plot_responses, plot_trajectory_3d
from fcservice.evaluation.report import (
    FLIGHT_FILE,
    META_KEYS,
    METRICS_FILE,
    RUN_FILE,
    WHY_NUMBERS_DIFFER,
    format_value,
    load_flight_log,
    metrics_document,
    thesis_cell_problems,
)
from fcservice.evaluation.sim import (
    RunSettings,
    law_sha256,
    save_run,
    scenario_sha256,
    simulate_settings,
)
from plant.params import ParameterError, load_vehicle, vehicle_names
from plant.scenario import Scenario, ScenarioError, load_scenario, scenario_names

__all__ = [
    "CHAPTER_III_LAWS", "CLAIMS", "Claim", "ClaimResult", "default_laws", "evaluate_claims",
    "run_matrix", "write_results", "configure", "run",
]

#: The laws chapter III compares on the rig (III.2: AFNN-DBC vs BC; III.3: AFCN-CSOSMC vs
#: SOSMC), with PID as the conventional yardstick.
CHAPTER_III_LAWS = ("pid", "bc", "sosmc", "afnn_dbc", "afcn_csosmc")

def default_laws(scenario: Scenario) -> tuple[str, ...]:
    """Every law in free flight; on the rig the chapter III set."""
    return CHAPTER_III_LAWS if scenario.rig == "gimbal" else LAWS


# --- the thesis's ranking claims --------------------------------------------------------------

@dataclass(frozen=True)
class Claim:
    """The thesis says `laws` rank in this order on `metric` (lower is better) for `scenario`."""

    scenario: str
    laws: tuple[str, ...]
    metric: str
    source: str

    @property
    def statement(self) -> str:
        return f"{self.scenario}: {' < '.join(l.upper() for l in self.laws)} on {self.metric}"


@dataclass(frozen=True)
class ClaimResult:
    claim: Claim
    values: tuple[float, ...] | None  # None: a run is missing or failed
    holds: bool | None
    diverged: tuple[str, ...] = ()  # laws of the claim whose run diverged

    @property
    def verdict(self) -> str:
        return {True: "holds", False: "does not hold", None: "not measured"}[self.holds]

    def line(self) -> str:
        measured = ("" if self.values is None else
                    " (measured " + ", ".join(f"{l.upper()} {format_value(v)}" for l, v in
                                             zip(self.claim.laws, self.values)) + ")")
        note = (f"; diverged: {', '.join(l.upper() for l in self.diverged)}" if self.diverged else "")
        return (f"{self.claim.statement}: **{self.verdict}**{measured}{note}. "
                f"Thesis: {self.claim.source}.")


def _claims() -> tuple[Claim, ...]:
    claims = []
    for scenario, source in (("iv-hover", "IV.6 case 1, Fig. IV.4–IV.5 and Table IV.2"),
                             ("iv-eight", "IV.6 case 2 (\"BC … the most deviation … than the FOBC\")"),
                             ("iv-circle", "IV.6 case 3, Fig. IV.10–IV.11 and Table IV.2")):
        for metric in ("rmse_position", "rmse_rotation"):
            claims.append(Claim(scenario, ("nnfobc", "fobc", "bc"), metric, source))
    for metric in ("rmse_position", "rmse_rotation"):
        claims.append(Claim("iv-ramp", ("nnfobc", "nnbc"), metric, "IV.6 case 4, Table IV.2"))
    claims.append(Claim("iii-sine-dist", ("afcn_csosmc", "sosmc"), "chattering_attitude",
                        "III.3.3 (\"substantial chattering reduction … compared with classical SMC\")"))
    return tuple(claims)


CLAIMS: tuple[Claim, ...] = _claims()


def claim_metric(metrics: Mapping[str, float], metric: str) -> float:
    """A metric by name; ``chattering_attitude`` is the sum of the φ, θ, ψ chattering indices."""
    if metric == "chattering_attitude":
        return float(sum(metrics[f"chattering_{a}"] for a in AXES[3:]))
    return float(metrics[metric])


def evaluate_claims(records: Sequence[Mapping[str, Any]],
                    claims: Iterable[Claim] = CLAIMS) -> list[ClaimResult]:
    """Check each claim whose scenario was run against the measured metrics (the runs of the
    thesis vehicle with the plant's own attitude loop: the claims are about that vehicle)."""
    by_cell = {(r["scenario"], r["law"]): r for r in records if _group_suffix(r) == ""}
    results = []
    for claim in claims:
        if not any(scenario == claim.scenario for scenario, _ in by_cell):
            continue
        cells = [by_cell.get((claim.scenario, law)) for law in claim.laws]
        if any(c is None or c.get("error") or c["metrics"] is None for c in cells):
            results.append(ClaimResult(claim, None, None))
            continue
        values = tuple(claim_metric(c["metrics"], claim.metric) for c in cells)  # type: ignore[index]
        holds = all(math.isfinite(v) for v in values) and all(
            a < b for a, b in zip(values, values[1:]))
        diverged = tuple(law for law, c in zip(claim.laws, cells) if c["metrics"]["diverged"])  # type: ignore[index]
        results.append(ClaimResult(claim, values, holds, diverged))
    return results


# --- running ----------------------------------------------------------------------------------

def _run_cell(settings: RunSettings, out: Path, run_dir: str) -> dict[str, Any]:
    """One cell, in a worker process: fly, save into out/run_dir, return the record (never raises)."""
    try:
        log, run_record = simulate_settings(settings)
        metrics = compute_metrics(log)
        folder = out / run_dir
        save_run(folder, log, run_record)
        (folder / METRICS_FILE).write_text(
            json.dumps(metrics_document(log, metrics), indent=2, allow_nan=False))
        return {**run_record, "metrics": metrics, "run_dir": run_dir, "error": None}
    except Exception as exc:  # noqa: BLE001 - one broken cell must not stop the matrix
        return {**dataclasses.asdict(settings), "metrics": None, "run_dir": run_dir,
                "error": f"{type(exc).__name__}: {exc}"}


def _previous_record(settings: RunSettings, out: Path, run_dir: str) -> dict[str, Any] | None:
    """The record of a run already in `run_dir` with exactly these settings, the same scenario
    file and the same law source (when the record has its hash), or None (then the cell runs)."""
    folder = out / run_dir
    try:
        record = json.loads((folder / RUN_FILE).read_text())
        stored = json.loads((folder / METRICS_FILE).read_text())
    except (OSError, ValueError):
        return None
    same = all(record.get(k) == v for k, v in dataclasses.asdict(settings).items())
    law_changed = record.get("law_sha256", law_sha256(settings.law)) != law_sha256(settings.law)
    if not same or law_changed or record.get("scenario_sha256") != scenario_sha256(settings.scenario) \
            or not (folder / FLIGHT_FILE).is_file():
        return None
    metrics = {k: math.nan if v is None else float(v) for k, v in stored.items() if k not in META_KEYS}
    return {**record, "metrics": metrics, "run_dir": run_dir, "error": None}


class _Progress:
    """A progress bar on stderr (one line per run when stderr is not a terminal)."""

    def __init__(self, total: int, stream: TextIO = sys.stderr) -> None:
        self.total, self.done, self.stream = total, 0, stream
        self.started = time.perf_counter()
        self.tty = stream.isatty()

    def advance(self, label: str) -> None:
        self.done += 1
        elapsed = time.perf_counter() - self.started
        eta = elapsed / self.done * (self.total - self.done)
        width = 30
        filled = int(width * self.done / self.total)
        bar = "#" * filled + "." * (width - filled)
        line = f"[{bar}] {self.done}/{self.total} {label}  {elapsed:.0f} s, ~{eta:.0f} s left"
        if self.tty:
            self.stream.write("\r" + line.ljust(100) + ("\n" if self.done == self.total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def run_matrix(cells: Sequence[RunSettings], out: Path, jobs: int | None = None,
               progress: bool = True, runs: Path | None = None,
               resume: bool = False) -> list[dict[str, Any]]:
    """Run every cell (in parallel over `jobs` processes) and return the records in cell order.

    Each run's folder is ``runs/<scenario>/<law>`` (`runs` defaults to ``out/runs``); a record's
    ``run_dir`` is relative to `out` when the folder is inside it. With `resume`, a cell whose
    folder already holds a run of the same settings and scenario file is read, not flown.
    """
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs" if runs is None else runs
    run_dirs = [_relative(runs / _scenario_key(c.scenario) / _run_name(c), out) for c in cells]
    records: dict[int, dict[str, Any]] = {}
    if resume:
        for i, cell in enumerate(cells):
            previous = _previous_record(cell, out, run_dirs[i])
            if previous is not None:
                records[i] = previous
    todo = [i for i in range(len(cells)) if i not in records]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))
    bar = _Progress(len(todo)) if progress and todo else None
    if jobs == 1:
        for i in todo:
            records[i] = _run_cell(cells[i], out, run_dirs[i])
            if bar:
                bar.advance(f"{cells[i].scenario}/{cells[i].law}")
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_run_cell, cells[i], out, run_dirs[i]): i for i in todo}
            for future in as_completed(futures):
                i = futures[future]
                records[i] = future.result()
                if bar:
                    bar.advance(f"{cells[i].scenario}/{cells[i].law}")
    return [records[i] for i in range(len(cells))]


def _relative(path: Path, base: Path) -> str:
    try:
        return str(path.relative_to(base))
    except ValueError:
        return str(path.absolute())


def _scenario_key(name_or_path: str) -> str:
    return Path(name_or_path).stem if name_or_path.endswith(".toml") else name_or_path


def _run_name(cell: RunSettings) -> str:
    """A run's folder name: the law, then the vehicle and attitude bandwidth when not the defaults."""
    return cell.law + _group_suffix(dataclasses.asdict(cell)).replace(" ", "_").replace("/", "_")


def _group_suffix(record: Mapping[str, Any]) -> str:
    """What sets a run apart besides scenario and law: '' for the thesis vehicle on the plant's
    own attitude loop, else e.g. ' crazyflie att-bw 15'."""
    vehicle = record.get("vehicle", "thesis")
    bandwidth = record.get("attitude_bandwidth")
    parts = ([] if vehicle == "thesis" else [_scenario_key(vehicle)]) + (
        [] if bandwidth is None else [f"att-bw {bandwidth:g}"])
    return "".join(f" {part}" for part in parts)


# --- writing ----------------------------------------------------------------------------------

def _thesis(scenario: Scenario, law: str) -> dict[str, float]:
    return {k: float(v) for k, v in scenario.thesis.get(law, {}).items()}


def _headline_table(scenario: Scenario, records: Sequence[Mapping[str, Any]]) -> list[str]:
    free = scenario.rig == "free"
    keys = HEADLINE_KEYS if free else ("rmse_rotation", "maxae_rotation")
    lines = ["| law | " + " | ".join(f"{k} ours | thesis" for k in keys) + " | diverged |",
             "|---|" + "---|---|" * len(keys) + "---|"]
    for record in records:
        cells = _thesis(scenario, record["law"])
        if record["error"]:
            lines.append(f"| {record['law']} | error: {record['error']} |")
            continue
        metrics = record["metrics"]
        values = " | ".join(f"{format_value(metrics[k])} | {format_value(cells.get(k))}" for k in keys)
        lines.append(f"| {record['law']} | {values} | {'yes' if metrics['diverged'] else 'no'} |")
    return lines


def _overview_table(by_scenario: Mapping[str, Sequence[Mapping[str, Any]]],
                    scenarios: Mapping[str, Scenario]) -> list[str]:
    """Scenarios × laws: RMSE position [m] in free flight, RMSE rotation [rad] on the rig; the
    best of each row in bold, a diverged run marked."""
    laws = list(dict.fromkeys(r["law"] for group in by_scenario.values() for r in group))
    lines = ["| scenario | metric | " + " | ".join(l.upper() for l in laws) + " |",
             "|---|---|" + "---|" * len(laws)]
    for name, group in by_scenario.items():
        key = "rmse_position" if scenarios[name].rig == "free" else "rmse_rotation"
        values = {r["law"]: r["metrics"][key] for r in group if not r["error"]}
        diverged = {r["law"] for r in group if not r["error"] and r["metrics"]["diverged"]}
        finite = [v for law, v in values.items() if math.isfinite(v) and law not in diverged]
        best = min(finite) if finite else None
        cells = []
        for law in laws:
            if law not in values:
                cells.append("" if all(r["law"] != law for r in group) else "error")
            elif law in diverged:
                cells.append(f"diverged ({format_value(values[law])})")
            else:
                text = format_value(values[law])
                cells.append(f"**{text}**" if values[law] == best else text)
        lines.append(f"| {name} | {key} | " + " | ".join(cells) + " |")
    return lines


def _detail_table(scenario: Scenario, records: Sequence[Mapping[str, Any]]) -> list[str]:
    axes = AXES if scenario.rig == "free" else AXES[3:]
    columns = [*(f"rmse_{a}" for a in axes), "rmse_position_euclidean", "saturation_pct"]
    lines = ["| law | " + " | ".join(columns) + " | effort Σ RMS U | chattering Σ | wall [s] |",
             "|---|" + "---|" * (len(columns) + 3)]
    for record in records:
        if record["error"]:
            continue
        m = record["metrics"]
        effort = sum(m[f"effort_rms_{a}"] for a in axes)
        chatter = sum(m[f"chattering_{a}"] for a in axes)
        lines.append(f"| {record['law']} | " + " | ".join(format_value(m[c]) for c in columns)
                     + f" | {format_value(effort)} | {format_value(chatter)} | {record.get('wall_time_s', 0):.1f} |")
    return lines


def _figures(scenario: Scenario, records: Sequence[Mapping[str, Any]], out: Path) -> list[Path]:
    logs = {r["law"]: load_flight_log(out / r["run_dir"] / FLIGHT_FILE)
            for r in records if not r["error"]}
    if not logs:
        return []
    key = _scenario_key(scenario.name)
    figures = out / "figures"
    paths = [plot_responses(logs, figures / f"{key}_responses.png", title=scenario.title)]
    if scenario.rig == "free":
        paths.append(plot_trajectory_3d(logs, figures / f"{key}_trajectory.png", title=scenario.name))
    paths.append(plot_controls(logs, figures / f"{key}_controls.png",
                               title=f"{scenario.name}: control inputs of every law"))
    return paths


def _csv_rows(records: Sequence[Mapping[str, Any]], scenarios: Mapping[str, Scenario]) -> list[dict[str, Any]]:
    rows = []
    for record in records:
        row = {k: v for k, v in record.items() if k not in ("metrics", "gains")}
        row.update({k: v for k, v in (record["metrics"] or {}).items()})
        scenario = scenarios[record["scenario"] + _group_suffix(record)]
        row.update({f"thesis_{k}": v for k, v in _thesis(scenario, record["law"]).items()})
        rows.append(row)
    return rows


def write_results(records: Sequence[dict[str, Any]], out: Path, command: str,
                  figures: bool = True) -> Path:
    """Write results.md, results.csv, results.json and the figures; return results.md."""
    out.mkdir(parents=True, exist_ok=True)
    # one group per scenario × vehicle × attitude bandwidth, named by the scenario and what differs
    scenarios = {r["scenario"] + _group_suffix(r): load_scenario(r["scenario"]) for r in records}
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for record in records:
        by_scenario.setdefault(record["scenario"] + _group_suffix(record), []).append(record)
    first = records[0]
    claims = evaluate_claims(records)

    md = [
        "# Evaluation: scenarios × laws, beside the thesis",
        "",
        f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC} by `{command}`.",
        f"Every run: preset `{first['preset']}`, output `{first['output']}`, control rate "
        f"{first['rate_hz']:g} Hz, physics step {first['physics_dt'] * 1e3:g} ms, model "
        f"`{first['model']}`, in process (`fcservice sim`). The runs are deterministic (no random "
        "element: seed none); each run's parameters (gains included) are in its folder's `run.json` (column `run_dir`) "
        "and in results.json. RMSE and MaxAE sums follow IV.6 (scenarios.md, \"Metrics\"); a dash "
        "is a cell the thesis does not give.",
        "",
        "## Ranking claims of the thesis, checked",
        "",
    ]
    md += [f"- {c.line()}" for c in claims] or ["- (no scenario with a claim was run)"]
    md += ["", "## At a glance", ""] + _overview_table(by_scenario, scenarios)
    md += ["", "## Headline: Table IV.2 beside ours", ""]
    for name, group in by_scenario.items():
        scenario = scenarios[name]
        md += [f"### {name}: {scenario.title}", ""] + _headline_table(scenario, group) + [""]
        problems = [(r["law"], p) for r in group for p in thesis_cell_problems(_thesis(scenario, r["law"]), scenario)]
        md += [f"- Thesis cell inconsistent ({law.upper()}): {p}." for law, p in problems]
        if problems:
            md.append("")
    md += ["## Why our numbers and the thesis's differ", "", WHY_NUMBERS_DIFFER, ""]
    md += ["## Per scenario", ""]
    for name, group in by_scenario.items():
        scenario = scenarios[name]
        md += [f"### {name}", "", f"{scenario.source}.", ""] + _detail_table(scenario, group) + [""]
        if figures:
            for path in _figures(scenario, group, out):
                md.append(f"![{path.stem}](figures/{path.name})")
            md.append("")
    failed = [r for r in records if r["error"]]
    if failed:
        md += ["## Runs that failed", ""] + [f"- {r['scenario']}/{r['law']}: {r['error']}" for r in failed]
    results_md = out / "results.md"
    results_md.write_text("\n".join(md) + "\n")

    rows = _csv_rows(records, scenarios)
    fields = list(dict.fromkeys(k for row in rows for k in row))
    with (out / "results.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    document = jsonable({
        "command": command,
        "generated_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "environment": {"python": platform.python_version(), "numpy": np.__version__,
                        "machine": platform.machine(), "cpus": os.cpu_count()},
        "claims": [{"statement": c.claim.statement, "verdict": c.verdict,
                    "values": None if c.values is None else list(c.values),
                    "source": c.claim.source} for c in claims],
        "runs": [{**r,
                  "thesis": _thesis(scenarios[r["scenario"] + _group_suffix(r)], r["law"])} for r in records],
    })
    (out / "results.json").write_text(json.dumps(document, indent=2, allow_nan=False))
    return results_md


# --- command line -----------------------------------------------------------------------------

def _split(text: str | None) -> list[str] | None:
    return None if text is None else [part.strip() for part in text.split(",") if part.strip()]


def _bandwidths(parts: list[str] | None) -> list[float] | None:
    if parts is None:
        return None
    try:
        return [float(part) for part in parts]
    except ValueError:
        raise UserError(f"--attitude-bandwidth takes numbers of rad/s, got {','.join(parts)!r}") from None


def build_cells(scenarios: Sequence[str] | None, laws: Sequence[str] | None, preset: str,
                output: str, rate_hz: float, duration: float | None,
                vehicles: Sequence[str] | None = None,
                attitude_bandwidths: Sequence[float] | None = None) -> list[RunSettings]:
    """The matrix: every scenario × vehicle (default: the thesis's) × attitude-loop bandwidth
    (default: the plant's own) × (the given laws, or each scenario's default laws)."""
    names = scenarios or scenario_names()
    unknown = [law for law in laws or () if law not in LAWS]
    if unknown:
        raise UserError(f"unknown law(s) {', '.join(unknown)}; choose from {', '.join(LAWS)}")
    for vehicle in vehicles or ():
        try:
            load_vehicle(vehicle)
        except ParameterError as exc:
            raise UserError(str(exc)) from None
    bad = [b for b in attitude_bandwidths or () if not (math.isfinite(b) and b > 0)]
    if bad:
        raise UserError(f"attitude bandwidths must be positive numbers of rad/s, got {bad[0]:g}")
    cells = []
    for name in names:
        try:
            scenario = load_scenario(name)
        except ScenarioError as exc:
            raise UserError(str(exc)) from None
        for vehicle in vehicles or ("thesis",):
            for bandwidth in attitude_bandwidths or (None,):
                for law in laws or default_laws(scenario):
                    cells.append(RunSettings(scenario=name, law=law, preset=preset, output=output,
                                             rate_hz=rate_hz, duration=duration, vehicle=vehicle,
                                             attitude_bandwidth=bandwidth))
    if not cells:
        raise UserError("nothing to run: no scenario or no law selected")
    return cells


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenarios", default=None,
                        help="comma-separated names or .toml paths (default: the whole catalogue)")
    parser.add_argument("--laws", default=None,
                        help="comma-separated laws (default: all in free flight; "
                             f"{','.join(CHAPTER_III_LAWS)} on the rig)")
    parser.add_argument("--preset", default="tuned", choices=PRESETS)
    parser.add_argument("--output", default="torque", choices=OUTPUTS)
    parser.add_argument("--rate", type=float, default=250.0, help="control rate [Hz]")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds per run (default: each scenario's own; shorter is a smoke test)")
    parser.add_argument("--vehicle", default=None,
                        help="comma-separated vehicles flown, each told to the laws (names of "
                             f"plant/vehicles: {', '.join(vehicle_names())}, or .toml paths; default: thesis)")
    parser.add_argument("--attitude-bandwidth", default=None, metavar="RAD_S,...",
                        help="comma-separated bandwidths [rad/s] of the plant's attitude loop "
                             "(attitude output; default: its own, ≈ 6.4)")
    parser.add_argument("--out", type=Path, default=Path("eval-results"), help="output folder")
    parser.add_argument("--runs", type=Path, default=None,
                        help="where the run folders go (default: OUT/runs)")
    parser.add_argument("--jobs", type=int, default=None, help="parallel runs (default: CPU count)")
    parser.add_argument("--resume", action="store_true",
                        help="read the runs already in the run folders (same settings, scenario "
                             "file and law source) instead of flying them again")
    parser.add_argument("--no-figures", action="store_true", help="tables only")


def run(args: argparse.Namespace) -> int:
    if args.jobs is not None and args.jobs < 1:
        raise UserError("--jobs must be at least 1")
    cells = build_cells(_split(args.scenarios), _split(args.laws), args.preset, args.output,
                        args.rate, args.duration, _split(args.vehicle),
                        _bandwidths(_split(args.attitude_bandwidth)))
    records = run_matrix(cells, args.out, args.jobs, runs=args.runs, resume=args.resume)
    command = "fcservice eval " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "fcservice eval"
    results = write_results(records, args.out, command, figures=not args.no_figures)
    failed = sum(1 for r in records if r["error"])
    diverged = sum(1 for r in records if r["metrics"] and r["metrics"]["diverged"])
    print(f"{len(records)} runs ({failed} failed, {diverged} diverged): {results}")
    for result in evaluate_claims(records):
        print(f"  {result.claim.statement}: {result.verdict}")
    return 1 if failed else 0
