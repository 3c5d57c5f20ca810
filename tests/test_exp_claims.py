"""The paper's claims as data: each holds on the paper's own numbers and fails when flipped."""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest

from musclenet.nodes.lab.experiment.claims import CLAIMS, Claim, Flag, Order, evaluate, evaluate_claim
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
from musclenet.nodes.lab.experiment.report import write_table

#: The paper's numbers (exp_defs.EXPERIMENTS[...].paper); the postural max tensions of
#: conditions 0-2 are not printed in the paper ("a large difference could not be seen"), so
#: they are set just below condition 3's 91.7 N.
PAPER: dict[str, Any] = {
    "protective": {"none": {"limit_reached": True}, "reflex": {"limit_reached": False}},
    "postural": {"0": {"drift": 0.023, "max_tension": 90.0}, "1": {"drift": 0.0079, "max_tension": 89.0},
                 "2": {"drift": 0.0025, "max_tension": 90.5}, "3": {"drift": 0.0071, "max_tension": 91.7}},
    "feedback": {"0": {"peak_elbow_pitch": -1.49, "t_conv": 1.81},
                 "1": {"peak_elbow_pitch": -1.52, "t_conv": 2.51},
                 "2": {"peak_elbow_pitch": -1.50, "t_conv": 4.03},
                 "3": {"peak_elbow_pitch": -1.51, "t_conv": 0.42}},
    "lift": {"none": {"max_tension": 234.0, "final_tension": 132.0},
             "reflex": {"max_tension": 257.0, "final_tension": 86.0}},
}


def test_paper_table_matches_exp_defs() -> None:
    """The fixture's printed numbers are the ones exp_defs quotes from the paper."""
    for name, exp in EXPERIMENTS.items():
        for cond, metrics in exp.paper.items():
            for metric, value in metrics.items():
                assert PAPER[name][cond][metric] == value, (name, cond, metric)


def test_every_claim_holds_on_the_papers_numbers() -> None:
    out = evaluate(PAPER)
    assert set(out) == {c.id for c in CLAIMS}
    for cid, ev in out.items():
        assert ev["holds"] is True, (cid, ev)


def test_claims_cover_the_four_experiments_and_name_real_conditions() -> None:
    assert {c.experiment for c in CLAIMS} == {"protective", "postural", "feedback", "lift"}
    for c in CLAIMS:
        names = {cond.name for cond in EXPERIMENTS[c.experiment].conditions}
        assert set(c.comparison.conditions()) <= names, c.id
        assert c.id.startswith(c.experiment + ".")
    assert len({c.id for c in CLAIMS}) == len(CLAIMS)


def _flipped(claim: Claim) -> dict[str, Any]:
    """The paper's results with this claim's comparison reversed (values swapped/negated)."""
    res = copy.deepcopy(PAPER)
    exp = res[claim.experiment]
    cmp = claim.comparison
    if isinstance(cmp, Flag):
        exp[cmp.condition][claim.metric] = not cmp.expected
        return res
    # Reverse the order: give every subject the extreme value on the wrong side.
    refs = [exp[r][claim.metric] for r in cmp.references]
    wrong = max(refs) + 1.0 if cmp.op == "<" else min(refs) - 1.0
    exp[cmp.subjects[0]][claim.metric] = wrong
    return res


@pytest.mark.parametrize("claim", CLAIMS, ids=lambda c: c.id)
def test_a_flipped_comparison_fails(claim: Claim) -> None:
    ev = evaluate_claim(claim, _flipped(claim))
    assert ev["holds"] is False, ev
    if isinstance(claim.comparison, Order):
        assert ev["margin"] < 0


@pytest.mark.parametrize("claim", [c for c in CLAIMS if isinstance(c.comparison, Order)], ids=lambda c: c.id)
def test_a_tie_does_not_hold(claim: Claim) -> None:
    res = copy.deepcopy(PAPER)
    cmp = claim.comparison
    assert isinstance(cmp, Order)
    tie = res[claim.experiment][cmp.references[0]][claim.metric]
    for c in cmp.conditions():
        res[claim.experiment][c][claim.metric] = tie
    ev = evaluate_claim(claim, res)
    assert ev["holds"] is False and ev["margin"] == 0.0


def test_margin_is_the_closest_pair() -> None:
    ev = evaluate(PAPER)["postural.reflex_drifts_less"]
    assert ev["margin"] == pytest.approx(0.023 - 0.0079)
    ev = evaluate(PAPER)["feedback.peak_deviation_largest_without_reflex"]
    assert ev["margin"] == pytest.approx(-1.49 - -1.50)


def test_never_converged_counts_as_later_than_any_time() -> None:
    res = copy.deepcopy(PAPER)
    res["feedback"]["1"]["t_conv"] = math.nan  # (1) never settled: slower than (0)
    assert evaluate(res)["feedback.short_loosening_converges_slower"]["holds"] is True
    res["feedback"]["3"]["t_conv"] = math.nan  # (3) never settled: not faster than (0)
    ev = evaluate(res)["feedback.long_loosening_converges_faster"]
    assert ev["holds"] is False and ev["margin"] is None
    res["feedback"]["0"]["t_conv"] = math.nan  # neither settled: no order
    assert evaluate(res)["feedback.long_loosening_converges_faster"]["holds"] is False


def test_missing_condition_or_experiment_is_not_evaluated() -> None:
    res = copy.deepcopy(PAPER)
    del res["postural"]["2"]
    ev = evaluate(res)["postural.reflex_drifts_less"]
    assert ev["holds"] is None and "2" in ev["reason"]
    assert "lift.reflex_raises_max_tension" not in evaluate({"postural": PAPER["postural"]})


def test_a_non_boolean_flag_is_not_evaluated() -> None:
    res = copy.deepcopy(PAPER)
    res["protective"]["none"]["limit_reached"] = 0.0
    assert evaluate(res)["protective.limit_without_reflex"]["holds"] is None


def test_results_md_has_a_line_per_claim(tmp_path: Path) -> None:
    res = copy.deepcopy(PAPER)
    res["lift"]["reflex"]["max_tension"] = 200.0  # below "none": does not hold
    del res["postural"]["3"]
    doc = {**res, "claims": evaluate(res)}
    write_table(doc, tmp_path / "results.md")
    lines = [ln for ln in (tmp_path / "results.md").read_text().splitlines() if ln.startswith("- **")]
    assert len(lines) == len(CLAIMS)
    by_id = {ln.split("`")[1]: ln for ln in lines}
    assert by_id["lift.reflex_raises_max_tension"].startswith("- **does not hold**")
    assert "margin -34" in by_id["lift.reflex_raises_max_tension"]
    assert by_id["postural.reflex_drifts_less"].startswith("- **not evaluated**")
    assert by_id["protective.limit_never_with_reflex"].startswith("- **holds**")
    assert "did not reach the joint angle limit" in by_id["protective.limit_never_with_reflex"]
