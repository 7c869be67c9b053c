"""The campaign section of `fcservice bench`: what a batched run-step costs and how chunks scale.

- ``run_step_us`` {law: {runs: µs}}: wall time per run and control step of `fly_chunk`'s loop
  (controller, setpoints, plant, sensors, guards, metrics; the chunk's set-up left out) at
  10², 10³ and 10⁴ runs (20 and 100 with ``--quick``) with the shipped campaign's full
  uncertainty; ``cpu_step_us`` the same in process CPU time (what the figure would be on an
  idle core: on a machine shared by others the wall time counts their share too).
- ``workers`` {1, 2: s, speedup}: the same campaign slice flown on a local Dask cluster of one
  and of two worker processes (cluster start-up included: what a user waits for).
- ``projection``: a measured slice of the issue's 8 000 sixty-second iv-circle runs (8 laws ×
  1 000 samples of `robustness.toml`) on two workers, and the wall time of the whole campaign
  projected from it (runs are independent; the projection is linear in runs).

Every figure has the 1-minute load average of the machine when it was taken beside it
(``load``: the same keys), because the machine may be shared.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fcservice.campaign.engine import chunk_rows, chunks, fly
from fcservice.campaign.spec import Campaign, load_campaign

__all__ = ["campaign_section"]

FULL_SAMPLES = 1000   # the campaign: 8 laws × 1 000 samples × 60 s


def _campaign(**changes: Any) -> Campaign:
    return dataclasses.replace(load_campaign("robustness"), _points={}, **changes)


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def run_step_us(sizes: tuple[int, ...], duration: float, progress: Callable[[str], None]) -> dict[str, Any]:
    """Wall and CPU µs per run and control step of each law's control loop at each of `sizes` runs."""
    wall: dict[str, dict[str, float]] = {}
    cpu: dict[str, dict[str, float]] = {}
    load: dict[str, dict[str, float]] = {}
    for law in _campaign().laws:
        wall[law], cpu[law], load[law] = {}, {}, {}
        for runs in sizes:
            campaign = _campaign(samples=runs, chunk=runs, duration=duration)
            chunk = dataclasses.replace(chunks(campaign)[0], law=law)
            chunk_rows(campaign, dataclasses.replace(chunk, stop=2))   # warm: the law's kernels loaded
            load[law][str(runs)] = _load()
            _, result = chunk_rows(campaign, chunk)
            run_steps = runs * result.loop_steps
            wall[law][str(runs)] = 1e6 * result.loop_wall_s / run_steps
            cpu[law][str(runs)] = 1e6 * result.loop_cpu_s / run_steps
            progress(f"campaign run-step {law}: {wall[law][str(runs)]:.2f} µs wall, "
                     f"{cpu[law][str(runs)]:.2f} µs CPU at {runs} runs (load {load[law][str(runs)]})")
    return {"run_step_us": wall, "cpu_step_us": cpu, "run_step_load": load}


def workers_scaling(samples: int, duration: float, progress: Callable[[str], None]) -> dict[str, Any]:
    """The same slice (two laws, `samples` runs each, two chunks per law) on 1 and on 2 workers."""
    campaign = _campaign(laws=("pid", "nnfobc"), samples=samples, chunk=max(samples // 2, 1), duration=duration)
    out: dict[str, Any] = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as folder:
            out[f"load_{workers}"] = _load()
            started = time.perf_counter()
            fly(campaign, Path(folder), workers=workers, stream=_Quiet())
            out[f"wall_s_{workers}"] = time.perf_counter() - started
        progress(f"campaign slice on {workers} worker(s): {out[f'wall_s_{workers}']:.1f} s "
                 f"(load {out[f'load_{workers}']})")
    out["speedup"] = out["wall_s_1"] / out["wall_s_2"]
    return out


def projection(samples: int, progress: Callable[[str], None]) -> dict[str, Any]:
    """`samples` of each law of the issue's campaign flown on two workers, projected to 1 000."""
    campaign = _campaign(samples=samples, chunk=samples)
    with tempfile.TemporaryDirectory() as folder:
        load = _load()
        started = time.perf_counter()
        fly(campaign, Path(folder), workers=2, stream=_Quiet())
        wall = time.perf_counter() - started
    runs = samples * len(campaign.laws)
    flown = runs * (campaign.duration or 60.0)
    out = {"runs": runs, "wall_s": wall, "realtime_factor": flown / wall,
           "projected_8000_runs_min": wall * FULL_SAMPLES / samples / 60.0, "load": load,
           "load_after": _load()}
    progress(f"campaign projection: {runs} runs of 60 s in {wall:.0f} s → 8 000 runs in "
             f"{out['projected_8000_runs_min']:.0f} min (load {load} → {out['load_after']})")
    return out


class _Quiet:
    """A stream that drops the progress line (the bench prints its own)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


def campaign_section(quick: bool, progress: Callable[[str], None]) -> dict[str, Any]:
    """Every figure of the campaign section (see the module docstring)."""
    if quick:
        return {**run_step_us((20, 100), 0.2, progress),   # no projection: minutes
                "workers": workers_scaling(8, 0.5, progress)}
    return {**run_step_us((100, 1000, 10_000), 0.2, progress),
            "workers": workers_scaling(100, 10.0, progress),
            "projection": projection(25, progress)}
