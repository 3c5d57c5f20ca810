"""The paper's directional claims as data, and a pure function that evaluates them on results.

Each claim is one sentence of the paper (its English text, quoted in ``wording``) turned into
a comparison of the metrics that the sentence compares. Two kinds of comparison:

- ``Flag``: one condition's boolean metric has the paper's value (protective: the limit is
  reached without the reflex, not with it).
- ``Order``: every ``subject`` condition's metric is strictly below (``"<"``) or above
  (``">"``) every ``reference`` condition's. A tie does not hold. ``nan_as`` says what a NaN
  metric means (``t_conv`` is NaN when the elbow never settled within the run: later than any
  time in the run, so ``math.inf``); without it a NaN makes the claim not evaluable.

``evaluate`` returns per claim ``holds`` (True, False, or None when a needed condition or
metric is missing) and the ``margin``: by how much the comparison holds (positive) or fails
(negative), in the metric's unit, over the closest pair, so a claim that holds by noise shows
a margin near zero (None for a Flag, or when the margin is not finite).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal


@dataclass(frozen=True)
class Flag:
    """``results[exp][condition][metric] is expected``."""

    condition: str
    expected: bool

    def describe(self, metric: str) -> str:
        return f"{metric}[{self.condition}] is {'yes' if self.expected else 'no'}"

    def conditions(self) -> tuple[str, ...]:
        return (self.condition,)


@dataclass(frozen=True)
class Order:
    """Every subject's metric ``op`` every reference's (strict)."""

    subjects: tuple[str, ...]
    op: Literal["<", ">"]
    references: tuple[str, ...]
    nan_as: float | None = None

    def describe(self, metric: str) -> str:
        def side(conds: tuple[str, ...]) -> str:
            return f"{metric}[{','.join(conds)}]"

        every = "every " if len(self.subjects) > 1 else ""
        return f"{every}{side(self.subjects)} {self.op} {'every ' if len(self.references) > 1 else ''}" \
               f"{side(self.references)}"

    def conditions(self) -> tuple[str, ...]:
        return (*self.subjects, *self.references)


@dataclass(frozen=True)
class Claim:
    """One directional claim of the paper about one experiment."""

    id: str  # "<experiment>.<what>", stable: used as a key in results.json
    experiment: str
    wording: str  # the paper's sentence (English text), quoted
    metric: str  # the metric the sentence compares (exp_metrics)
    comparison: Flag | Order

    def describe(self) -> str:
        return self.comparison.describe(self.metric)


CLAIMS: tuple[Claim, ...] = (
    Claim("protective.limit_without_reflex", "protective",
          "Without stretch reflex, when adding the impact force, the joint angle of E-p exceeded the "
          "joint angle limit of 0.0 rad.",
          "limit_reached", Flag("none", True)),
    Claim("protective.limit_never_with_reflex", "protective",
          "On the other hand, with stretch reflex, the joint angle did not reach the joint angle limit.",
          "limit_reached", Flag("reflex", False)),
    Claim("postural.reflex_drifts_less", "postural",
          "While the difference was 0.023 rad without stretch reflex, the differences with stretch reflex "
          "were (1) 0.0079 rad, (2) 0.0025 rad, and (3) 0.0071 rad. We can see that the change in joint "
          "angles by the sudden impact was inhibited by embedding stretch reflex.",
          "drift", Order(("1", "2", "3"), "<", ("0",))),
    Claim("postural.largest_max_tension_20mm", "postural",
          "The maximum muscle tension was the largest regarding (3) with the largest Δl^stretch.",
          "max_tension", Order(("3",), ">", ("0", "1", "2"))),
    # The reference θ_ref = -1.57 rad is the same in every condition and the bag pushes the
    # elbow toward extension, so "the change from θ_ref was the largest" is "the peak E-p is
    # the highest".
    Claim("feedback.peak_deviation_largest_without_reflex", "feedback",
          "The change in joint angle from the reference θ^ref = -1.57 was the largest without stretch "
          "reflex.",
          "peak_elbow_pitch", Order(("0",), ">", ("1", "2", "3"))),
    Claim("feedback.long_loosening_converges_faster", "feedback",
          "When Δt^loose exceeds a certain threshold, the convergence time became much shorter than "
          "without stretch reflex ((3) Δt^loose = 5.0: 0.42 s; (0): 1.81 s).",
          "t_conv", Order(("3",), "<", ("0",), nan_as=math.inf)),
    Claim("feedback.short_loosening_converges_slower", "feedback",
          "The convergence time when using stretch reflex with small Δt^loose became longer than "
          "without stretch reflex ((1) Δt^loose = 1.0: 2.51 s; (0): 1.81 s).",
          "t_conv", Order(("1",), ">", ("0",), nan_as=math.inf)),
    Claim("lift.reflex_raises_max_tension", "lift",
          "The maximum muscle tensions were 234 N without stretch reflex and 257 N with stretch reflex.",
          "max_tension", Order(("reflex",), ">", ("none",))),
    Claim("lift.reflex_lowers_final_tension", "lift",
          "The maximum muscle tensions after lifting the dumbbell were 132 N without stretch reflex and "
          "86 N with stretch reflex.",
          "final_tension", Order(("reflex",), "<", ("none",))),
)


def _number(v: Any, nan_as: float | None) -> float | None:
    """The metric as a float for an Order comparison (None: not comparable)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    x = float(v)
    if math.isnan(x):
        return nan_as
    return x


