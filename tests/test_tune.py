"""``musclenet tune``: outputs, resume, reproducibility (a fake runner), and one real trial."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest

from musclenet.nodes.lab.experiment.defs import Condition, Experiment
from musclenet.nodes.lab.tune import cli as tune
from musclenet.nodes.lab.tune.space import Constraint, Target
from musclenet.nodes.lab.tune.tuner import TuneConfig, Tuner
from musclenet.nodes.limb import node as limb


class FakeRunner:
    """A deterministic stand-in for the network: metrics are smooth functions of the params."""

    def __init__(self, stop_at: int | None = None, fail: tuple[int, ...] = ()) -> None:
        self.calls: list[dict[str, Any]] = []
        self.stop_at = stop_at
        self.fail = fail
        self.attempts = 0

    def __call__(self, exp: Experiment, cond: Condition, params: dict[str, float]) -> dict[str, Any]:
        assert cond.reflex is not None
        if self.stop_at is not None and len(self.calls) == self.stop_at:
            raise KeyboardInterrupt
        self.attempts += 1
        if self.attempts in self.fail:
            raise RuntimeError("the launch failed (a process did not stop)")
        self.calls.append(dict(cond.reflex))
        p = cond.reflex
        return {"drift": (float(p["c_prime"]) - 15.0) ** 2 / 1000 + float(p["dt_loose"]) * 1e-3,
                "max_tension": 80.0 + 3000.0 * float(p["dl_stretch"]), "reflexes": {"9": 2, "10": 1}}


def config(out: Path, trials: int, **kw: Any) -> TuneConfig:
    space = tune.parse_space([], [])
    return TuneConfig(objective=Target("postural", "drift"), space=space, trials=trials, seed=3, startup=2,
                      out=out, constraints=[Constraint.parse("postural.max_tension<=140")], **kw)


def quiet(_: str) -> None:
    pass


def test_outputs_and_best_toml_loads_in_the_limb(tmp_path: Path) -> None:
    runner = FakeRunner()
    assert Tuner(config(tmp_path, 4), runner, log=quiet).run() == 0
    for name in ("study.journal", "trials.json", "best.toml", "report.md", "sweep.png", "tradeoffs.png"):
        assert (tmp_path / name).is_file(), name
    data = json.loads((tmp_path / "trials.json").read_text())
    assert len(data["trials"]) == 4 and len(runner.calls) == 4
    row = data["trials"][0]
    assert set(row["metrics"]) == {"postural.drift", "postural.max_tension", "postural.reflexes_total"}
    assert row["metrics"]["postural.reflexes_total"] == 3.0
    parser = argparse.ArgumentParser()
    limb.add_arguments(parser)
    params = limb.load_params(tmp_path / "best.toml", "left_arm", parser.parse_args(["--limb", "left_arm"]))
    feasible = [t for t in data["trials"] if t["feasible"]]
    best = min(feasible, key=lambda t: t["value"])
    assert params.c_prime == best["params"]["c_prime"] and params.dt_loose == best["params"]["dt_loose"]
    report = (tmp_path / "report.md").read_text()
    assert "postural.max_tension<=140" in report and f"**{best['number']}**" in report


def test_best_toml_names_the_arm_that_was_tuned(tmp_path: Path) -> None:
    """Without ``--limb`` a trial runs on the objective's experiment's arm (the lift's is the
    right one): the usage line of best.toml names that arm, not always the left."""
    from types import SimpleNamespace

    from musclenet.nodes.lab.tune.report import write_best_toml

    best = SimpleNamespace(number=3, value=0.5)
    for objective, tuned, arm in (("lift", None, "right_arm"), ("postural", None, "left_arm"),
                                  ("lift", "left_arm", "left_arm")):
        cfg = TuneConfig(objective=Target(objective, "drift"), limb=tuned, out=tmp_path)
        write_best_toml(tmp_path / "best.toml", cfg, best, {"c_prime": 15.0}, True, 4)
        text = (tmp_path / "best.toml").read_text()
        assert f"# use: musclenet limb --limb {arm} --params best.toml" in text


def test_resume_runs_only_the_remaining_trials_and_matches_an_uninterrupted_study(tmp_path: Path) -> None:
    first, second = FakeRunner(), FakeRunner()
    Tuner(config(tmp_path / "a", 3), first, log=quiet).run()
    Tuner(config(tmp_path / "a", 5), second, log=quiet).run()
    assert len(first.calls) == 3 and len(second.calls) == 2
    straight = FakeRunner()
    Tuner(config(tmp_path / "b", 5), straight, log=quiet).run()
    assert first.calls + second.calls == straight.calls


def test_an_interrupted_trial_is_run_again(tmp_path: Path) -> None:
    broken = FakeRunner(stop_at=2)
    with pytest.raises(KeyboardInterrupt):
        Tuner(config(tmp_path / "a", 4), broken, log=quiet).run()
    rest = FakeRunner()
    Tuner(config(tmp_path / "a", 4), rest, log=quiet).run()
    straight = FakeRunner()
    Tuner(config(tmp_path / "b", 4), straight, log=quiet).run()
    assert broken.calls + rest.calls == straight.calls
    states = [t["state"] for t in json.loads((tmp_path / "a" / "trials.json").read_text())["trials"]]
    assert states.count("COMPLETE") == 4 and states.count("FAIL") == 1


def test_a_failed_launch_is_retried_then_counted_as_failed(tmp_path: Path) -> None:
    runner = FakeRunner(fail=(2, 4, 5))  # trial 1: fails once, retried; trial 2: fails twice
    assert Tuner(config(tmp_path, 3), runner, log=quiet).run() == 0
    rows = json.loads((tmp_path / "trials.json").read_text())["trials"]
    assert [r["state"] for r in rows] == ["COMPLETE", "COMPLETE", "FAIL"]
    assert "the launch failed" in rows[2]["error"]


def test_a_different_study_in_the_same_directory_is_refused(tmp_path: Path) -> None:
    Tuner(config(tmp_path, 1), FakeRunner(), log=quiet).run()
    other = config(tmp_path, 1)
    other.seed = 4
    with pytest.raises(ValueError, match="holds a different study"):
        Tuner(other, FakeRunner(), log=quiet)


@pytest.mark.parametrize(("text", "match"), [
    ("drift", "experiment.metric"), ("nosuch.drift", "unknown experiment"),
])
def test_bad_targets(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Target.parse(text)


def test_constraints_parse_and_violate() -> None:
    c = Constraint.parse(" postural.max_tension <= 120 ")
    assert (str(c.target), c.op, c.bound) == ("postural.max_tension", "<=", 120.0)
    assert c.violation(100.0) == -20.0 and c.violation(130.0) == 10.0
    assert Constraint.parse("feedback.t_conv>=0.5").violation(0.25) == 0.25
    with pytest.raises(ValueError, match="<=value"):
        Constraint.parse("postural.max_tension < 120")


def test_space_parsing_and_validation() -> None:
    space = tune.parse_space(["dt_loose=0.2:3:log", "c_prime=off", "golgi_threshold=100:200"], ["reciprocal"])
    assert set(space) == {"dl_stretch", "dt_loose", "golgi_threshold", "recip_relax", "recip_time"}
    assert space["dt_loose"].log and space["dt_loose"].low == 0.2
    for bad, match in (("dl_stretch=0:0.5", "dl_stretch must be <= 0.1"), ("c_prime=5:2", "must be <"),
                       ("trigger=1:2", "not a numeric"), ("dt_loose=0:1:log", "needs low > 0"),
                       ("golgi_delay=0:0.3", "golgi_delay must be")):
        with pytest.raises(ValueError, match=match):
            tune.parse_space([bad], [])
    with pytest.raises(ValueError, match="unknown arc"):
        tune.parse_space([], ["spinal"])


def test_command_line_config() -> None:
    parser = argparse.ArgumentParser()
    tune.add_arguments(parser)
    args = parser.parse_args(["--objective", "feedback.t_conv", "--arcs", "golgi", "--fix", "c_prime=15",
                              "--set", "tail=2", "--constraint", "feedback.peak_elbow_pitch<=-1.5"])
    cfg = tune.config_from_args(args)
    assert cfg.fixed == {"golgi": True, "c_prime": 15.0} and "c_prime" not in cfg.space
    assert "golgi_threshold" in cfg.space and cfg.experiments == ["feedback"]
    with pytest.raises(ValueError, match="belong to none"):
        tune.config_from_args(parser.parse_args(["--objective", "feedback.t_conv", "--set", "impacts=2"]))
    with pytest.raises(ValueError, match="--retries >= 0"):  # refused, as sweep and experiment do
        tune.config_from_args(parser.parse_args(["--objective", "feedback.t_conv", "--retries", "-1"]))


def test_one_real_trial_and_resume(tmp_path: Path) -> None:
    """A trial of a shortened postural run (1 impact) of the real nodes (composed, the default),
    then a resume."""
    parser = argparse.ArgumentParser()
    tune.add_arguments(parser)
    argv = ["--objective", "postural.drift", "--constraint", "postural.max_tension<=400", "--trials", "1",
            "--out", str(tmp_path), "--set", "impacts=1", "--set", "settle=0.4", "--set", "tail=0.3",
            "--space", "c_prime=off", "--space", "dl_stretch=off"]
    assert tune.run(parser.parse_args(argv)) == 0
    data = json.loads((tmp_path / "trials.json").read_text())
    assert [t["state"] for t in data["trials"]] == ["COMPLETE"]
    assert (tmp_path / "runs" / "postural" / "trial_0000" / "trace.npz").is_file()
    assert not (tmp_path / "runs" / "postural" / "trial_0000" / "recording.rrd").exists()
    assert "dt_loose = " in (tmp_path / "best.toml").read_text()
    assert tune.run(parser.parse_args(argv)) == 0  # resume: nothing left to run
    assert len(json.loads((tmp_path / "trials.json").read_text())["trials"]) == 1
