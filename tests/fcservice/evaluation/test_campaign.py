"""The full 60 s campaign: no tuned law diverges, and the thesis's ranking claims are measured
and reported whichever way they fall.

Marked slow: the whole campaign is 4 × 8 + 4 × 4 runs of 60 s (about 20 min of CPU; the runs
go in parallel on the machine's cores). It runs by default; ``FCSERVICE_QUICK_TESTS=1`` leaves it out.
"""

import pytest

from fcservice.control.laws import LAWS
from fcservice.evaluation.matrix import evaluate_claims, run_matrix, write_results
from fcservice.evaluation.sim import RunSettings

pytestmark = [pytest.mark.slow, pytest.mark.timeout(7200)]

CHAPTER_IV = ("iv-hover", "iv-eight", "iv-circle", "iv-ramp")
CHAPTER_III = ("iii-step", "iii-square", "iii-sine-dist", "iii-sine-inertia")
RIG_LAWS = ("bc", "sosmc", "afnn_dbc", "afcn_csosmc")
CELLS = [(s, law) for s in CHAPTER_IV for law in LAWS] + [(s, law) for s in CHAPTER_III for law in RIG_LAWS]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    records = run_matrix([RunSettings(scenario=s, law=law) for s, law in CELLS], out, progress=False)
    results_md = write_results(records, out, "tests/fcservice/evaluation/test_campaign.py",
                               figures=False)
    return {(r["scenario"], r["law"]): r for r in records}, results_md.read_text(), records


@pytest.mark.parametrize(("scenario", "law"), CELLS)
def test_tuned_preset_finishes_without_divergence(campaign, scenario, law):
    record = campaign[0][(scenario, law)]
    assert record["error"] is None, record["error"]
    assert record["metrics"]["diverged"] == 0.0, (
        f"{scenario}/{law} diverged after {record['metrics']['flight_time']:.1f} s")


def test_ranking_claims_are_reported_as_measured(campaign):
    _, text, records = campaign
    results = evaluate_claims(records)
    assert len(results) == 9
    for result in results:
        print(result.line())  # the measured outcome, visible with -s
        assert result.values is not None
        assert result.holds == all(a < b for a, b in zip(result.values, result.values[1:]))
        assert result.line() in text
