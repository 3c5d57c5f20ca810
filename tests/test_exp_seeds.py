"""``musclenet experiment --seeds --limb both``: planning, parallel execution (a fake runner),
the summary over (seed, arm) runs, and one short real run of the CLI."""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from musclenet.nodes.cli import main as cli_main
from musclenet.nodes.lab.experiment import metrics as exp_metrics
from musclenet.nodes.lab.experiment import runs as exp_runs
from musclenet.nodes.lab.experiment.aggregate import quantiles, stats, summarize, write_summary
from musclenet.nodes.lab.experiment.cli import LimbOutcome
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.demo import default_deploy_dir


def test_parse_seeds() -> None:
    assert exp_runs.parse_seeds("0-9") == list(range(10))
    assert exp_runs.parse_seeds("3") == [3]
    assert exp_runs.parse_seeds("5-7, 0,6,2") == [5, 6, 7, 0, 2]
    for bad in ("", "a", "-1", "3-1", "1-2-3", "0-5000"):
        with pytest.raises(ValueError):
            exp_runs.parse_seeds(bad)


def test_plan_both_arms_and_the_shared_lift_run(tmp_path: Path) -> None:
    specs = exp_runs.plan(["protective", "lift"], set(), {}, [0, 1], "both", tmp_path, single=False)
    prot = [s for s in specs if s.exp.name == "protective"]
    lift = [s for s in specs if s.exp.name == "lift"]
    assert len(prot) == 2 * 2 * 2 and all(len(s.limbs) == 1 for s in prot)  # conditions × seeds × arms
    assert len(lift) == 2 * 2 and all(s.limbs == ("left_arm", "right_arm") for s in lift)
    assert len({s.run_dir for s in specs}) == len(specs)
    assert tmp_path / "s1" / "right_arm" / "protective" / "reflex" in {s.run_dir for s in prot}
    assert tmp_path / "s0" / "both_arms" / "lift" / "none" in {s.run_dir for s in lift}
    single = exp_runs.plan(["postural"], {"0", "2"}, {"impacts": 2}, [4], None, tmp_path, single=True)
    assert [(s.cond.name, s.seed, s.limbs, s.run_dir) for s in single] == [
        ("0", 4, ("left_arm",), tmp_path / "postural" / "0"),
        ("2", 4, ("left_arm",), tmp_path / "postural" / "2")]
    assert single[0].params["impacts"] == 2


def test_port_book_never_hands_out_a_held_port() -> None:
    book = exp_runs.PortBook()
    held = [book.take() for _ in range(20)]
    assert len(set(held)) == 20
    book.give(held[0])
    with book.port() as p:
        assert p not in held[1:]


def _fake_outcome(spec: exp_runs.RunSpec) -> dict[str, LimbOutcome]:
    trig = {"c_prime": None if spec.cond.reflex is None else 15.0, "delta_f": [], "peak_delta_f": 10.0}
    metrics = {"drift": 0.01 * (spec.seed + 1), "limit_reached": spec.cond.reflex is None}
    return {lb: LimbOutcome(dict(metrics), trig) for lb in spec.limbs}


def test_execute_runs_in_parallel_with_distinct_ports_and_isolates_a_failure(tmp_path: Path) -> None:
    specs = exp_runs.plan(["protective"], set(), {}, [0, 1, 2], "both", tmp_path, single=False)
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    lock = threading.Lock()
    live: dict[int, int] = {}
    overlap = [0]

    def runner(spec: exp_runs.RunSpec, _base: LaunchConfig, _phys: list[str], port: int,
               _started: Any) -> dict[str, LimbOutcome]:
        with lock:
            assert port not in live.values(), "two runs at once on one hub port"
            live[id(spec)] = port
            overlap[0] = max(overlap[0], len(live))
        time.sleep(0.05)
        with lock:
            del live[id(spec)]
        if spec.seed == 1 and spec.cond.name == "reflex" and spec.limbs == ("left_arm",):
            raise RuntimeError("the launch failed")
        return _fake_outcome(spec)

    reports: list[tuple[int, int]] = []
    done = exp_runs.execute(specs, base, [], workers=3, runner=runner, progress_bar=False,
                            report=lambda i, n, d: reports.append((i, n)))
    assert [d.spec for d in done] == specs  # in plan order, whatever the finishing order
    assert overlap[0] >= 2, "the runs did not overlap"
    assert [i for i, _ in reports] == list(range(1, len(specs) + 1))
    failed = [d for d in done if d.error]
    assert len(failed) == 1 and "RuntimeError" in failed[0].error
    results, triggers = exp_runs.by_run(done)
    assert set(results) == {(s, lb) for s in range(3) for lb in exp_runs.LIMBS}
    assert "reflex" not in results[(1, "left_arm")]["protective"]
    assert results[(1, "right_arm")]["protective"]["reflex"]["drift"] == 0.02
    with pytest.raises(ValueError):
        exp_runs.execute(specs, base, [], workers=0, runner=runner, progress_bar=False)


