"""`fcservice report RUN [RUN ...]`: metrics and plots from a run folder or a ``.tlog``.

A run folder is what `fcservice sim` and `fcservice demo` write: the flight (``flight.npz``
in process, a ``.tlog`` over MAVLink), ``run.json`` (every parameter of the run, seed included),
and what `write_report` adds: ``metrics.json``, ``report.md`` and the PNGs. Given several runs —
say a MAVLink flight and an in-process run of the same scenario — the command also prints one
table that compares them.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fcservice.errors import UserError
from fcservice.evaluation.metrics import (
    AXES,
    HEADLINE_KEYS,
    compute_metrics,
    jsonable,
    segment_metrics,
    switch_causes,
)
from fcservice.evaluation.plots import plot_controls, plot_responses, plot_trajectory_3d
from fcservice.flightlog import FlightLog, FlightLogError, read_flight_log
from plant.scenario import Scenario, ScenarioError, load_scenario

__all__ = [
    "FLIGHT_FILE", "METRICS_FILE", "RUN_FILE", "REPORT_FILE", "WHY_NUMBERS_DIFFER",
    "save_flight_log", "load_flight_log", "load_run", "thesis_cells", "thesis_cell_problems", "maxae_floor",
    "format_value", "format_metrics", "format_comparison", "metrics_document", "write_report", "configure", "run",
]

FLIGHT_FILE = "flight.npz"
METRICS_FILE = "metrics.json"
RUN_FILE = "run.json"
REPORT_FILE = "report.md"

#: Why our figures and Table IV.2 differ; printed in every report that shows a thesis cell.
WHY_NUMBERS_DIFFER = (
    "Our numbers and the thesis's Table IV.2 are not expected to match digit for digit:\n"
    "- the thesis leaves out choices that set them: its sampling period and integrator, the\n"
    "  wind's amplitude (only \"three sine waves\" is stated; ours is 2·sin(0.5t)sin(1.3t)sin(2.1t)\n"
    "  after 30 s on all six axes), the adaptive gains and initial weights of the networks, the\n"
    "  command filter that gives φ_d, θ_d their derivatives, and how MaxAE is summed over axes;\n"
    "- some of its cells cannot all be right (an RMSE above its MaxAE is impossible: RMSE ≤ MaxAE\n"
    "  always), so they are flagged rather than tuned to;\n"
    "- our controllers run in discrete time (a zero-order hold at the control rate) on a\n"
    "  Newton–Euler plant with motor lag and rotor saturation (and, in attitude output, a\n"
    "  PX4-like inner loop between the law and the torques); the\n"
    "  thesis integrates its own SISO model (II.25) in continuous time with ideal actuators;\n"
    "- in torque output our attitude laws' U reaches the body torque through the exact\n"
    "  rigid-body map, limited to what the rotors give (`fcservice.control.torque`); the\n"
    "  thesis's model takes U_φ, U_θ, U_ψ for the body torques and the Euler rates for the body\n"
    "  rates, which at 1 rad on all three axes (iii-step, iii-square) couples the axes strongly\n"
    "  (with that map and a box limit on U, SOSMC and AFCN-CSOSMC diverged on iii-step);\n"
    "- our disturbance p_i is an acceleration on every axis, entering the plant as a force m·p\n"
    "  and a torque J·p with the inertia in force; its shape and amplitude are our reading of\n"
    "  Fig. IV.3, so the absolute errors after t = 30 s are ours, not the thesis's;\n"
    "- several MaxAE cells lie below the floor that the references themselves force on any\n"
    "  flight (`maxae_floor`: the error at t = 0 — iv-hover 0.5 m, iv-eight 2 m and 0.5 rad,\n"
    "  iv-ramp 0.4 rad — and half of each jump, e.g. x_d's 1 m jump at t = 10 s in iv-circle and\n"
    "  iv-ramp); those cells must leave out the initial transient. iv-circle's floor also holds\n"
    "  its climb to our z_d = 2 m, which the thesis does not give.\n"
    "Compare rankings and orders of magnitude, not digits."
)


# --- the flight on disk --------------------------------------------------------------------

def save_flight_log(path: Path, log: FlightLog) -> Path:
    """Write a `FlightLog` as ``.npz`` (arrays, plus its meta as JSON)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, t=log.t, y=log.y, y_ref=log.y_ref, u=log.u, law=log.law,
                        clipped=log.clipped, compute_time=log.compute_time,
                        meta=np.array(json.dumps(log.meta, default=str)))
    return path


