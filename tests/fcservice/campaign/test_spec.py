"""Campaign files: sampling reproducible from (campaign, index, seed); one-line errors naming the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fcservice.campaign.spec import CampaignError, load_campaign, parse_campaign
from plant.scenario import load_scenario

BASE = {"laws": ["pid"], "scenarios": ["iv-hover"], "samples": 16, "seed": 5,
        "vehicle": {"mass": {"factor": [0.7, 1.3]}}, "wind": {"w20": {"uniform": [0.0, 6.0]}},
        "fault": {"kind": "loss", "rotor": {"integers": [1, 4]}, "loss": 0.3, "t_from": {"uniform": [1.0, 5.0]}}}


def test_the_shipped_campaign_loads() -> None:
    campaign = load_campaign("robustness")
    assert campaign.samples == 1000 and len(campaign.laws) == 8 and campaign.fault == "loss"


@pytest.mark.parametrize("sampling", ["sobol", "lhs", "random"])
def test_a_run_is_fixed_by_campaign_index_and_seed(sampling: str) -> None:
    campaign = parse_campaign({**BASE, "sampling": sampling}, "a.toml")
    again = parse_campaign({**BASE, "sampling": sampling}, "a.toml")
    other = parse_campaign({**BASE, "sampling": sampling, "seed": 6}, "a.toml")
    scenario = load_scenario("iv-hover")
    assert campaign.run(scenario, "nominal", 7) == again.run(scenario, "nominal", 7)
    assert campaign.run(scenario, "nominal", 7) != other.run(scenario, "nominal", 7)
    points = campaign.points()
    assert points.shape == (16, len(campaign.sampled)) and ((0 <= points) & (points < 1)).all()
    masses = [campaign.run(scenario, "nominal", i).world.params.mass for i in range(16)]
    assert 0.7 * 0.65 <= min(masses) < max(masses) <= 1.3 * 0.65
    rotors = {campaign.run(scenario, "nominal", i).world.scenario.changes[-1].rotor for i in range(16)}
    assert rotors <= {1, 2, 3, 4} and len(rotors) > 1
    assert len({campaign.run_seed(i) for i in range(16)}) == 16


@pytest.mark.parametrize("change, field", [
    ({"laws": ["pdi"]}, "laws"),
    ({"scenarios": ["iii-step"]}, "scenarios"),
    ({"vehicle": {"mass": {"unifrom": [0.7, 1.3]}}}, "vehicle.mass"),
    ({"vehicle": {"mass": {"factor": [1.3, 0.7]}}}, "vehicle.mass.factor"),
    ({"vehicle": {"masss": 1.0}}, "masss"),
    ({"fault": {"kind": "loss", "rotor": 5}}, "fault.rotor"),
    ({"fault": {"kind": "explode"}}, "fault.kind"),
    ({"fault": {"kind": "loss", "loss": {"uniform": [0.2, 1.5]}}}, "fault.loss"),
    ({"samples": 0}, "samples"),
    ({"sampling": "halton"}, "sampling"),
    ({"sensors": {"delay": {"uniform": [0, 2]}}}, "sensors.delay"),
    ({"speed": 3}, "speed"),
])
def test_a_bad_field_is_one_line_naming_it(change: dict, field: str) -> None:
    with pytest.raises(CampaignError) as error:
        parse_campaign({**BASE, **change}, "bad.toml")
    message = str(error.value)
    assert "\n" not in message and field in message and message.startswith("bad.toml")


def test_the_command_exits_2_with_one_line_for_a_bad_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('laws = ["pid"]\nscenarios = ["iv-hover"]\n[wind]\nw20 = { uniform = [5, 1] }\n')
    done = subprocess.run([sys.executable, "-m", "fcservice", "campaign", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "wind.w20" in done.stderr
    assert "Traceback" not in done.stderr