def evaluate_claim(claim: Claim, results: dict[str, Any]) -> dict[str, Any]:
    """One claim on one run's ``{experiment: {condition: {metric: value}}}``.

    Returns {"experiment", "wording", "comparison", "values" (condition -> metric value as
    measured), "holds" (bool | None), "margin" (float | None), "reason" (why None, else "")}.
    """
    cmp = claim.comparison
    exp = results.get(claim.experiment, {})
    values = {c: exp.get(c, {}).get(claim.metric) for c in cmp.conditions()}
    out: dict[str, Any] = {"experiment": claim.experiment, "wording": claim.wording,
                           "comparison": claim.describe(), "values": values,
                           "holds": None, "margin": None, "reason": ""}
    missing = [c for c, v in values.items() if v is None]
    if missing:
        out["reason"] = f"not run: {claim.metric} of condition(s) {', '.join(missing)}"
        return out
    if isinstance(cmp, Flag):
        v = values[cmp.condition]
        if not isinstance(v, bool):
            out["reason"] = f"{claim.metric}[{cmp.condition}] is not a yes/no value: {v!r}"
            return out
        out["holds"] = v is cmp.expected
        return out
    nums = {c: _number(v, cmp.nan_as) for c, v in values.items()}
    bad = [c for c, x in nums.items() if x is None]
    if bad:
        out["reason"] = f"{claim.metric} of condition(s) {', '.join(bad)} not a number"
        return out
    # margin > 0 when "s op r" holds: r - s for "<", s - r for ">"; the worst pair decides.
    sign = 1.0 if cmp.op == ">" else -1.0
    diffs = [sign * (nums[s] - nums[r]) for s in cmp.subjects for r in cmp.references]  # type: ignore[operator]
    margin = min(diffs) + 0.0  # + 0.0: a tie is 0, never -0
    out["holds"] = bool(margin > 0)  # False for NaN (never converged in both: inf - inf)
    out["margin"] = margin if math.isfinite(margin) else None  # no finite margin to state
    return out


def evaluate(results: dict[str, Any], claims: tuple[Claim, ...] = CLAIMS) -> dict[str, dict[str, Any]]:
    """Every claim whose experiment is in ``results``: {claim id: evaluate_claim(...)}."""
    return {c.id: evaluate_claim(c, results) for c in claims if c.experiment in results}


def verdict(holds: bool | None) -> str:
    """The word a report prints for ``holds``."""
    return {True: "holds", False: "does not hold", None: "not evaluated"}[holds]
