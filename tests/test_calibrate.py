"""``musclenet calibrate``: the preset parses, the objective's residuals from known metrics,
and a study over a fake runner (outputs, options passed, resume)."""
from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

from musclenet.nodes.lab.calibrate import cli as calibrate
from musclenet.nodes.lab.calibrate.calibrator import CalibrationConfig, Calibrator, Job, trial_options
from musclenet.nodes.lab.calibrate.objective import objective, residual, residuals
from musclenet.nodes.lab.calibrate.preset import CalTarget, default_preset_path, load_preset, parse_preset
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, Condition, Experiment

PRESET = default_preset_path()

#: The no-reflex metrics of the pre-calibration defaults (seed 0, `musclenet experiment all --conditions
#: none,0` before the sixth fit): a hand table for the residual arithmetic, not today's plant.
DEFAULTS_METRICS = {
    "protective": {"none": {"max_elbow_pitch": 0.002636, "limit_reached": True, "peak_delta_f": 15.5}},
    "postural": {"0": {"drift": 0.04327, "max_tension": 250.8, "peak_delta_f": 35.8}},
    "feedback": {"0": {"peak_elbow_pitch": -1.248, "t_conv": 2.82, "load_held": 150.0, "peak_delta_f": 62.9}},
    "lift": {"none": {"max_tension": 87.55, "final_tension": 83.33}},
}


def test_the_preset_parses_and_targets_only_no_reflex_conditions() -> None:
    preset = load_preset(PRESET)
    assert {t.key for t in preset.targets} == {
        "protective.none.max_elbow_pitch", "postural.0.drift", "postural.0.max_tension",
        "feedback.0.peak_elbow_pitch", "feedback.0.t_conv", "feedback.0.load_held",
        "lift.none.max_tension", "lift.none.final_tension",
        "protective.none.peak_delta_f", "postural.0.peak_delta_f", "feedback.0.peak_delta_f"}
    for t in preset.targets:
        cond = next(c for c in EXPERIMENTS[t.exp].conditions if c.name == t.cond)
        assert cond.reflex is None, t.key
        assert t.source, f"{t.key} has no source"
    assert preset.searched and all(p.reason for p in preset.params)
    assert sorted(preset.experiments) == ["feedback", "lift", "postural", "protective"]


def test_a_reflex_condition_is_refused_as_a_target() -> None:
    doc = tomllib.loads(PRESET.read_text())
    doc["target"].append({"metric": "postural.3.drift", "value": 0.0071, "scale": 0.005})
    with pytest.raises(ValueError, match="runs the reflex"):
        parse_preset(doc)


@pytest.mark.parametrize("change, message", [
    ({"metric": "postural.drift"}, "EXP.COND.METRIC"),
    ({"metric": "nope.0.drift"}, "unknown experiment"),
    ({"kind": "near"}, "kind must be"),
    ({"scale": 0.0}, "scale > 0"),
    ({"value": "0.023"}, "must be a number"),
])
def test_bad_targets_are_named(change: dict[str, Any], message: str) -> None:
    doc = tomllib.loads(PRESET.read_text())
    doc["target"][1].update(change)
    with pytest.raises(ValueError, match=message):
        parse_preset(doc)


def test_bad_params_are_named() -> None:
    doc = tomllib.loads(PRESET.read_text())
    doc["param"][0]["name"] = "stiffness"
    with pytest.raises(ValueError, match="not a plant option"):
        parse_preset(doc)
    doc = tomllib.loads(PRESET.read_text())
    held = next(p for p in doc["param"] if not p["fit"])
    held["default"] = held["high"] * 10
    with pytest.raises(ValueError, match="held default .* outside"):
        parse_preset(doc)
    doc = tomllib.loads(PRESET.read_text())
    searched = next(p for p in doc["param"] if p["fit"])
    searched["default"] = searched["high"] * 10  # today's value, off the physical range: allowed
    assert parse_preset(doc).params[doc["param"].index(searched)].default == searched["high"] * 10


def test_a_param_may_be_scoped_to_one_experiment() -> None:
    """``postural.impact_force`` is a parameter of the postural runs only; a scope naming no
    experiment, or a key its experiment does not take, is refused."""
    doc = tomllib.loads(PRESET.read_text())
    entry = {"name": "postural.impact_force", "where": "experiment", "low": 30.0, "high": 200.0,
             "default": 100.0, "fit": True}
    doc["param"].append(entry)
    preset = parse_preset(doc)
    _, exp = trial_options(CalibrationConfig(preset=preset), {"postural.impact_force": 42.0})
    assert exp["postural.impact_force"] == 42.0
    doc["param"][-1] = {**entry, "name": "arcs.impact_force"}  # a real key of an experiment not run
    with pytest.raises(ValueError, match="no experiment the targets run takes it"):
        parse_preset(doc)
    for name in ("nosuch.impact_force", "feedback.impact_force"):
        doc["param"][-1] = {**entry, "name": name}
        with pytest.raises(ValueError, match="not an experiment parameter"):
            parse_preset(doc)


