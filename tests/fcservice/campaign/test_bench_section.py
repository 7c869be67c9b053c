"""`fcservice bench --section campaign --quick` measures the batched path and the worker scaling."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fcservice.control.laws import LAWS


@pytest.mark.timeout(900)
def test_the_campaign_section_runs_alone_and_reports_every_law() -> None:
    done = subprocess.run([sys.executable, "-m", "fcservice", "bench", "--section", "campaign", "--quick", "--json"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    figures = json.loads(done.stdout)["campaign"]
    assert set(figures["run_step_us"]) == set(LAWS)
    assert all(value > 0 for value in figures["run_step_us"].values())
    assert figures["workers"]["wall_s_1"] > 0 and figures["workers"]["wall_s_2"] > 0
