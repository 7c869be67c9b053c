"""The evaluation matrix: its command writes every file, its claims are checked as measured."""

import csv
import json
import math
import subprocess
import sys

import pytest

from fcservice.errors import UserError
from fcservice.evaluation.matrix import (
    CHAPTER_III_LAWS,
    CLAIMS,
    build_cells,
    evaluate_claims,
    write_results,
)
from fcservice.control.laws import LAWS
from fcservice.evaluation.metrics import AXES


def test_eval_command_on_two_scenarios_and_two_laws_writes_all_its_files(tmp_path):
    out = tmp_path / "eval"
    result = subprocess.run(
        [sys.executable, "-m", "fcservice", "eval", "--scenarios", "iv-circle,iii-sine-dist",
         "--laws", "bc,sosmc", "--duration", "1", "--jobs", "2", "--out", str(out)],
        capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr
    assert "4/4" in result.stderr  # the progress bar reached the end
    for name in ("results.md", "results.csv", "results.json",
                 "figures/iv-circle_responses.png", "figures/iv-circle_trajectory.png",
                 "figures/iv-circle_controls.png", "figures/iii-sine-dist_responses.png",
                 "figures/iii-sine-dist_controls.png"):
        assert (out / name).stat().st_size > 0, name
    for scenario in ("iv-circle", "iii-sine-dist"):
        for law in ("bc", "sosmc"):
            for name in ("flight.npz", "run.json", "metrics.json"):
                assert (out / "runs" / scenario / law / name).is_file()
    with (out / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["scenario"], r["law"]) for r in rows] == [
        ("iv-circle", "bc"), ("iv-circle", "sosmc"), ("iii-sine-dist", "bc"), ("iii-sine-dist", "sosmc")]
    assert rows[0]["thesis_rmse_position"] == "0.346"  # Table IV.2, BC case 3
    document = json.loads((out / "results.json").read_text())
    assert len(document["runs"]) == 4 and document["runs"][0]["duration"] == 1.0
    text = (out / "results.md").read_text()
    assert "| bc |" in text and "0.3460" in text and "![iv-circle_trajectory]" in text


def _record(scenario, law, **values):
    metrics = {f"{k}_{a}": 0.0 for k in ("rmse", "maxae", "effort_rms", "chattering") for a in AXES}
    metrics.update(rmse_position=1.0, rmse_rotation=1.0, maxae_position=1.0, maxae_rotation=1.0,
                   rmse_position_euclidean=1.0, saturation_pct=0.0, diverged=0.0)
    metrics.update(values)
    return {"scenario": scenario, "law": law, "preset": "tuned", "output": "torque",
            "rate_hz": 250.0, "physics_dt": 1e-3, "model": "newton-euler", "duration": None,
            "seed": None, "wall_time_s": 1.0, "run_dir": "", "error": None, "metrics": metrics}


def test_claims_are_stated_whichever_way_they_fall(tmp_path):
    records = [
        _record("iv-hover", "nnfobc", rmse_position=0.1, rmse_rotation=0.3),
        _record("iv-hover", "fobc", rmse_position=0.2, rmse_rotation=0.2),
        _record("iv-hover", "bc", rmse_position=0.3, rmse_rotation=0.1),
        _record("iii-sine-dist", "sosmc", chattering_roll=1.0),
        _record("iii-sine-dist", "afcn_csosmc", chattering_roll=0.5, chattering_yaw=0.1),
    ]
    results = {(r.claim.scenario, r.claim.metric): r for r in evaluate_claims(records)}
    assert results[("iv-hover", "rmse_position")].holds is True
    assert results[("iv-hover", "rmse_rotation")].holds is False
    chatter = results[("iii-sine-dist", "chattering_attitude")]
    assert chatter.holds is True and chatter.values == pytest.approx((0.6, 1.0))
    assert ("iv-eight", "rmse_position") not in results  # not run: not claimed either way

    text = write_results(records, tmp_path, "test", figures=False).read_text()
    for result in results.values():
        assert result.line() in text
    assert "**does not hold** (measured NNFOBC 0.3000, FOBC 0.2000, BC 0.1000)" in text
    document = json.loads((tmp_path / "results.json").read_text())
    assert {c["verdict"] for c in document["claims"]} == {"holds", "does not hold"}