def load_flight_log(path: Path) -> FlightLog:
    """A `FlightLog` written by `save_flight_log`."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return FlightLog(t=data["t"], y=data["y"], y_ref=data["y_ref"], u=data["u"],
                             law=data["law"], clipped=data["clipped"],
                             compute_time=data["compute_time"], meta=json.loads(str(data["meta"])))
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"{path}: not a flight log written by fcservice ({exc})") from None


def load_run(run: Path) -> tuple[FlightLog, dict[str, Any], Path]:
    """(flight log, run parameters, folder to write the report into) of a run folder or tlog."""
    if run.is_dir():
        params = json.loads((run / RUN_FILE).read_text()) if (run / RUN_FILE).is_file() else {}
        if (run / FLIGHT_FILE).is_file():
            return load_flight_log(run / FLIGHT_FILE), params, run
        tlogs = sorted(run.glob("*.tlog"))
        if not tlogs:
            raise UserError(f"{run}: no {FLIGHT_FILE} and no .tlog in this folder")
        return _read_tlog(tlogs[0]), params, run
    if run.suffix == ".tlog" and run.is_file():
        return _read_tlog(run), {}, run.with_suffix("")
    if run.suffix == ".npz" and run.is_file():
        return load_flight_log(run), {}, run.parent
    raise UserError(f"{run}: not a run folder, a .tlog or a {FLIGHT_FILE}")


def _read_tlog(path: Path) -> FlightLog:
    try:
        return read_flight_log(path)
    except FlightLogError as exc:
        raise UserError(f"{path}: {exc}") from None


# --- the thesis beside ours ----------------------------------------------------------------

def thesis_cells(scenario_name: str | None, law: str | None) -> dict[str, float]:
    """The Table IV.2 cells of this scenario and law (empty where the thesis has none)."""
    if not scenario_name or not law:
        return {}
    try:
        scenario = load_scenario(scenario_name)
    except ScenarioError:
        return {}
    return {k: float(v) for k, v in scenario.thesis.get(law, {}).items()}


def maxae_floor(scenario: Scenario) -> dict[str, float]:
    """A floor under the MaxAE sums that any flight of `scenario` has, from its references.

    Per axis: the error at t = 0, |y_d(0) − y(0)|, and half of each jump of the reference
    (the state is continuous, so across a jump Δ the error is ≥ |Δ|/2 on one side of it).
    Position sums x, y, z; rotation counts ψ only (φ_d, θ_d are the cascade's in free flight).
    Square-wave edges are left out, so the floor is lower than it could be, never higher.
    """
    initial = dict(zip(AXES, (*scenario.initial.position, *scenario.initial.euler)))
    floors = dict.fromkeys(AXES, 0.0)
    for axis, signal in scenario.references.items():
        floor = abs(signal.evaluate(0.0)[0] - initial[axis])
        for term in signal.terms:
            for edge in (term.t_from, term.t_to):
                if 0.0 < edge < scenario.duration:
                    jump = signal.evaluate(edge)[0] - signal.evaluate(np.nextafter(edge, -np.inf))[0]
                    floor = max(floor, abs(jump) / 2.0)
        floors[axis] = floor
    rotation_axes = AXES[3:] if scenario.rig == "gimbal" else ("yaw",)
    return {"maxae_position": sum(floors[a] for a in AXES[:3]),
            "maxae_rotation": sum(floors[a] for a in rotation_axes)}


def thesis_cell_problems(cells: Mapping[str, float], scenario: Scenario | None = None) -> list[str]:
    """Which of a law's Table IV.2 cells cannot be right: an RMSE above its MaxAE, or (given the
    scenario) a MaxAE below what the scenario's references force on any flight (`maxae_floor`)."""
    problems = []
    floors = maxae_floor(scenario) if scenario is not None else {}
    for group in ("position", "rotation"):
        rmse, maxae = cells.get(f"rmse_{group}"), cells.get(f"maxae_{group}")
        if rmse is not None and maxae is not None and rmse > maxae:
            problems.append(f"RMSE {group} {rmse:g} > MaxAE {group} {maxae:g}: impossible, "
                            "since an RMSE never exceeds the largest error")
        floor = floors.get(f"maxae_{group}", 0.0)
        if maxae is not None and maxae < floor:
            problems.append(f"MaxAE {group} {maxae:g} is below {floor:g}, the least any flight of "
                            "this scenario has (its error at t = 0 or across a reference jump): "
                            "the thesis left the transient out, or flew other references")
    return problems


