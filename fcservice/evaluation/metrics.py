"""Tracking metrics of a flight (scenarios.md, "Metrics"; thesis IV.6).

One function, `compute_metrics`, turns a `FlightLog` — from an in-process run or read back from
a MAVLink ``.tlog`` — into a flat dict of numbers, so the same numbers go to ``metrics.json``,
the evaluation CSV and the report tables. Every metric is over scenario time [0, T), T the
scenario's duration (`within_scenario`): an in-process run samples t = k/rate < T, and a
MAVLink flight's tick at t = T, where a reference may end and jump (iv-eight's x at
t_to = 60 s), is not part of the scenario, so both give the same samples. `segments` splits a
flight where the law changed (a ground station's switch, the guard's take-over) and
`segment_metrics` gives each piece its own metrics. Keys:

``rmse_<axis>``, ``maxae_<axis>``
    J_i = sqrt(mean((y_d,i − y_i)²)) and max |y_d,i − y_i| for each axis of `AXES` (IV.6).
``rmse_position`` = J_x + J_y + J_z, ``rmse_rotation`` = J_φ + J_θ + J_ψ (IV.6);
``maxae_position``, ``maxae_rotation``: the same sums of the per-axis MaxAE (ours: the thesis
    does not define how its MaxAE is summed).
``rmse_position_euclidean``
    sqrt(mean(‖p_d − p‖²)), the distance users compare on (the one name of it).
``effort_rms_<axis>``
    RMS of U_i (N, or N m for ψ).
``chattering_<axis>``
    Σ|ΔU_i| / T: the total variation of U_i per second of flight (N/s). It does not depend on
    the sampling rate for a smooth U, and grows with every sign flip of a switching law.
``saturation_pct``
    share of samples (%) in which the tilt, the thrust or a rotor was clipped.
``diverged``
    a bool: true if the flight stayed outside the envelope (`DIVERGED_POSITION_ERROR`,
    `DIVERGED_ATTITUDE_ERROR`) for `DIVERGED_HOLD_TIME` or more, produced a non-finite state,
    or was cut short for either reason (``meta["diverged"]``). The hold time keeps a
    large but recovering overshoot (a 1 rad square-wave edge on the rig) from counting.
``flight_time`` [s], ``samples`` (an int), ``compute_time_mean_ms``, ``compute_time_max_ms``.

Angle errors are wrapped to (−π, π] so a yaw of π − ε against −π + ε counts as 2ε. An axis
whose reference is not finite (the position of the attitude rig) has NaN metrics and is left
out of the sums.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fcservice.flightlog import FlightLog, controller_name
from plant.frames import wrap_angle
from plant.scenario import ScenarioError, load_scenario

__all__ = [
    "AXES",
    "DIVERGED_POSITION_ERROR",
    "DIVERGED_ATTITUDE_ERROR",
    "DIVERGED_HOLD_TIME",
    "outside_envelope",
    "HEADLINE_KEYS",
    "compute_metrics",
    "scenario_end",
    "within_scenario",
    "Segment",
    "segments",
    "segment_metrics",
    "switch_causes",
    "tracking_errors",
    "wrapped_errors",
    "jsonable",
]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
_POSITION = slice(0, 3)
_ATTITUDE = slice(3, 6)

#: A position error beyond this [m] means the controller lost the vehicle.
DIVERGED_POSITION_ERROR = 10.0
#: An attitude error beyond this [rad] (90°) means the vehicle flipped or spun away.
DIVERGED_ATTITUDE_ERROR = math.pi / 2
#: ... when it lasts this long [s].
DIVERGED_HOLD_TIME = 1.0

#: The four numbers of the thesis's Table IV.2, in its order.
HEADLINE_KEYS = ("rmse_rotation", "rmse_position", "maxae_rotation", "maxae_position")


def wrapped_errors(y_ref: np.ndarray, y: np.ndarray) -> np.ndarray:
    """e = y_d − y over (…, 6), with the attitude errors wrapped to (−π, π]."""
    errors = np.asarray(y_ref, dtype=float) - np.asarray(y, dtype=float)
    errors[..., _ATTITUDE] = wrap_angle(errors[..., _ATTITUDE])
    return errors


def tracking_errors(log: FlightLog) -> np.ndarray:
    """e = y_d − y, (N, 6), with the attitude errors wrapped to (−π, π]."""
    return wrapped_errors(log.y_ref, log.y)


def _axis_or_nan(values: np.ndarray, reduce: Any) -> np.ndarray:
    """Reduce each column over time; NaN for a column that holds no finite value."""
    out = np.full(values.shape[1], np.nan)
    for k in range(values.shape[1]):
        column = values[:, k]
        finite = column[np.isfinite(column)]
        if finite.size:
            out[k] = reduce(finite)
    return out


def _sum_finite(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.sum()) if finite.size else math.nan


def outside_envelope(errors: np.ndarray) -> np.ndarray:
    """Per sample (…, 6 errors → …): a position or attitude error beyond the envelope.
    NaN errors (axes that were not tracked) count as inside."""
    magnitude = np.nan_to_num(np.abs(errors), nan=0.0)
    return ((magnitude[..., _POSITION] > DIVERGED_POSITION_ERROR).any(axis=-1)
            | (magnitude[..., _ATTITUDE] > DIVERGED_ATTITUDE_ERROR).any(axis=-1))


def _longest_true_span(t: np.ndarray, flags: np.ndarray) -> float:
    """Longest time [s] over which `flags` stays true (sample to sample)."""
    longest, start = 0.0, None
    for k in range(len(flags)):
        if flags[k] and start is None:
            start = t[k]
        elif not flags[k] and start is not None:
            longest, start = max(longest, float(t[k] - start)), None
    if start is not None:
        longest = max(longest, float(t[-1] - start))
    return longest


def _diverged(log: FlightLog, errors: np.ndarray) -> bool:
    if bool(log.meta.get("diverged", False)):
        return True
    if not np.all(np.isfinite(np.asarray(log.y, dtype=float))):
        return True
    flags = outside_envelope(errors)
    return bool(flags.any()) and _longest_true_span(np.asarray(log.t), flags) >= DIVERGED_HOLD_TIME


def scenario_end(log: FlightLog) -> float:
    """T of the flight's scenario time [0, T): the scenario's duration; +inf for a hold or a
    scenario not in the catalogue (a flight cut short by ``--duration`` ends before it)."""
    name = log.meta.get("scenario")
    if not name:
        return math.inf
    try:
        return load_scenario(name).duration
    except ScenarioError:
        return math.inf


def within_scenario(log: FlightLog) -> FlightLog:
    """The samples of scenario time [0, T) (`scenario_end`)."""
    return log.between(0.0, scenario_end(log))


@dataclass(frozen=True)
class Segment:
    """A stretch of the flight flown by one law: samples [start, stop), times [t_from, t_to)."""

    law: str
    start: int
    stop: int
    t_from: float
    t_to: float


def segments(log: FlightLog) -> list[Segment]:
    """The flight cut where the law changed, in order (one segment when it never did)."""
    ids = np.asarray(log.law, dtype=int)
    if ids.size == 0:
        return []
    cuts = [0, *(np.flatnonzero(np.diff(ids)) + 1).tolist(), ids.size]
    t = np.asarray(log.t, dtype=float)
    period = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return [Segment(controller_name(int(ids[a])), a, b, float(t[a]),
                    float(t[b]) if b < t.size else float(t[-1]) + period)
            for a, b in zip(cuts[:-1], cuts[1:])]


def switch_causes(log: FlightLog, takeovers: Sequence[Mapping[str, Any]] = ()) -> list[str]:
    """Why each segment after the first began: "guard: <reason>" for a take-over of the guard
    (`takeovers`: run.json's ``guard_fallbacks``, in order, each naming the diverged ``law``
    and its ``fallback``), "switched" for any other change (a ground station's PARAM_SET)."""
    pending = list(takeovers)
    causes = []
    parts = segments(log)
    for before, part in zip(parts, parts[1:]):
        match = next((r for r in pending if r.get("law") == before.law and r.get("fallback") == part.law), None)
        if match is not None:
            pending.remove(match)
            causes.append(f"guard: {match.get('reason', 'diverged')}")
        else:
            causes.append("switched")
    return causes


def segment_metrics(log: FlightLog) -> list[tuple[Segment, dict[str, Any]]]:
    """Each law's segment of scenario time [0, T) with its own metrics."""
    log = within_scenario(log)
    return [(segment, compute_metrics(log.between(segment.t_from, segment.t_to)))
            for segment in segments(log)]


def compute_metrics(log: FlightLog) -> dict[str, Any]:
    """The metrics of scenarios.md over scenario time [0, T) (the module docstring lists them)."""
    log = within_scenario(log)
    if len(log) == 0:
        raise ValueError("cannot compute metrics of an empty flight log")
    errors = tracking_errors(log)
    rmse = _axis_or_nan(errors, lambda e: math.sqrt(float(np.mean(e * e))))
    maxae = _axis_or_nan(errors, lambda e: float(np.max(np.abs(e))))

    u = np.asarray(log.u, dtype=float)
    t = np.asarray(log.t, dtype=float)
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    effort = _axis_or_nan(u, lambda v: math.sqrt(float(np.mean(v * v))))
    variation = _axis_or_nan(np.diff(u, axis=0), lambda d: float(np.sum(np.abs(d))))
    chattering = variation / duration if duration > 0 else np.full(len(AXES), np.nan)

    position_errors = errors[:, _POSITION]
    finite_rows = np.all(np.isfinite(position_errors), axis=1)
    euclidean = (math.sqrt(float(np.mean(np.sum(position_errors[finite_rows] ** 2, axis=1))))
                 if finite_rows.any() else math.nan)

    compute_ms = np.asarray(log.compute_time, dtype=float) * 1e3
    metrics: dict[str, Any] = {
        "rmse_position": _sum_finite(rmse[_POSITION]),
        "rmse_rotation": _sum_finite(rmse[_ATTITUDE]),
        "maxae_position": _sum_finite(maxae[_POSITION]),
        "maxae_rotation": _sum_finite(maxae[_ATTITUDE]),
        "rmse_position_euclidean": euclidean,
        "saturation_pct": 100.0 * float(np.mean(np.asarray(log.clipped, dtype=bool))),
        "diverged": _diverged(log, errors),
        "flight_time": duration,
        "samples": len(log),
        "compute_time_mean_ms": float(np.nanmean(compute_ms)) if np.isfinite(compute_ms).any() else math.nan,
        "compute_time_max_ms": float(np.nanmax(compute_ms)) if np.isfinite(compute_ms).any() else math.nan,
    }
    for name, values in (("rmse", rmse), ("maxae", maxae), ("effort_rms", effort),
                         ("chattering", chattering)):
        for axis, value in zip(AXES, values):
            metrics[f"{name}_{axis}"] = float(value)
    return metrics


def jsonable(value: Any) -> Any:
    """`value` for strict JSON (``json.dumps(allow_nan=False)``): NaN/Inf as None at any depth
    of dicts, lists and tuples, numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {key: jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
