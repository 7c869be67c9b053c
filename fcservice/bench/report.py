"""`fcservice bench` as a whole: every section run, the figures checked against their targets,
the markdown table, the command line."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import sys
import time
from typing import Any

import numpy as np

from fcservice.bench.common import (
    RATE_HZ,
    SCENARIO,
    TARGETS,
    BenchSettings,
    progress,
)
from fcservice.bench.floors import peers, startup, transport_floor
from fcservice.bench.kernels import batch_step, control_step, fractional_operators, in_process, physics_step
from fcservice.bench.mavlink import over_mavlink
from fcservice.errors import UserError

# ---------------------------------------------------------------------- the whole run


def campaign(settings: BenchSettings) -> tuple[dict[str, Any] | None, str | None]:
    """The campaign section (`fcservice.campaign.bench`), or None and why."""
    from fcservice.campaign.command import require_extra

    try:
        require_extra()
    except UserError as exc:
        return None, str(exc)
    from fcservice.campaign.bench import campaign_section

    return campaign_section(settings.quick, progress), None


def _meta(settings: BenchSettings) -> dict[str, Any]:
    return {
        "quick": settings.quick,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores ({platform.processor() or 'unknown cpu'})",
        "load_average": list(os.getloadavg()),
        "scenario": SCENARIO,
        "rate_hz": RATE_HZ,
        "memory_flight_s": None if settings.quick else settings.memory_flight,
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def measure(settings: BenchSettings) -> dict[str, Any]:
    """Every figure of issue 7 (or None with a reason); `profile` holds the cProfile lines."""
    result: dict[str, Any] = {"meta": _meta(settings), "targets": {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()}}
    unavailable: dict[str, str] = {}
    result["control_step_us"] = control_step(settings)
    result["batch_ns_per_run_step"] = batch_step(settings)
    result["fractional_us"] = fractional_operators(settings)
    result["physics_step_us"] = physics_step(settings)
    figures, profile = in_process(settings)
    result.update(figures)
    result["startup_s"] = startup()
    result.update(transport_floor(settings))
    if settings.mavlink:
        figures, missing = over_mavlink(settings)
        result.update(figures)
        unavailable.update(missing)
        service_rss = result.pop("rss_service_mb", None)
        if service_rss is not None:
            result["rss_growth_mb"]["service_realtime"] = service_rss["end"] - service_rss["after_start"]
        else:
            result["rss_growth_mb"]["service_realtime"] = None
            unavailable["rss_growth_mb.service_realtime"] = "the real-time flight did not run long enough"
    else:
        reason = "not run with --quick (each MAVLink flight takes minutes here)"
        for key in (
            "lockstep_realtime_factor",
            "lockstep_round_trip_ms",
            "lockstep_period_split_ms",
            "loop_jitter_ms",
            "latency_ms",
            "cpu_percent",
            "cpu_us_per_period",
            "latency_split_ms",
            "mavlink_scenario_attempts",
        ):
            result[key] = None
            unavailable[key] = reason
        result["rss_growth_mb"]["service_realtime"] = None
        unavailable["rss_growth_mb.service_realtime"] = reason
    result["campaign"], reason = campaign(settings)
    if reason is not None:
        unavailable["campaign"] = reason
    result["peers"], reason = peers(settings, result)
    if reason is not None:
        unavailable["peers"] = reason
    _drop_non_finite(result, unavailable)
    result["unavailable"] = unavailable
    result["profile"] = profile
    return result


def _drop_non_finite(tree: dict[str, Any], unavailable: dict[str, str], prefix: str = "") -> None:
    """A figure that came out NaN or infinite (no samples) becomes None with that reason."""
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else key
        if path in ("meta", "targets", "profile", "mavlink_notes"):
            continue
        if isinstance(value, dict):
            _drop_non_finite(value, unavailable, path)
        elif isinstance(value, float) and not math.isfinite(value):
            tree[key] = None
            unavailable[path] = "the measurement gave no finite value (no samples)"


def _leaves(value: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(value, dict):
        return [leaf for key, sub in value.items() for leaf in _leaves(sub, f"{prefix}.{key}" if prefix else key)]
    return [(prefix, value)]


def _target_for(path: str) -> tuple[str, float] | None:
    for pattern, target in TARGETS.items():
        if re.fullmatch(pattern.replace(".", r"\.").replace("*", r"[^.]+"), path):
            return target
    return None


def format_markdown(result: dict[str, Any]) -> str:
    """The figures as one markdown table (figure, value, target, met)."""
    lines = ["| figure | value | target | met |", "|---|---:|---|---|"]
    skip = {"meta", "targets", "unavailable", "profile", "mavlink_notes"}
    for key, value in result.items():
        if key in skip:
            continue
        for path, leaf in _leaves(value, key):
            target = _target_for(path)
            if leaf is None:
                reason = result["unavailable"].get(path) or next(
                    (r for k, r in result["unavailable"].items() if path.startswith(k)), ""
                )
                lines.append(f"| {path} | n/a | {'' if target is None else f'{target[0]} {target[1]:g}'} | {reason} |")
                continue
            met = ""
            if target is not None:
                op, bound = target
                ok = leaf <= bound if op == "<=" else leaf >= bound
                ratio = (bound / leaf if op == "<=" else leaf / bound) if leaf else math.inf
                met = f"{'yes' if ok else 'no'} ({ratio:.2g}x)"
            lines.append(f"| {path} | {leaf:.4g} | {'' if target is None else f'{target[0]} {target[1]:g}'} | {met} |")
    meta = result["meta"]
    for flight, note in result.get("mavlink_notes", {}).items():
        lines.append(f"\n{flight}: {note}")
    lines.append("")
    lines.append(
        f"{meta['machine']}, Python {meta['python']}, numpy {meta['numpy']}, load {meta['load_average']}, "
        f"{meta['utc']}{' (--quick)' if meta['quick'] else ''}"
    )
    return "\n".join(lines)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick", action="store_true", help="short runs, no MAVLink flights (the CI smoke; well under a minute)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument(
        "--profile", action="store_true", help="also print the cProfile of a 1 s in-process run to stderr"
    )
    parser.add_argument(
        "--memory-minutes",
        type=float,
        default=10.0,
        metavar="M",
        help="length of the 250 Hz real-time flight that also measures the service's memory (default 10)",
    )
    parser.add_argument(
        "--section",
        choices=("all", "campaign"),
        default="all",
        help="campaign: only the campaign section (batched runs, Dask workers)",
    )


def run(args: argparse.Namespace) -> int:
    if not args.memory_minutes > 0:
        raise UserError(f"--memory-minutes must be > 0, got {args.memory_minutes:g}")
    settings = BenchSettings(quick=args.quick, memory_minutes=args.memory_minutes)
    if args.section == "campaign":
        figures, reason = campaign(settings)
        if reason is not None:
            raise UserError(reason)
        result = {
            "meta": _meta(settings),
            "targets": {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()},
            "campaign": figures,
            "unavailable": {},
            "profile": [],
        }
        _drop_non_finite(result, result["unavailable"])
    else:
        result = measure(settings)
    if args.profile:
        print("\n".join(result["profile"]), file=sys.stderr)
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(format_markdown(result))
    return 0