def _t(kind: str, value: float, scale: float) -> CalTarget:
    return CalTarget("postural", "0", "drift", kind, value, scale)


def test_residual_kinds_and_cap() -> None:
    assert residual(_t("value", 0.023, 0.005), 0.033, 5.0) == pytest.approx(2.0)
    assert residual(_t("value", 0.023, 0.005), 0.013, 5.0) == pytest.approx(-2.0)
    assert residual(_t("value", 0.023, 0.005), 1.0, 5.0) == 5.0  # capped
    assert residual(_t("at_least", -0.005, 0.01), 0.002, 5.0) == 0.0  # the limit was reached
    assert residual(_t("at_least", -0.005, 0.01), -0.025, 5.0) == pytest.approx(-2.0)
    assert residual(_t("at_most", 91.7, 10.0), 80.0, 5.0) == 0.0
    assert residual(_t("at_most", 91.7, 10.0), 111.7, 5.0) == pytest.approx(2.0)
    assert residual(_t("value", 1.81, 0.3), math.nan, 5.0) == 5.0  # t_conv never settled
    assert residual(_t("value", 1.81, 0.3), None, 5.0) == 5.0


def test_residuals_of_todays_defaults() -> None:
    preset = load_preset(PRESET)
    res = {r.target.key: r for r in residuals(preset.targets, DEFAULTS_METRICS, preset.cap)}
    assert res["protective.none.max_elbow_pitch"].r == 0.0
    assert res["postural.0.drift"].r == pytest.approx((0.04327 - 0.023) / 0.005)
    assert res["feedback.0.peak_elbow_pitch"].r == pytest.approx(10.0)  # 12.1, capped
    assert res["feedback.0.t_conv"].r == pytest.approx((2.82 - 1.81) / 0.3)
    assert res["feedback.0.load_held"].r == 0.0  # the bag stays on: at least 40 N
    assert res["lift.none.max_tension"].r == pytest.approx((87.55 - 234) / 25)
    assert res["lift.none.final_tension"].r == pytest.approx((83.33 - 132) / 15)
    assert res["postural.0.max_tension"].r == pytest.approx(10.0)  # (250.8 - 91.7) / 10 = 15.9, capped
    assert res["protective.none.peak_delta_f"].r == pytest.approx((15.5 - 17.0) / 2.0)  # on C': short
    assert res["postural.0.peak_delta_f"].r == 0.0 and res["feedback.0.peak_delta_f"].r == 0.0
    rs = list(res.values())
    expected = sum(r.target.weight * r.r ** 2 for r in rs) / sum(r.target.weight for r in rs)
    assert objective(rs) == pytest.approx(expected)
    assert objective(rs) > 10  # the pre-calibration plant was far from the paper
    perfect = {"protective": {"none": {"max_elbow_pitch": 0.0, "peak_delta_f": 17.0}},
               "postural": {"0": {"drift": 0.023, "max_tension": 90.0, "peak_delta_f": 20.0}},
               "feedback": {"0": {"peak_elbow_pitch": -1.49, "t_conv": 1.81, "load_held": 150.0,
                                  "peak_delta_f": 60.0}},
               "lift": {"none": {"max_tension": 234.0, "final_tension": 132.0}}}
    assert objective(residuals(preset.targets, perfect, preset.cap)) == pytest.approx(0.0)