# --- text ----------------------------------------------------------------------------------

def format_value(value: float | bool | None) -> str:
    """A metric for a table: 4 decimals, scientific when tiny or huge, a dash when missing."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None or not math.isfinite(value):
        return "–"
    if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e4):
        return f"{value:.3e}"
    return f"{value:.4f}"


def format_metrics(metrics: Mapping[str, float]) -> str:
    """A short plain-text summary: the headline sums, then one line per axis."""
    lines = [
        "  ".join(f"{k}={format_value(metrics[k])}" for k in HEADLINE_KEYS),
        f"rmse_position_euclidean={format_value(metrics['rmse_position_euclidean'])}  "
        f"saturation={metrics['saturation_pct']:.1f}%  "
        f"diverged={'yes' if metrics['diverged'] else 'no'}",
        f"{'axis':>6} {'rmse':>10} {'maxae':>10} {'effort_rms':>11} {'chatter/s':>11}",
    ]
    for axis in AXES:
        if not math.isfinite(metrics[f"rmse_{axis}"]):
            continue
        lines.append(f"{axis:>6} {format_value(metrics[f'rmse_{axis}']):>10} "
                     f"{format_value(metrics[f'maxae_{axis}']):>10} "
                     f"{format_value(metrics[f'effort_rms_{axis}']):>11} "
                     f"{format_value(metrics[f'chattering_{axis}']):>11}")
    return "\n".join(lines)


_COMPARE_KEYS = (*HEADLINE_KEYS, "rmse_position_euclidean", "saturation_pct", "diverged")


def format_comparison(rows: Mapping[str, Mapping[str, float]]) -> str:
    """A markdown table with one row per run (label → metrics)."""
    header = "| run | " + " | ".join(_COMPARE_KEYS) + " |"
    lines = [header, "|" + "---|" * (len(_COMPARE_KEYS) + 1)]
    for label, metrics in rows.items():
        lines.append(f"| {label} | " + " | ".join(format_value(metrics.get(k)) for k in _COMPARE_KEYS)
                     + " |")
    return "\n".join(lines)


def _markdown(log: FlightLog, metrics: Mapping[str, float], params: Mapping[str, Any],
              figures: Sequence[Path]) -> str:
    meta = log.meta
    scenario = params.get("scenario", meta.get("scenario"))
    laws = meta.get("laws") or [params.get("law")]
    law = params.get("law", laws[-1] if laws else None)
    lines = [f"# Run report: {scenario or 'no scenario'} / {', '.join(map(str, laws))}", ""]
    lines += ["## Parameters", "", "| parameter | value |", "|---|---|"]
    shown = {"scenario": scenario, "laws": ", ".join(map(str, laws)),
             "output": meta.get("output"), "preset": meta.get("preset"),
             "rate_hz": meta.get("rate_hz"), **params}
    # nested values (the preset's gains) stay in run.json; the table keeps to one line each
    lines += [f"| {k} | {v} |" for k, v in shown.items()
              if v is not None and not isinstance(v, (dict, list))]
    if isinstance(params.get("gains"), dict):
        lines += ["", f"The gains of the `{params.get('preset', '')}` preset are in `{RUN_FILE}`."]
    lines += ["", "## Metrics (scenario time)", "", "```", format_metrics(metrics), "```", ""]
    pieces = segment_metrics(log) if len(log) else []
    if len(pieces) > 1:
        # a guard's reason may hold "|" (|U_z|), which would end a markdown cell
        causes = ["start", *(c.replace("|", "\\|") for c in switch_causes(log, params.get("guard_fallbacks") or ()))]
        lines += ["## Per law (each segment of scenario time its law flew)", "",
                  "| law | from [s] | to [s] | why | " + " | ".join(_COMPARE_KEYS) + " |",
                  "|" + "---|" * (len(_COMPARE_KEYS) + 4)]
        lines += [f"| {part.law} | {part.t_from:.2f} | {part.t_to:.2f} | {cause} | "
                  + " | ".join(format_value(m.get(k)) for k in _COMPARE_KEYS) + " |"
                  for (part, m), cause in zip(pieces, causes)]
        lines += ["", "The figures mark each change of law with a dotted line.", ""]
    cells = thesis_cells(scenario, law)
    if cells:
        lines += ["## Beside the thesis (Table IV.2)", "", "| metric | ours | thesis |",
                  "|---|---|---|"]
        lines += [f"| {k} | {format_value(metrics[k])} | {format_value(cells.get(k))} |" for k in HEADLINE_KEYS]
        lines += [""] + [f"- thesis cell inconsistent: {p}"
                         for p in thesis_cell_problems(cells, load_scenario(scenario))]
        lines += ["", WHY_NUMBERS_DIFFER, ""]
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures]
    return "\n".join(lines) + "\n"


# --- the report ----------------------------------------------------------------------------

#: The flight's settings that ``metrics.json`` carries beside the metrics (not metrics).
META_KEYS = ("scenario", "laws", "output", "preset", "rate_hz")


def metrics_document(log: FlightLog, metrics: Mapping[str, float]) -> dict[str, Any]:
    """What ``metrics.json`` holds (and ``fcservice sim --json`` prints): the metrics, NaN as
    null, and the flight's scenario, laws, output, preset and rate."""
    return {**jsonable(dict(metrics)), **{k: log.meta.get(k) for k in META_KEYS}}


