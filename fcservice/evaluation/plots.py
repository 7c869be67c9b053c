"""Figures in the manner of the thesis (Figs. III.1–III.10, IV.4–IV.16), from flight logs.

Every function takes ``{label: FlightLog}`` — one run, or several laws flown on one scenario —
and writes one PNG. Only the Agg backend is used (no display needed), and each figure is
closed after saving, so a long evaluation does not accumulate memory.

What happened is drawn, not only what was tracked: a run whose law changed (a ground station's
switch, the guard's take-over, given run.json's record of it) is drawn one colour per law's
segment, with a dotted line and the new law's name at each change (red: "guard → PID"); each run's own φ_d, θ_d (the cascade's, which differ per
law) are dashed in its colour; a control axis is scaled to the flight after its first
second, so a take-off peak of U_z does not flatten the rest — the peak is written in the
panel instead; the 3-D path is large, with few ticks, and a reference that stays at one point
(a hover) is drawn as a star.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from matplotlib.ticker import MaxNLocator  # noqa: E402

from fcservice.evaluation.metrics import segments, switch_causes  # noqa: E402
from fcservice.flightlog import FlightLog  # noqa: E402

__all__ = ["plot_responses", "plot_controls", "plot_trajectory_3d", "tracked_axes", "DPI"]

DPI = 80
_POINT_REFERENCE_M = 0.01  # a reference path shorter than this in every axis is drawn as a point
_LABELS = ("x [m]", "y [m]", "z [m]", "φ [rad]", "θ [rad]", "ψ [rad]")
_U_LABELS = ("U_x [N]", "U_y [N]", "U_z [N]", "U_φ [N]", "U_θ [N]", "U_ψ [N m]")


_ATTITUDE_REFERENCES = (3, 4)  # φ_d, θ_d: the cascade's, one per law
_SETTLE_S = 1.0  # the take-off transient of scenario time that a value axis is not scaled to


def _colours() -> list[str]:
    return plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _traces(logs: Mapping[str, FlightLog]) -> list[tuple[str, FlightLog, slice]]:
    """(label, log, sample range) of each trace: a run, or each law's segment of a run whose
    law changed (labelled "run: law" when several runs are drawn)."""
    traces = []
    for label, log in logs.items():
        parts = segments(log)
        if len(parts) <= 1:
            traces.append((label, log, slice(0, len(log))))
            continue
        for part in parts:
            name = part.law.upper() if len(logs) == 1 else f"{label}: {part.law.upper()}"
            # one sample of overlap, so the trace has no gap at the switch
            traces.append((name, log, slice(part.start, min(part.stop + 1, len(log)))))
    return traces


def _mark_switches(panel: Any, logs: Mapping[str, FlightLog], label_them: bool,
                   takeovers: Sequence[Mapping[str, Any]]) -> None:
    """A dotted line at each change of law (red for the guard's take-over), named by the law
    that takes over."""
    for log in logs.values():
        for part, cause in zip(segments(log)[1:], switch_causes(log, takeovers if len(logs) == 1 else ())):
            guard = cause.startswith("guard")
            panel.axvline(part.t_from, color="tab:red" if guard else "0.35", ls=":", lw=1.0)
            if label_them:
                panel.annotate(("guard → " if guard else "→ ") + part.law.upper(), (part.t_from, 1.0),
                               xycoords=("data", "axes fraction"), xytext=(2, -10), textcoords="offset points",
                               fontsize=7, color="tab:red" if guard else "0.25")


def _scale_to_flight(panel: Any, logs: Mapping[str, FlightLog], k: int, unit: str) -> None:
    """Limits from the samples after the first `_SETTLE_S` of scenario time, where the
    scenario's initial step (a climb, a yaw step) puts the take-off peak; a peak left outside
    is written in the panel."""
    settled = [log.u[log.t >= _SETTLE_S, k] for log in logs.values()]
    values = np.concatenate([v[np.isfinite(v)] for v in settled])
    every = np.concatenate([log.u[:, k][np.isfinite(log.u[:, k])] for log in logs.values()])
    if values.size < 10:
        return
    low, high = float(values.min()), float(values.max())
    pad = 0.1 * max(high - low, 1e-3 * max(abs(high), abs(low), 1e-9))
    low, high = low - pad, high + pad
    panel.set_ylim(low, high)
    outside = [text for text, off in ((f"max {every.max():.3g}", every.max() > high),
                                      (f"min {every.min():.3g}", every.min() < low)) if off]
    if outside:
        panel.text(0.99, 0.03, f"t < {_SETTLE_S:g} s: " + ", ".join(outside) + f" {unit} off scale",
                   transform=panel.transAxes, ha="right", va="bottom", fontsize=6.5, color="0.35")


def tracked_axes(log: FlightLog) -> list[int]:
    """Indices (AXES order) of the axes this flight tracked: those with a finite reference."""
    return [k for k in range(6) if np.isfinite(log.y_ref[:, k]).any()]


def _grid(count: int) -> tuple[int, int]:
    return (count, 1) if count <= 3 else ((count + 1) // 2, 2)


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _axis_panels(axes_idx: list[int]) -> tuple[plt.Figure, np.ndarray, list[tuple[Any, int]]]:
    """A figure with one panel per axis (two columns beyond three) and the (panel, axis) pairs."""
    rows, cols = _grid(len(axes_idx))
    fig, panels = plt.subplots(rows, cols, figsize=(5.0 * cols, 2.0 * rows + 0.6), sharex=True,
                               squeeze=False)
    return fig, panels, list(zip(panels.T.flat if cols == 2 else panels.flat, axes_idx))


def _finish_axis_panels(fig: plt.Figure, panels: np.ndarray, used: int, legend: bool,
                        title: str, path: Path) -> Path:
    for panel in panels.flat[used:]:
        panel.set_visible(False)
    for panel in panels[-1]:
        panel.set_xlabel("t [s]")
    if legend:
        panels.flat[0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_responses(logs: Mapping[str, FlightLog], path: Path, title: str = "",
                   takeovers: Sequence[Mapping[str, Any]] = ()) -> Path:
    """Reference (dashed black) against each run, one panel per tracked axis (Figs. III.1, IV.4).

    Position axes first when the flight is free, so a chapter IV figure shows x, y, z beside
    φ, θ, ψ; the attitude references are the cascade's (II.29).
    """
    first = next(iter(logs.values()))
    axes_idx = tracked_axes(first)
    fig, panels, pairs = _axis_panels(axes_idx)
    colours = _colours()
    traces = _traces(logs)
    for n, (panel, k) in enumerate(pairs):
        for c, (label, log, part) in enumerate(traces):
            panel.plot(log.t[part], log.y[part, k], lw=1.0, color=colours[c % len(colours)], label=label)
        if k in _ATTITUDE_REFERENCES and len(traces) > 1:
            for c, (label, log, part) in enumerate(traces):  # each law's own φ_d, θ_d
                panel.plot(log.t[part], log.y_ref[part, k], "--", lw=0.8, color=colours[c % len(colours)])
        else:
            panel.plot(first.t, first.y_ref[:, k], "k--", lw=0.9, label="reference")
        _mark_switches(panel, logs, label_them=n == 0, takeovers=takeovers)
        panel.set_ylabel(_LABELS[k])
        panel.grid(alpha=0.3)
    return _finish_axis_panels(fig, panels, len(axes_idx), True, title, path)


def plot_controls(logs: Mapping[str, FlightLog], path: Path, title: str = "",
                  takeovers: Sequence[Mapping[str, Any]] = ()) -> Path:
    """The control inputs U_i of each run, one panel per axis that was computed (Figs. III.2, IV.6)."""
    axes_idx = [k for k in range(6) if any(np.isfinite(log.u[:, k]).any() for log in logs.values())]
    fig, panels, pairs = _axis_panels(axes_idx)
    colours = _colours()
    traces = _traces(logs)
    for n, (panel, k) in enumerate(pairs):
        for c, (label, log, part) in enumerate(traces):
            panel.plot(log.t[part], log.u[part, k], lw=0.8, color=colours[c % len(colours)], label=label)
        _mark_switches(panel, logs, label_them=n == 0, takeovers=takeovers)
        _scale_to_flight(panel, logs, k, _U_LABELS[k].split("[")[-1].rstrip("]"))
        panel.set_ylabel(_U_LABELS[k])
        panel.grid(alpha=0.3)
    return _finish_axis_panels(fig, panels, len(axes_idx), len(traces) > 1, title, path)


def plot_trajectory_3d(logs: Mapping[str, FlightLog], path: Path, title: str = "") -> Path:
    """The flown paths in 3D against the reference path (Figs. IV.5, IV.8, IV.11, IV.15)."""
    first = next(iter(logs.values()))
    fig = plt.figure(figsize=(8.5, 7.5))
    ax = fig.add_subplot(projection="3d")
    ref = first.y_ref[:, :3]
    finite = ref[np.all(np.isfinite(ref), axis=1)]
    if finite.size and np.ptp(finite, axis=0).max() < _POINT_REFERENCE_M:
        ax.scatter(*finite[-1], marker="*", s=160, color="k", label="reference", depthshade=False)
    else:
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.9, label="reference")
    colours = _colours()
    for c, (label, log, part) in enumerate(_traces(logs)):
        ax.plot(log.y[part, 0], log.y[part, 1], log.y[part, 2], lw=1.0, color=colours[c % len(colours)],
                label=label)
    for axis, name in ((ax.xaxis, "x [m]"), (ax.yaxis, "y [m]"), (ax.zaxis, "z [m]")):
        axis.set_major_locator(MaxNLocator(5))
        axis.set_label_text(name)
    ax.tick_params(labelsize=8)
    ax.legend(fontsize=8, loc="upper left")
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)
