"""Running a campaign on Dask: one task per chunk, each chunk's rows kept on disk as it ends.

A chunk is (law, scenario, vehicle, a range of sample indices); its rows go to
``chunks/<chunk id>.parquet`` in the campaign folder, written to a private temporary name and
renamed into place, so a file that exists is a whole chunk. That makes the campaign

- resumable: a chunk whose file exists is not submitted again;
- exactly-once: a chunk is a pure function of (campaign, chunk id), so when Dask re-runs the
  chunk of a worker that died, the rerun writes the same rows under the same name — no row
  lost, none doubled — and a half-written temporary file of the dead worker is never read.

The rows of all chunks, in chunk order, make ``runs.parquet``.
"""

from __future__ import annotations

import math
import os
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from fcservice.campaign.flight import METRIC_KEYS, fly_chunk
from fcservice.campaign.spec import Campaign
from fcservice.errors import UserError
from plant.scenario import load_scenario

__all__ = ["CHUNKS_DIR", "Chunk", "Progress", "RUNS_FILE", "chunk_rows", "chunks", "collect", "fly", "run_chunk"]

RUNS_FILE = "runs.parquet"
CHUNKS_DIR = "chunks"


@dataclass(frozen=True)
class Chunk:
    """Runs `start`..`stop` − 1 of one law × scenario × vehicle cell."""

    law: str
    scenario: str
    vehicle: str
    start: int
    stop: int

    @property
    def id(self) -> str:
        scenario = Path(self.scenario).stem
        return f"{self.law}__{scenario}__{self.vehicle}__{self.start:07d}-{self.stop:07d}"

    @property
    def size(self) -> int:
        return self.stop - self.start


def chunks(campaign: Campaign) -> list[Chunk]:
    """Every chunk of the campaign, in the order of its rows."""
    return [Chunk(law, scenario, vehicle, start, min(start + campaign.chunk, campaign.samples))
            for law in campaign.laws for scenario in campaign.scenarios for vehicle in campaign.vehicles
            for start in range(0, campaign.samples, campaign.chunk)]


def chunk_rows(campaign: Campaign, chunk: Chunk, record: bool = False) -> tuple[dict[str, Any], Any]:
    """Fly `chunk`: its rows as columns (one entry per run) and the `ChunkResult`."""
    scenario = load_scenario(chunk.scenario)
    indices = range(chunk.start, chunk.stop)
    specs = [campaign.run(scenario, chunk.vehicle, i) for i in indices]
    result = fly_chunk(scenario, chunk.law, specs, output=campaign.output, rate_hz=campaign.rate_hz,
                       duration=campaign.duration, record=record)
    sampled = [campaign.values(i) for i in indices]
    columns: dict[str, Any] = {
        "campaign": [campaign.name] * chunk.size, "law": [chunk.law] * chunk.size,
        "scenario": [scenario.name] * chunk.size, "vehicle": [chunk.vehicle] * chunk.size,
        "index": list(indices), "seed": [spec.seed for spec in specs],
    }
    for name in (sampled[0] if sampled else {}):
        columns[name] = [values[name] for values in sampled]
    for name in ("mass", "ixx", "iyy", "izz", "arm_length", "thrust_coefficient", "torque_coefficient",
                 "motor_time_constant", "drag_coefficient"):
        columns[f"params.{name}"] = [getattr(spec.world.params, name) for spec in specs]
    columns["fault"] = [campaign.fault] * chunk.size
    columns["diverged"] = result.metrics["diverged"].astype(bool).tolist()
    columns["divergence"] = [str(v) for v in result.divergence]
    columns["diverged_at"] = result.diverged_at.tolist()
    for key in METRIC_KEYS:
        if key != "diverged":
            columns[key] = result.metrics[key].tolist()
    return columns, result


def run_chunk(campaign: Campaign, chunk: Chunk, folder: str) -> tuple[str, int, int]:
    """The Dask task: fly `chunk`, write its rows atomically; (chunk id, runs, diverged)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns, _ = chunk_rows(campaign, chunk)
    directory = Path(folder) / CHUNKS_DIR
    directory.mkdir(parents=True, exist_ok=True)
    final = directory / f"{chunk.id}.parquet"
    temporary = directory / f".{chunk.id}.{uuid.uuid4().hex}.tmp"
    pq.write_table(pa.table(columns), temporary)
    os.replace(temporary, final)   # atomic: the file is a whole chunk or absent
    return chunk.id, chunk.size, int(sum(columns["diverged"]))


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    minutes, second = divmod(int(round(seconds)), 60)
    return f"{minutes}:{second:02d}"


class Progress:
    """One status line: runs done, rate, ETA and failures so far (redrawn on a terminal)."""

    def __init__(self, total: int, done: int, stream: Any = sys.stderr) -> None:
        self.total, self.done, self.failures = total, done, 0
        self.started, self.first = time.monotonic(), done
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def update(self, runs: int, failures: int) -> None:
        self.done += runs
        self.failures += failures
        elapsed = time.monotonic() - self.started
        flown = self.done - self.first
        rate = flown / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs, "
                f"{self.failures} diverged, {rate:.3g} runs/s, ETA {_duration(eta)}")
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=self.stream, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=self.stream)


def fly(campaign: Campaign, folder: Path, scheduler: str | None = None, workers: int | None = None,
        progress: Callable[[int, int], None] | None = None, stream: Any = sys.stderr) -> Path:
    """Fly every chunk not yet on disk on Dask and write ``runs.parquet``; its path.

    `scheduler`: the address of an existing cluster (``tcp://host:8786``); None starts a
    `LocalCluster` of `workers` single-threaded worker processes (default: one per core).
    """
    from distributed import Client, LocalCluster, as_completed

    folder.mkdir(parents=True, exist_ok=True)
    todo = [c for c in chunks(campaign) if not (folder / CHUNKS_DIR / f"{c.id}.parquet").is_file()]
    total = len(campaign.laws) * len(campaign.scenarios) * len(campaign.vehicles) * campaign.samples
    bar = Progress(total, total - sum(c.size for c in todo), stream)
    if todo:
        cluster = None
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
        try:
            client = Client(cluster if cluster is not None else scheduler, timeout="30s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        try:
            futures = [client.submit(run_chunk, campaign, chunk, str(folder.resolve()), key=f"chunk-{chunk.id}",
                                     pure=False, retries=3) for chunk in todo]
            for future in as_completed(futures):
                _, runs, failures = future.result()
                bar.update(runs, failures)
                if progress is not None:
                    progress(runs, failures)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    bar.close()
    return collect(campaign, folder)


def collect(campaign: Campaign, folder: Path) -> Path:
    """Every chunk's rows, in chunk order, as ``runs.parquet``; its path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(folder / CHUNKS_DIR / f"{c.id}.parquet") for c in chunks(campaign)]
    path = folder / RUNS_FILE
    pq.write_table(pa.concat_tables(tables), path)
    return path