def write_report(run_dir: Path, log: FlightLog, metrics: Mapping[str, float] | None = None,
                 params: Mapping[str, Any] | None = None) -> Path:
    """Write ``metrics.json``, the figures and ``report.md`` into `run_dir`; return report.md.

    `metrics` defaults to `compute_metrics(log)`; `params` (the run's settings) default to what
    ``run.json`` in `run_dir` holds.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    metrics = dict(compute_metrics(log) if metrics is None else metrics)
    if params is None:
        run_file = run_dir / RUN_FILE
        params = json.loads(run_file.read_text()) if run_file.is_file() else {}
    label = ", ".join(map(str, log.meta.get("laws") or [params.get("law", "flight")]))
    title = f"{params.get('scenario', log.meta.get('scenario') or '')} — {label}"
    takeovers = params.get("guard_fallbacks") or ()
    figures = [plot_responses({label: log}, run_dir / "responses.png", title=title, takeovers=takeovers)]
    if np.isfinite(log.u).any():  # none when the autopilot's own controller flew (the baseline)
        figures.append(plot_controls({label: log}, run_dir / "controls.png", title=title, takeovers=takeovers))
    if np.isfinite(log.y_ref[:, :3]).all() and len(log):
        figures.append(plot_trajectory_3d({label: log}, run_dir / "trajectory.png", title=title))
    (run_dir / METRICS_FILE).write_text(
        json.dumps(metrics_document(log, metrics), indent=2, allow_nan=False))
    report = run_dir / REPORT_FILE
    report.write_text(_markdown(log, metrics, params, figures))
    return report


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", metavar="RUN", nargs="+", type=Path,
                        help="a run folder (from sim or demo) or a .tlog; several are compared")
    parser.add_argument("--json", action="store_true",
                        help="print the metrics as JSON (one object per run, keyed by RUN)")


def run_label(log: FlightLog, params: Mapping[str, Any], path: Path) -> str:
    """How a run is named in a comparison: scenario / laws flown (output), then its path."""
    scenario = params.get("scenario", log.meta.get("scenario")) or "hold"
    laws = " → ".join(map(str, log.meta.get("laws") or [params.get("law", "?")]))
    output = log.meta.get("output")
    return f"{scenario} / {laws}" + (f" ({output})" if output else "") + f" — {path}"


def run(args: argparse.Namespace) -> int:
    rows: dict[str, dict[str, Any]] = {}  # by path (--json)
    labelled: dict[str, dict[str, Any]] = {}  # by scenario / laws and path (the table)
    for path in args.runs:
        if (path / "campaign.json").is_file():   # a campaign folder: its own summary and figures
            from fcservice.campaign.command import report_folder
            report_folder(path)
            continue
        log, params, out_dir = load_run(path)
        metrics = compute_metrics(log)
        report = write_report(out_dir, log, metrics, params)
        rows[str(path)] = labelled[run_label(log, params, path)] = metrics
        if not args.json:
            print(f"{path}: report {report}")
            print(format_metrics(metrics))
    if args.json:
        print(json.dumps({k: jsonable(v) for k, v in rows.items()}, allow_nan=False))
    elif len(rows) > 1:
        print(format_comparison(labelled))
    return 0
