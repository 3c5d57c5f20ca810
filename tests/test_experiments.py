"""Shortened runs of the paper's experiments on the real nodes in lockstep (composed, the default:
bit-identical to the process network, tests/test_composed_equivalence.py).

Each test asserts only the claims that the full runs (`musclenet experiment all`, see
docs/experiments.md) reproduce, with the tolerances stated there. The shortened runs use
fewer impacts and shorter tails; the physics and the reflex are the defaults.
"""
from __future__ import annotations

from pathlib import Path

from musclenet.nodes.lab.experiment.cli import run_condition
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.demo import default_deploy_dir


def _run(name: str, cond_name: str, tmp: Path, **overrides: float) -> dict:
    exp = EXPERIMENTS[name]
    cond = next(c for c in exp.conditions if c.name == cond_name)
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    limb = "right_arm" if name == "lift" else "left_arm"
    return run_condition(exp, cond, exp.params(overrides), limb, tmp, 0, base, [])


def test_postural_reflex_holds_the_elbow_against_the_impacts_and_leaves_it_flexed(tmp_path: Path) -> None:
    """Paper: drift 0.023 rad without reflex, 0.0025 rad with Δl=10 mm, Δt=1.0 s. At the
    calibrated defaults the impacts fire the reflex and the elbow no longer yields toward
    extension with it, but the contraction's friction leaves it ~0.02 rad more flexed, so the
    drift's size is not smaller (docs/experiments.md, "At the calibrated defaults")."""
    without = _run("postural", "0", tmp_path, impacts=3, tail=1.0)
    with_reflex = _run("postural", "2", tmp_path, impacts=3, tail=1.0)
    assert with_reflex["reflexes"], "the impacts must trigger the stretch reflex"
    assert not without["reflexes"]
    assert without["elbow_after"] > without["elbow_before"] + 0.005, without  # yields to extension
    assert with_reflex["elbow_after"] < with_reflex["elbow_before"] - 0.005, with_reflex  # held flexed


def test_feedback_reflex_reduces_peak_deflection(tmp_path: Path) -> None:
    """Paper: peak E-p -1.49 rad without reflex, -1.51 rad with Δt_loose = 5 s (smaller sag)."""
    without = _run("feedback", "0", tmp_path, tail=1.5)
    with_reflex = _run("feedback", "3", tmp_path, tail=1.5)
    assert with_reflex["reflexes"]
    assert with_reflex["peak_elbow_pitch"] < without["peak_elbow_pitch"] - 0.01, (with_reflex, without)


def test_protective_reflex_keeps_the_elbow_off_the_limit(tmp_path: Path) -> None:
    """Paper: without the reflex E-p exceeds the 0.0 rad limit, with it the limit is never
    reached. Reproduced at the calibrated defaults in 20 of 20 (seed, arm) runs. All five
    impacts: the elbow creeps toward the limit from one impact to the next, and only the later
    ones reach it without the reflex."""
    without = _run("protective", "none", tmp_path, tail=0.6)
    with_reflex = _run("protective", "reflex", tmp_path, tail=0.6)
    assert without["limit_reached"]
    assert "9" in with_reflex["reflexes"]
    assert not with_reflex["limit_reached"], with_reflex
    assert with_reflex["max_elbow_pitch"] < -0.01, with_reflex


def test_lift_angles_alike_with_and_without_reflex(tmp_path: Path) -> None:
    """Paper: joint angles before and after lifting alike with or without reflex."""
    without = _run("lift", "none", tmp_path, tail=1.0)
    with_reflex = _run("lift", "reflex", tmp_path, tail=1.0)
    assert abs(without["angle_before"] - with_reflex["angle_before"]) < 0.01
    assert abs(without["angle_after"] - with_reflex["angle_after"]) < 0.02
    assert without["angle_after"] < without["angle_before"] - 0.05, "the arms must have lifted"
