"""The Dask engine on a real scheduler with two real worker processes, one killed mid-campaign."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from fcservice.campaign.engine import CHUNKS_DIR, chunks, fly
from fcservice.campaign.spec import parse_campaign

CAMPAIGN = {"name": "kill", "laws": ["pid"], "scenarios": ["iv-hover"], "samples": 8, "chunk": 1,
            "seed": 3, "duration": 1.0, "vehicle": {"mass": {"factor": [0.8, 1.2]}},
            "sensors": {"position_noise": {"uniform": [0.0, 0.01]}}}


def _start(arguments: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *arguments], stdout=log.open("w"), stderr=subprocess.STDOUT,
                            env={**os.environ}, start_new_session=True)


def _wait_for(path: Path, seconds: float = 120.0) -> dict:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if path.is_file() and path.stat().st_size:
            try:
                return json.loads(path.read_text())
            except json.JSONDecodeError:
                pass
        time.sleep(0.2)
    raise TimeoutError(f"{path} never appeared")


@pytest.mark.e2e
@pytest.mark.timeout(900)
def test_a_killed_worker_s_chunks_are_rerun_and_every_row_is_there_exactly_once(tmp_path: Path) -> None:
    scheduler_file = tmp_path / "scheduler.json"
    processes = [_start(["distributed.cli.dask_scheduler", "--port", "0", "--dashboard-address", ":0",
                         "--scheduler-file", str(scheduler_file)], tmp_path / "scheduler.log")]
    try:
        address = _wait_for(scheduler_file)["address"]
        workers = [_start(["distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                           "--name", f"w{i}"], tmp_path / f"worker{i}.log") for i in range(2)]
        processes += workers
        campaign = parse_campaign(CAMPAIGN, "kill.toml")
        folder = tmp_path / "campaign"
        killed: list[int] = []

        def kill_one(runs: int, failures: int) -> None:
            if not killed:   # after the first chunk: the others are queued or running on both workers
                os.killpg(workers[0].pid, signal.SIGKILL)
                killed.append(workers[0].wait(timeout=60))

        path = fly(campaign, folder, scheduler=address, progress=kill_one)
        assert killed == [-signal.SIGKILL]
        table = pq.read_table(path)
        indices = table.column("index").to_pylist()
        assert sorted(indices) == list(range(8))          # every row, exactly once
        assert len(list((folder / CHUNKS_DIR).glob("*.parquet"))) == len(chunks(campaign))

        # resumable: a finished chunk is kept, a missing one alone is flown again
        kept = {p.name: p.stat().st_mtime_ns for p in (folder / CHUNKS_DIR).glob("*.parquet")}
        missing = sorted(kept)[3]
        (folder / CHUNKS_DIR / missing).unlink()
        again = pq.read_table(fly(campaign, folder, scheduler=address))
        assert again.column("index").to_pylist() == indices
        assert np.array_equal(again.column("rmse_position").to_numpy(), table.column("rmse_position").to_numpy())
        for name, stamp in kept.items():
            if name != missing:
                assert (folder / CHUNKS_DIR / name).stat().st_mtime_ns == stamp
    finally:
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
                process.wait(timeout=30)