class FakeRunner:
    """Metrics as smooth functions of the plant options: the best is k_stiff = 20000."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, str, dict[str, float], list[str]]] = []

    def __call__(self, exp: Experiment, cond: Condition, params: dict[str, float],
                 plant: list[str]) -> dict[str, Any]:
        assert cond.reflex is None
        self.calls.append((exp.name, cond.name, dict(params), list(plant)))
        opts = {k: float(v) for k, _, v in (p.partition("=") for p in plant)}
        soft = math.log(opts["k_stiff"] / 20000.0)
        return {"max_elbow_pitch": 0.0, "drift": 0.023 + 0.01 * soft ** 2, "max_tension": 80.0,
                "peak_elbow_pitch": -1.49 + 0.05 * soft, "t_conv": 1.81, "final_tension": 132.0 + 5 * soft,
                "load_held": 150.0}


def test_a_study_passes_the_options_writes_outputs_and_resumes(tmp_path: Path) -> None:
    preset = load_preset(PRESET)
    cfg = CalibrationConfig(preset=preset, trials=3, out=tmp_path, plant_set=["tension_noise=0.0"],
                            overrides={"spacing": 1.2, "postural.tail": 1.25})
    runner = FakeRunner()
    assert Calibrator(cfg, runner, log=lambda _: None).run() == 0
    assert len(runner.calls) == 3 * 4  # each trial runs the four no-reflex conditions once
    exp, cond, params, plant = runner.calls[0]
    assert cond.startswith("trial_")
    keys = [p.partition("=")[0] for p in plant]
    assert "tension_noise" in keys and "k_stiff" in keys and "v_max" in keys  # held ones too
    assert all(c[2]["spacing"] == 1.2 for c in runner.calls if c[0] in ("protective", "postural"))
    fitted = tomllib.loads((tmp_path / "fitted.toml").read_text())
    assert set(fitted) == {"plant", "experiment"} and "k_stiff" in fitted["plant"]
    assert "impact_force" in fitted["experiment"]
    assert fitted["experiment"]["postural.tail"] == 1.25  # a scoped key stays one key, not a table
    assert all(c[2]["tail"] == 1.25 for c in runner.calls if c[0] == "postural")
    report = (tmp_path / "report.md").read_text()
    assert "musclenet experiment all" in report and "line 383" in report
    cfg.trials = 4
    again = FakeRunner()
    assert Calibrator(cfg, again, log=lambda _: None).run() == 0
    assert len(again.calls) == 4  # only the fourth trial ran
    cfg.overrides = {"spacing": 1.0}
    with pytest.raises(ValueError, match="different calibration"):
        Calibrator(cfg, again, log=lambda _: None)


def test_workers_run_trials_together_and_a_failed_run_fails_only_its_trial(tmp_path: Path) -> None:
    preset = load_preset(PRESET)
    one = FakeRunner()
    batches: list[list[Job]] = []

    def batch(jobs: list[Job]) -> list[dict[str, Any] | Exception]:
        batches.append(jobs)
        out: list[dict[str, Any] | Exception] = [one(j.exp, j.cond, j.params, j.plant) for j in jobs]
        if len(batches) == 1:
            out[-1] = RuntimeError("the lift's launch failed")  # the second trial's last run
        return out

    cfg = CalibrationConfig(preset=preset, trials=5, out=tmp_path, workers=2)
    assert Calibrator(cfg, log=lambda _: None, batch=batch).run() == 0
    assert [len(b) for b in batches] == [8, 8, 4]  # two trials x four experiments, then the last
    assert len({j.cond.name for j in batches[0]}) == 2
    plants = {j.cond.name: j.plant for j in batches[0]}
    assert len({tuple(p) for p in plants.values()}) == 2  # each trial its own plant options
    rows = json.loads((tmp_path / "trials.json").read_text())["trials"]
    states = sorted(r["state"] for r in rows)
    assert states == ["COMPLETE"] * 4 + ["FAIL"]
    assert any("lift" in (r["error"] or "") for r in rows)
    # the start-up slots do not depend on the workers: a sequential study asks the same first ones
    seq = CalibrationConfig(preset=preset, trials=2, out=tmp_path / "seq", workers=1)
    assert Calibrator(seq, FakeRunner(), log=lambda _: None).run() == 0
    seq_rows = json.loads((tmp_path / "seq" / "trials.json").read_text())["trials"]
    assert [r["params"] for r in seq_rows] == [r["params"] for r in rows[:2]]


def test_trial_options_hold_the_unsearched_at_their_default() -> None:
    preset = load_preset(PRESET)
    plant, exp = trial_options(CalibrationConfig(preset=preset), {"k_stiff": 12345.0})
    opts = dict(p.partition("=")[::2] for p in plant)
    assert float(opts["k_stiff"]) == 12345.0
    assert float(opts["a_max"]) == 5.0  # held
    assert float(opts["elastic_k"]) == 3130.0  # searched, not in this trial's values: its default
    assert exp["impact_force"] == 74.4


def test_the_command_refuses_a_searched_option_held_fixed(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    calibrate.add_arguments(parser)
    args = parser.parse_args(["--plant-set", "k_stiff=9000", "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="searches it"):
        calibrate.config_from_args(args)
    args = parser.parse_args(["--plant-set", "nonsense=1", "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="not a plant option"):
        calibrate.config_from_args(args)
    # an experiment key the preset searches, bare or scoped to one of its experiments
    for item in ("impact_force=60", "postural.impact_force=60"):
        args = parser.parse_args(["--set", item, "--out", str(tmp_path)])
        with pytest.raises(ValueError, match="the preset searches them"):
            calibrate.config_from_args(args)
    args = parser.parse_args(["--set", "typo=1", "--out", str(tmp_path)])
    with pytest.raises(ValueError, match="belong to none of"):
        calibrate.config_from_args(args)


def test_a_trial_sees_the_disturbance_s_peak_delta_f_next_to_the_metrics() -> None:
    """The real runner adds the no-reflex run's largest tension rise per sample (the trigger
    statistics of results.json) to its metrics, so a target can ask that a strike fires."""
    from musclenet.nodes.lab.calibrate.calibrator import with_peak_delta_f
    from musclenet.nodes.lab.experiment.cli import LimbOutcome

    triggers = {"c_prime": None, "delta_f": [], "peak_delta_f": 21.5}
    got = with_peak_delta_f(LimbOutcome({"drift": 0.02}, triggers))
    assert got == {"drift": 0.02, "peak_delta_f": 21.5}
