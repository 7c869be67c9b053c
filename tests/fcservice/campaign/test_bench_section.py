"""`fcservice bench --section campaign --quick` measures the batched path and the worker scaling."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fcservice.campaign.spec import load_campaign


@pytest.mark.timeout(900)
def test_the_campaign_section_runs_alone_and_reports_every_law_of_the_shipped_campaign() -> None:
    done = subprocess.run([sys.executable, "-m", "fcservice", "bench", "--section", "campaign", "--quick", "--json"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    figures = json.loads(done.stdout)["campaign"]
    assert set(figures["run_step_us"]) == set(load_campaign("robustness").laws)  # the 8 laws
    for law, per_size in figures["run_step_us"].items():
        assert set(per_size) == set(figures["cpu_step_us"][law]) == {"20", "100"}
        assert all(value > 0 for value in per_size.values()), law
    assert figures["workers"]["wall_s_1"] > 0 and figures["workers"]["wall_s_2"] > 0
