"""``musclenet sweep``: grid parsing, the map's fractions from known claim results (a fake
runner through the real execute), and one tiny real sweep over the network."""
from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path
from typing import Any

import pytest

from musclenet.nodes.cli import main as cli_main
from musclenet.nodes.lab import runner_choice
from musclenet.nodes.lab.experiment.cli import LimbOutcome
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
from musclenet.nodes.lab.sweep import cli as sweep_cli
from musclenet.nodes.lab.sweep.band import OUTCOMES, band_row, outcome
from musclenet.nodes.lab.sweep.grid import apply, parse_grid, parse_values, points
from musclenet.nodes.lab.sweep.sweeper import Sweep
from musclenet.plant.musashi.config import default_config

PROTECTIVE = EXPERIMENTS["protective"]
FEEDBACK = EXPERIMENTS["feedback"]


def test_values_and_axes() -> None:
    assert parse_values("k", "1:3:3") == (1.0, 2.0, 3.0)
    assert parse_values("k", "1:100:3:log") == pytest.approx((1.0, 10.0, 100.0))
    assert parse_values("k", "0.5, 2") == (0.5, 2.0)
    assert parse_values("k", "7:7:1") == (7.0,)
    axes = parse_grid(["impact_force=60:100:3", "elastic_k=400,1600"], PROTECTIVE, {}, [])
    assert [(a.kind, a.default) for a in axes] == [("experiment", PROTECTIVE.defaults["impact_force"]),
                                                   ("plant", default_config().elastic_k)]
    assert points(axes)[:3] == [{"impact_force": 60.0, "elastic_k": 400.0},
                                {"impact_force": 60.0, "elastic_k": 1600.0},
                                {"impact_force": 80.0, "elastic_k": 400.0}]
    control = parse_grid(["control_hz=100,500"], PROTECTIVE, {}, [])[0]
    assert control.kind == "experiment"  # sets the plant's and the posture node's rate together


def test_reflex_axes_change_the_reflex_conditions_only() -> None:
    every, one = parse_grid(["c_prime=10,20", "3.dt_loose=2,5"], FEEDBACK, {}, [])
    assert (every.kind, every.default) == ("reflex", 15.0)
    assert (one.condition, one.default) == ("3", 5.0)
    applied = apply([every, one], {"c_prime": 10.0, "3.dt_loose": 2.0}, {"tail": 2.0}, ["k_stiff=9000"])
    assert applied.overrides == {"tail": 2.0} and applied.plant_set == ["k_stiff=9000"]
    conds = {c.name: applied.condition(c) for c in FEEDBACK.conditions}
    assert conds["0"].reflex is None
    assert conds["1"].reflex == {"dt_loose": 1.0, "c_prime": 10.0}
    assert conds["3"].reflex == {"dt_loose": 2.0, "c_prime": 10.0}
    dt = parse_grid(["dt_loose=1,2"], FEEDBACK, {}, [])[0]
    assert dt.default is None  # the conditions use different Δt_loose: no single default