def test_a_missing_or_failed_run_leaves_a_claim_unmeasured():
    records = [_record("iv-ramp", "nnfobc"), {**_record("iv-ramp", "nnbc"), "error": "boom", "metrics": None}]
    assert {r.verdict for r in evaluate_claims(records)} == {"not measured"}


def test_every_claim_of_the_brief_is_there():
    claimed = {(c.scenario, c.laws) for c in CLAIMS}
    for scenario in ("iv-hover", "iv-eight", "iv-circle"):
        assert (scenario, ("nnfobc", "fobc", "bc")) in claimed
    assert ("iv-ramp", ("nnfobc", "nnbc")) in claimed
    assert ("iii-sine-dist", ("afcn_csosmc", "sosmc")) in claimed


def test_inconsistent_thesis_cells_are_flagged(tmp_path):
    records = [_record("iv-circle", "fobc"), _record("iv-hover", "nnfobc")]
    text = write_results(records, tmp_path, "test", figures=False).read_text()
    assert "Thesis cell inconsistent (FOBC): RMSE rotation 0.2 > MaxAE rotation 0.009" in text
    assert "Thesis cell inconsistent (NNFOBC): RMSE position 0.081 > MaxAE position 0.0164" in text


def test_default_cells_and_bad_laws():
    cells = build_cells(["iv-hover", "iii-step"], None, "tuned", "torque", 250.0, None)
    assert [c.law for c in cells] == list(LAWS) + list(CHAPTER_III_LAWS)
    with pytest.raises(UserError, match="unknown law"):
        build_cells(["iv-hover"], ["bcc"], "tuned", "torque", 250.0, None)
    with pytest.raises(UserError, match="unknown scenario"):
        build_cells(["iv-nowhere"], None, "tuned", "torque", 250.0, None)


def test_resume_reads_runs_with_the_same_settings_and_flies_the_others(tmp_path):
    from fcservice.evaluation.matrix import run_matrix
    from fcservice.evaluation.sim import RunSettings

    cell = RunSettings(scenario="iv-hover", law="bc", duration=0.4)
    first = run_matrix([cell], tmp_path, jobs=1, progress=False)[0]
    flight = tmp_path / first["run_dir"] / "flight.npz"
    written = flight.stat().st_mtime_ns
    again = run_matrix([cell], tmp_path, jobs=1, progress=False, resume=True)[0]
    assert flight.stat().st_mtime_ns == written  # read back, not flown again
    assert again["metrics"]["rmse_z"] == pytest.approx(first["metrics"]["rmse_z"])
    assert math.isnan(again["metrics"]["chattering_x"]) == math.isnan(first["metrics"]["chattering_x"])
    longer = run_matrix([RunSettings(scenario="iv-hover", law="bc", duration=0.8)], tmp_path,
                        jobs=1, progress=False, resume=True)[0]
    assert longer["metrics"]["samples"] == 200  # other settings: flown


def test_resume_flies_again_when_the_law_source_changed(tmp_path, monkeypatch):
    from fcservice.evaluation import matrix
    from fcservice.evaluation.sim import RunSettings

    cell = RunSettings(scenario="iv-hover", law="bc", duration=0.2)
    first = matrix.run_matrix([cell], tmp_path, jobs=1, progress=False)[0]
    flight = tmp_path / first["run_dir"] / "flight.npz"
    written = flight.stat().st_mtime_ns
    monkeypatch.setattr(matrix, "law_sha256", lambda law: "edited")
    matrix.run_matrix([cell], tmp_path, jobs=1, progress=False, resume=True)
    assert flight.stat().st_mtime_ns != written
