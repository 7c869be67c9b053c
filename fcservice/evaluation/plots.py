"""Figures in the manner of the thesis (Figs. III.1–III.10, IV.4–IV.16), from flight logs.

Every function takes ``{label: FlightLog}`` — one run, or several laws flown on one scenario —
and writes one PNG. Only the Agg backend is used (no display needed), and each figure is
closed after saving, so a long evaluation does not accumulate memory.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fcservice.flightlog import FlightLog  # noqa: E402

__all__ = ["plot_responses", "plot_controls", "plot_trajectory_3d", "tracked_axes", "DPI"]

DPI = 80
_LABELS = ("x [m]", "y [m]", "z [m]", "φ [rad]", "θ [rad]", "ψ [rad]")
_U_LABELS = ("U_x [N]", "U_y [N]", "U_z [N]", "U_φ [N]", "U_θ [N]", "U_ψ [N m]")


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


def plot_responses(logs: Mapping[str, FlightLog], path: Path, title: str = "") -> Path:
    """Reference (dashed black) against each run, one panel per tracked axis (Figs. III.1, IV.4).

    Position axes first when the flight is free, so a chapter IV figure shows x, y, z beside
    φ, θ, ψ; the attitude references are the cascade's (II.29).
    """
    first = next(iter(logs.values()))
    axes_idx = tracked_axes(first)
    fig, panels, pairs = _axis_panels(axes_idx)
    for panel, k in pairs:
        for label, log in logs.items():
            panel.plot(log.t, log.y[:, k], lw=1.0, label=label)
        panel.plot(first.t, first.y_ref[:, k], "k--", lw=0.9, label="reference")
        panel.set_ylabel(_LABELS[k])
        panel.grid(alpha=0.3)
    return _finish_axis_panels(fig, panels, len(axes_idx), True, title, path)


def plot_controls(logs: Mapping[str, FlightLog], path: Path, title: str = "") -> Path:
    """The control inputs U_i of each run, one panel per axis that was computed (Figs. III.2, IV.6)."""
    first = next(iter(logs.values()))
    axes_idx = [k for k in range(6) if np.isfinite(first.u[:, k]).any()]
    fig, panels, pairs = _axis_panels(axes_idx)
    for panel, k in pairs:
        for label, log in logs.items():
            panel.plot(log.t, log.u[:, k], lw=0.8, label=label)
        panel.set_ylabel(_U_LABELS[k])
        panel.grid(alpha=0.3)
    return _finish_axis_panels(fig, panels, len(axes_idx), len(logs) > 1, title, path)


def plot_trajectory_3d(logs: Mapping[str, FlightLog], path: Path, title: str = "") -> Path:
    """The flown paths in 3D against the reference path (Figs. IV.5, IV.8, IV.11, IV.15)."""
    first = next(iter(logs.values()))
    fig = plt.figure(figsize=(5.5, 4.8))
    ax = fig.add_subplot(projection="3d")
    ref = first.y_ref
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=0.9, label="reference")
    for label, log in logs.items():
        ax.plot(log.y[:, 0], log.y[:, 1], log.y[:, 2], lw=1.0, label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=7, loc="upper left")
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)