@pytest.mark.parametrize(("items", "match"), [
    ([], "at least one axis"),
    (["a=1:2:2", "b=1:2:2", "c=1:2:2"], "at most 2"),
    (["impact_force"], "KEY=LO:HI:N"),
    (["impact_force=1:2"], "LO:HI:N, LO:HI:N:log"),
    (["impact_force=1:2:x"], "whole number"),
    (["impact_force=1:2:0"], "at least 1"),
    (["impact_force=5:5:3"], "equal"),
    (["impact_force=0:2:3:log"], "log axis"),
    (["impact_force=a,b"], "not a number"),
    (["impact_force=1,1"], "repeats"),
    (["impact_force=0:1:51"], "more than 50"),
    (["nosuch=1:2:2"], "not a parameter of protective"),
    (["impact_force=1:2:2", "impact_force=3:4:2"], "twice"),
    (["c_prime=-1,5"], "c_prime"),
    (["none.c_prime=5,6"], "reflex off"),
    (["9.c_prime=5,6"], "no condition"),
    (["reflex.golgi=1,2"], "not a numeric reflex"),
])
def test_grid_errors(items: list[str], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_grid(items, PROTECTIVE, {}, [])


def test_a_key_fixed_and_swept_is_refused() -> None:
    with pytest.raises(ValueError, match="also fixed by --set"):
        parse_grid(["impact_force=1,2"], PROTECTIVE, {"impact_force": 3.0}, [])
    with pytest.raises(ValueError, match="also fixed by --set"):  # scoped to the swept experiment
        parse_grid(["impact_force=1,2"], PROTECTIVE, {"protective.impact_force": 3.0}, [])
    parse_grid(["impact_force=1,2"], PROTECTIVE, {"postural.impact_force": 3.0}, [])  # another's
    with pytest.raises(ValueError, match="take no experiment scope: --grid impact_force="):
        parse_grid(["protective.impact_force=1,2"], PROTECTIVE, {}, [])
    with pytest.raises(ValueError, match="also fixed by --plant-set"):
        parse_grid(["k_stiff=1,2"], PROTECTIVE, {}, ["k_stiff=3"])


class FakeRuns:
    """``execute``'s per-run runner without a network: the reflex keeps the joint off the limit
    only on seed 0 with a soft impact (impact_force < 100) and a stiff element (elastic_k > 500)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.seen: list[tuple[str, int, float, list[str]]] = []

    def __call__(self, spec: Any, base: Any, physical: list[str], port: int, started: Any) -> dict[str, Any]:
        force = spec.params["impact_force"]
        stiff = "elastic_k=1600.0" in physical
        with self.lock:
            self.seen.append((spec.cond.name, spec.seed, force, list(physical)))
        saved = spec.cond.reflex is not None and spec.seed == 0 and force < 100 and stiff
        metrics = {"max_elbow_pitch": -0.03 if saved else 0.001, "limit_reached": not saved,
                   "reflexes": {"9": 1} if spec.cond.reflex is not None else {}}
        triggers = {"c_prime": None if spec.cond.reflex is None else 15.0, "delta_f": [], "peak_delta_f": 3.0}
        return {lb: LimbOutcome(dict(metrics), triggers) for lb in spec.limbs}


def sweep_args(out: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sweep_cli.add_arguments(parser)
    return parser.parse_args(["protective", "--grid", "impact_force=60,140", "--grid", "elastic_k=400,1600",
                              "--seeds", "0-1", "--limb", "both", "--out", str(out), "--workers", "3",
                              "--plant-set", "k_stiff=6000", *extra])


def test_the_map_holds_the_fraction_of_runs_where_each_claim_holds(tmp_path: Path) -> None:
    cfg = sweep_cli.config_from_args(sweep_args(tmp_path))
    fake = FakeRuns()
    assert Sweep(cfg, sweep_cli.executor(cfg, None, fake), log=lambda _: None, progress_bar=False).run() == 0
    doc = json.loads((tmp_path / "map.json").read_text())
    assert [a["key"] for a in doc["axes"]] == ["impact_force", "elastic_k"] and doc["missing"] == []
    assert len(fake.seen) == 4 * 2 * 2 * 2  # points x conditions x seeds x arms
    assert all("k_stiff=6000" in phys for *_, phys in fake.seen)
    by_point = {(r["point"]["impact_force"], r["point"]["elastic_k"]): r for r in doc["points"]}
    never = "protective.limit_never_with_reflex"
    fractions = {k: r["claims"][never]["fraction"] for k, r in by_point.items()}
    assert fractions == {(60.0, 400.0): 0.0, (60.0, 1600.0): 0.5, (140.0, 400.0): 0.0, (140.0, 1600.0): 0.0}
    assert all(r["claims"]["protective.limit_without_reflex"]["fraction"] == 1.0 for r in doc["points"])
    assert by_point[(60.0, 1600.0)]["claims"][never]["evaluated"] == 4  # 2 seeds x 2 arms
    means = by_point[(60.0, 1600.0)]["metrics"]
    assert means["reflex.max_elbow_pitch"] == pytest.approx((-0.03 * 2 + 0.001 * 2) / 4)
    assert means["reflex.limit_reached"] == 0.5
    for claim in doc["claims"]:
        assert (tmp_path / f"claim_{claim}.png").stat().st_size > 0
    assert (tmp_path / "band.png").stat().st_size > 0
    # The reflex saved the joint in only half the runs anywhere: no protected band.
    assert [b["protected"] for b in doc["band"]] == [[], []]
    assert {b["elastic_k"]: b["F_none"] for b in doc["band"]} == {400.0: 60.0, 1600.0: 60.0}
    # Rerunning resumes: nothing left to run.
    again = FakeRuns()
    assert Sweep(cfg, sweep_cli.executor(cfg, None, again), log=lambda _: None, progress_bar=False,
                 plots=False).run() == 0
    assert again.seen == []


def test_a_different_sweep_in_the_same_directory_is_refused(tmp_path: Path) -> None:
    cfg = sweep_cli.config_from_args(sweep_args(tmp_path, "--conditions", "none"))
    Sweep(cfg, sweep_cli.executor(cfg, None, FakeRuns()), log=lambda _: None, progress_bar=False, plots=False)
    other = sweep_cli.config_from_args(sweep_args(tmp_path))
    with pytest.raises(ValueError, match="holds a different sweep"):
        Sweep(other, sweep_cli.executor(other, None, FakeRuns()), log=lambda _: None)


def test_command_line_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["sweep", "protective", "--grid", "nosuch=1,2", "--out", str(tmp_path)]) == 2
    assert "not a parameter of protective" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown runner"):
        runner_choice.resolve("threads")
    assert cli_main(["sweep", "protective", "--grid", "impact_force=1,2", "--conditions", "x",
                     "--out", str(tmp_path)]) == 2


def test_a_tiny_real_sweep_over_the_network(tmp_path: Path) -> None:
    """A 2 x 1 grid, one seed, the no-reflex condition only, one short impact: two real runs."""
    rc = cli_main(["sweep", "protective", "--grid", "impact_force=20,100", "--grid", "k_stiff=5000",
                   "--conditions", "none", "--set", "impacts=1", "--set", "settle=0.5", "--set", "tail=0.2",
                   "--out", str(tmp_path), "--workers", "2", "--no-progress"])
    assert rc == 0
    doc = json.loads((tmp_path / "map.json").read_text())
    assert doc["missing"] == [] and len(doc["points"]) == 2
    for row in doc["points"]:
        assert row["runs"] == 1 and row["failed_runs"] == []
        assert row["claims"]["protective.limit_never_with_reflex"]["fraction"] is None  # not run
        assert isinstance(row["metrics"]["none.max_elbow_pitch"], float)
    assert (tmp_path / "claim_protective.limit_without_reflex.png").is_file()
    for index, force in enumerate((20.0, 100.0)):  # each point's values reached its run
        run_dir = tmp_path / "points" / f"p{index:04d}" / "s0" / "left_arm" / "protective" / "none"
        assert (run_dir / "trace.npz").is_file()
        impacts = [d for d in json.loads((run_dir / "scenario.json").read_text())["disturbance"]
                   if d["kind"] == "impact"]
        assert [d["params"]["peak_force"] for d in impacts] == [force]
        identity = json.loads((run_dir / "outcome.json").read_text())["identity"]
        assert identity["plant_set"] == ["k_stiff=5000.0"] and identity["params"]["tail"] == 0.2


def test_the_protected_band_of_impact_force() -> None:
    def m(none: float, fired: float, reflex: float) -> dict[str, float]:
        return {"none.limit_reached": none, "reflex.fired": fired, "reflex.limit_reached": reflex}

    forces = [80.0, 20.0, 40.0, 60.0, 100.0, 120.0]  # any order
    rows = [m(1, 1, 0), m(0, 0, 0), m(0.75, 0.25, 1), m(1, 1, 0), m(1, 1, 1), m(1, 1, 0)]
    band = band_row(forces, rows)
    # 40 N reaches the limit without the reflex, which fires only from 60 N on: 60-80 N are
    # protected; 100 N is not; 120 N is again, but F_max ends the first stretch.
    assert band == {"F_none": 40.0, "F_trig": 60.0, "F_max": 80.0, "protected": [60.0, 80.0, 120.0]}
    none = band_row([20.0, 40.0], [m(0, 0, 0), None])
    assert none == {"F_none": None, "F_trig": None, "F_max": None, "protected": []}


def test_each_protective_point_has_one_outcome() -> None:
    def m(none: float, fired: float, reflex: float) -> dict[str, float]:
        return {"none.limit_reached": none, "reflex.fired": fired, "reflex.limit_reached": reflex}

    named = {OUTCOMES[outcome(x)] for x in [None]} | {OUTCOMES[outcome({"none.limit_reached": 1.0})]}
    assert named == {"not run"}
    assert OUTCOMES[outcome(m(0.25, 0, 0))] == "limit not reached"
    assert OUTCOMES[outcome(m(1, 0.25, 1))] == "reached, reflex silent"
    assert OUTCOMES[outcome(m(1, 0.75, 0.75))] == "reached, reflex fired too late"
    assert OUTCOMES[outcome(m(0.75, 1, 0.25))] == "protected"
    assert OUTCOMES[outcome(m(0, 1, 1))] == "reached only with the reflex"


def test_one_axis_gives_a_line_and_a_progress_bar(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    sweep_cli.add_arguments(parser)
    cfg = sweep_cli.config_from_args(parser.parse_args(
        ["protective", "--grid", "impact_force=60:140:3", "--out", str(tmp_path), "--workers", "2"]))
    lines: list[str] = []
    sweep = Sweep(cfg, sweep_cli.executor(cfg, None, FakeRuns()), log=lines.append, progress_bar=True)
    assert sweep.run() == 0
    err = capsys.readouterr().err
    assert "6/6" in err and "run" in err  # 3 points x 2 conditions
    doc = json.loads((tmp_path / "map.json").read_text())
    assert [r["point"] for r in doc["points"]] == [{"impact_force": f} for f in (60.0, 100.0, 140.0)]
    assert (tmp_path / "claim_protective.limit_never_with_reflex.png").stat().st_size > 0
    assert [b["F_none"] for b in doc["band"]] == [60.0]
    assert (tmp_path / "band.png").stat().st_size > 0  # one axis: one row of outcomes
