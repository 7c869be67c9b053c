"""A campaign folder's report: intervals, summary, figures, worst runs re-simulated from their seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fcservice.campaign.engine import chunks, collect, run_chunk
from fcservice.campaign.flight import fly_chunk
from fcservice.campaign.results import (CAMPAIGN_FILE, bootstrap_interval, campaign_of, read_runs,
                                        summarise, wilson_interval, worst_runs)
from fcservice.cli import main
from plant.scenario import load_scenario

FILE = """name = "tiny"
laws = ["pid", "bc"]
scenarios = ["iv-hover"]
samples = 4
chunk = 2
seed = 9
duration = 1.5
[vehicle]
mass = { factor = [0.8, 1.2] }
[sensors]
position_noise = { uniform = [0.0, 0.02] }
[fault]
kind = "loss"
rotor = { integers = [1, 4] }
loss = { uniform = [0.0, 1.0] }
t_from = 0.5
"""


def test_wilson_and_bootstrap_intervals() -> None:
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-3) and high == pytest.approx(0.9433, abs=1e-3)
    assert wilson_interval(0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0, abs=1e-12)
    values = np.random.default_rng(0).normal(1.0, 0.1, 400)
    low, high = bootstrap_interval(values, np.mean)
    assert low < values.mean() < high and high - low < 0.05


def test_a_campaign_folder_reports_and_its_worst_runs_fly_again_the_same(tmp_path: Path) -> None:
    source = tmp_path / "tiny.toml"
    source.write_text(FILE)
    folder = tmp_path / "campaign"
    folder.mkdir()
    (folder / CAMPAIGN_FILE).write_text(json.dumps({"file": str(source)}))
    campaign = campaign_of(folder)
    for chunk in chunks(campaign):   # the Dask task, here in process
        run_chunk(campaign, chunk, str(folder))
    collect(campaign, folder)
    table = read_runs(folder / "runs.parquet")
    assert table["law"].tolist() == ["pid"] * 4 + ["bc"] * 4
    rows = summarise(table)
    assert [r["runs"] for r in rows] == [4, 4]
    for row in rows:
        ok = (~table["diverged"][table["law"] == row["law"]]).sum()
        assert row["success_rate"] == ok / 4 and row["success_low"] <= row["success_rate"] <= row["success_high"]
    # the worst run of each law, re-simulated alone from (campaign, index, seed), is the same flight
    scenario = load_scenario("iv-hover")
    for worst in worst_runs(table):
        spec = campaign.run(scenario, worst["vehicle"], int(worst["index"]))
        assert spec.seed == worst["seed"]
        again = fly_chunk(scenario, worst["law"], [spec], duration=campaign.duration)
        assert again.metrics["samples"][0] == worst["samples"]
        assert again.metrics["rmse_position"][0] == pytest.approx(worst["rmse_position"], abs=1e-9)
    assert main(["report", str(folder)]) == 0
    for name in ("report.md", "summary.json", "figures/rmse_cdf.png", "figures/rmse_box.png",
                 "figures/failure_vs_parameter.png", "figures/worst_runs.png"):
        assert (folder / name).is_file(), name