def test_summarize_fractions_spread_and_trigger_margins(tmp_path: Path) -> None:
    results: dict[tuple[int, str], dict[str, Any]] = {}
    triggers: dict[tuple[int, str], dict[str, Any]] = {}
    for seed in range(4):
        for limb in exp_runs.LIMBS:
            saved = seed != 0  # protection holds in 3 seeds of 4, on both arms
            results[(seed, limb)] = {"protective": {
                "none": {"limit_reached": True, "max_elbow_pitch": 0.001, "reflexes": {}},
                "reflex": {"limit_reached": not saved, "max_elbow_pitch": -0.01 * seed,
                           "reflexes": {"9": 2}}}}
            triggers[(seed, limb)] = {"protective": {
                "none": {"c_prime": None, "delta_f": [], "peak_delta_f": 12.0 + seed},
                "reflex": {"c_prime": 15.0, "delta_f": [15.5 + seed, 20.0], "peak_delta_f": 20.0}}}
    del results[(3, "right_arm")]["protective"]["reflex"]  # a failed run: not evaluated
    s = summarize(results, triggers)
    assert len(s["runs"]) == 8
    without = s["claims"]["protective.limit_without_reflex"]
    assert (without["holds"], without["evaluated"], without["fraction"]) == (8, 8, 1.0)
    never = s["claims"]["protective.limit_never_with_reflex"]
    assert (never["holds"], never["evaluated"], never["not_evaluated"]) == (5, 7, 1)
    assert never["fraction"] == pytest.approx(5 / 7)
    assert sorted(map(tuple, never["fails_in"])) == [(0, "left_arm"), (0, "right_arm")]
    m = s["metrics"]["protective"]["reflex"]
    assert m["limit_reached"] == {"n": 7, "fraction_true": pytest.approx(2 / 7)}
    assert m["reflexes"]["mean"] == 2.0 and m["max_elbow_pitch"]["min"] == pytest.approx(-0.03)
    t = s["triggers"]["protective"]["reflex"]
    assert t["runs"] == 8 and t["runs_fired"] == 8 and t["margin"]["n"] == 16
    assert t["margin"]["min"] == pytest.approx(0.5) and t["margin"]["max"] == pytest.approx(5.0)
    assert s["triggers"]["protective"]["none"]["margin"] == {"n": 0}
    write_summary(s, tmp_path / "summary.md", command="musclenet experiment protective --seeds 0-3")
    md = (tmp_path / "summary.md").read_text()
    assert "seeds 0-3" in md
    assert "| `protective.limit_never_with_reflex` | 5/7 (1 not run) | 0.71 | — | 0L 0R |" in md


def test_stats_and_quantiles() -> None:
    s = stats([1.0, 2.0, 3.0, float("nan")])
    assert (s["n"], s["n_nan"], s["mean"], s["sd"], s["min"], s["max"]) == (3, 1, 2.0, 1.0, 1.0, 3.0)
    assert stats([4.0])["sd"] == 0.0 and stats([]) == {"n": 0, "n_nan": 0}
    q = quantiles(list(np.arange(11.0)))
    assert (q["min"], q["p10"], q["median"], q["p90"], q["max"]) == (0.0, 1.0, 5.0, 9.0, 10.0)


def test_triggers_from_a_synthetic_trace() -> None:
    t = np.arange(0.0, 1.0, 0.002)
    f = np.full((len(t), 2), 50.0)
    f[t >= 0.6, 1] += 18.0  # one 18 N step in the window
    f[t >= 0.1, 0] += 40.0  # a bigger one before the window
    arr = {"t": t, "tension": f, "limb": "left_arm"}
    events = {"reflexes": [{"limb": "left_arm", "delta_f": 18.0, "kind": "stretch"},
                           {"limb": "left_arm", "delta_f": 99.0, "kind": "golgi"},
                           {"limb": "right_arm", "delta_f": 30.0}]}
    tr = exp_metrics.triggers(arr, events, 0.5, 1.0, 15.0)  # type: ignore[arg-type]
    assert tr == {"c_prime": 15.0, "delta_f": [18.0], "peak_delta_f": pytest.approx(18.0)}


def test_cli_seeds_and_both_arms_short_real_runs(tmp_path: Path) -> None:
    """Two seeds of a shortened lift (one run serves both arms), two at a time."""
    out = tmp_path / "out"
    rc = cli_main(["experiment", "lift", "--seeds", "0-1", "--limb", "both", "--workers", "2",
                   "--conditions", "reflex", "--set", "settle=0.6", "--set", "lift_time=0.3",
                   "--set", "tail=0.2", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [(r["seed"], r["limb"]) for r in summary["runs"]] == [(s, lb) for s in (0, 1)
                                                                   for lb in exp_runs.LIMBS]
    assert summary["metrics"]["lift"]["reflex"]["max_tension"]["n"] == 4
    assert summary["triggers"]["lift"]["reflex"]["c_prime"] == 15.0
    assert summary["claims"]["lift.reflex_raises_max_tension"]["not_evaluated"] == 4  # "none" not run
    for seed in (0, 1):
        assert (out / f"s{seed}" / "both_arms" / "lift" / "reflex" / "trace.npz").is_file()
        per = json.loads((out / f"s{seed}" / "left_arm" / "results.json").read_text())
        assert set(per) == {"lift", "claims", "triggers", "meta"}
        assert per["meta"]["seed"] == seed and per["meta"]["limb"] == "left_arm"
        assert per["claims"]["lift.reflex_lowers_final_tension"]["holds"] is None
    assert "## The paper's claims" in (out / "summary.md").read_text()


def test_a_failed_attempt_is_retried_and_its_log_kept(tmp_path: Path) -> None:
    specs = exp_runs.plan(["protective"], {"reflex"}, {}, [0, 1], "right_arm", tmp_path, single=False)
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    attempts: dict[int, int] = {}

    def runner(spec: exp_runs.RunSpec, *_: Any) -> dict[str, LimbOutcome]:
        attempts[spec.seed] = attempts.get(spec.seed, 0) + 1
        spec.run_dir.mkdir(parents=True, exist_ok=True)
        (spec.run_dir / "launch.log").write_text(f"attempt {attempts[spec.seed]}")
        if spec.seed == 1 or attempts[spec.seed] == 1:
            raise RuntimeError(f"the launch failed (attempt {attempts[spec.seed]})")
        return _fake_outcome(spec)

    done = exp_runs.execute(specs, base, [], workers=2, runner=runner, progress_bar=False, retries=1)
    assert attempts == {0: 2, 1: 2}
    ok, bad = done
    assert ok.error == "" and ok.outcomes and len(ok.failed_attempts) == 1
    assert bad.error == "RuntimeError: the launch failed (attempt 2)" and len(bad.failed_attempts) == 2
    assert (ok.spec.run_dir / "launch.failed-1.log").read_text() == "attempt 1"
    assert (ok.spec.run_dir / "launch.log").read_text() == "attempt 2"


class _Blocking:
    """A run under way until it is stopped (``execute`` hands it to ``started``)."""

    def __init__(self) -> None:
        self.stopped = threading.Event()

    def stop(self, _reason: str) -> None:
        self.stopped.set()


def test_a_run_stopped_by_ctrl_c_is_not_tried_again(tmp_path: Path) -> None:
    """Ctrl-C stops the runs under way; with ``--retries`` they must not start again (each
    new attempt would launch a network or a worker process only to be stopped at once)."""
    quick, slow = exp_runs.plan(["protective"], {"reflex"}, {}, [0, 1], "right_arm", tmp_path, single=False)
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    attempts: dict[int, int] = {}

    def runner(spec: exp_runs.RunSpec, _base: Any, _phys: Any, _port: int,
               started: Any) -> dict[str, LimbOutcome]:
        attempts[spec.seed] = attempts.get(spec.seed, 0) + 1
        if spec is quick:
            time.sleep(0.2)  # the slow run is under way when this one reports
            return _fake_outcome(spec)
        run = _Blocking()
        started(run)
        if not run.stopped.wait(30.0):
            raise AssertionError("never stopped")
        raise RuntimeError("stopped (interrupted)")

    def report(_i: int, _n: int, _d: exp_runs.Done) -> None:
        raise KeyboardInterrupt  # as Ctrl-C in the batch's wait loop

    with pytest.raises(KeyboardInterrupt):
        exp_runs.execute([quick, slow], base, [], workers=2, runner=runner, progress_bar=False, retries=3,
                         report=report)
    assert attempts == {0: 1, 1: 1}


def test_resume_reuses_only_an_outcome_of_the_same_spec(tmp_path: Path) -> None:
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    calls: list[int] = []

    def runner(spec: exp_runs.RunSpec, _b: Any, physical: list[str], *_: Any) -> dict[str, LimbOutcome]:
        calls.append(spec.seed)
        out = _fake_outcome(spec)
        spec.run_dir.mkdir(parents=True, exist_ok=True)
        exp_runs.save_outcome(spec, physical, out)
        return out

    specs = exp_runs.plan(["protective"], {"reflex"}, {}, [0, 1], "left_arm", tmp_path, single=False)
    first = exp_runs.execute(specs, base, [], runner=runner, progress_bar=False)
    assert calls == [0, 1] and not any(d.reused for d in first)
    again = exp_runs.execute(specs, base, [], runner=runner, progress_bar=False, resume=True)
    assert calls == [0, 1] and all(d.reused for d in again)
    assert [d.outcomes["left_arm"].metrics for d in again] == [d.outcomes["left_arm"].metrics for d in first]
    exp_runs.execute(specs, base, ["k_stiff=20000"], runner=runner, progress_bar=False, resume=True)
    assert calls == [0, 1, 0, 1]  # other plant options: run again
    changed = exp_runs.plan(["protective"], {"reflex"}, {"impacts": 2}, [0], "left_arm", tmp_path,
                            single=False)
    exp_runs.execute(changed, base, ["k_stiff=20000"], runner=runner, progress_bar=False, resume=True)
    assert calls == [0, 1, 0, 1, 0]  # other parameters: run again
    (specs[1].run_dir / exp_runs.OUTCOME_FILE).write_text("{not json")
    assert exp_runs.saved_outcome(specs[1], []) is None


def test_resume_does_not_reuse_an_outcome_measured_on_other_plant_defaults(tmp_path: Path,
                                                                          monkeypatch: Any) -> None:
    """A run's identity holds the plant's defaults: a folder measured before the defaults
    changed (the calibration of 2026-12-15) is run again, not reused."""
    spec = exp_runs.plan(["protective"], {"reflex"}, {}, [0], "left_arm", tmp_path, single=False)[0]
    spec.run_dir.mkdir(parents=True, exist_ok=True)
    exp_runs.save_outcome(spec, [], _fake_outcome(spec))
    assert exp_runs.saved_outcome(spec, []) is not None
    before = exp_runs.plant_defaults()
    monkeypatch.setattr(exp_runs, "plant_defaults", lambda: {**before, "k_stiff": 5000.0})
    assert exp_runs.saved_outcome(spec, []) is None
