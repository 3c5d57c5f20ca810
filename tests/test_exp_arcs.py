"""The ``arcs`` experiment's definition and metrics (no network: synthetic traces)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from musclenet.nodes.lab.experiment import metrics as exp_metrics
from musclenet.nodes.lab.experiment.cli import limb_args
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
from musclenet.nodes.lab.experiment.report import write_table
from musclenet.protocol.messages import LimbInfo

INFO = LimbInfo(name="left_arm", muscle_names=("a", "b", "c"), muscle_numbers=(7, 9, 10),
                joint_names=("left_E_p",), joint_lower=(-2.4,), joint_upper=(0.0,),
                length_min=(0.1, 0.1, 0.1), length_max=(0.4, 0.4, 0.4), max_length_rate=0.1,
                max_tension=500.0, antagonists=((1, 2), (0,), (0,)))


def test_antagonist_pairs_and_cocontraction() -> None:
    pairs = exp_metrics.antagonist_pairs(INFO)
    assert pairs == [(0, 1), (0, 2)]
    f = np.array([[50.0, 80.0, 20.0], [100.0, 60.0, 150.0]])
    assert exp_metrics.cocontraction(f, pairs).tolist() == [50.0 + 20.0, 60.0 + 100.0]


def test_arcs_metrics_from_a_synthetic_trace() -> None:
    t = np.arange(0, 2.0, 0.002)
    tension = np.full((len(t), 3), 40.0)
    tension[(t > 1.2) & (t < 1.25), 1] = 170.0
    arr = {"t": t, "tension": tension, "joint_angle": np.full((len(t), 1), -0.04), "limb": "left_arm"}
    events = {"reflexes": [{"limb": "left_arm", "muscle": 9, "kind": "stretch"},
                           {"limb": "left_arm", "muscle": 9, "kind": "golgi"},
                           {"limb": "left_arm", "muscle": 7, "kind": "reciprocal"},
                           {"limb": "right_arm", "muscle": 9, "kind": "stretch"}]}
    m = exp_metrics.arcs(arr, events, INFO, 1.0, 2.0)  # type: ignore[arg-type]
    assert m["peak_tension"] == 170.0 and m["peak_muscle"] == 9
    assert m["cocontraction_peak"] == 80.0 and m["cocontraction_before"] == 80.0
    assert m["reflexes"] == {"9": 1} and m["golgi"] == {"9": 1} and m["reciprocal"] == {"7": 1}
    assert m["limit_reached"] is False


def test_arcs_conditions_become_limb_flags() -> None:
    exp = EXPERIMENTS["arcs"]
    names = [c.name for c in exp.conditions]
    assert names == ["stretch", "golgi", "reciprocal", "all", "delayed"]
    by = {c.name: limb_args(c, "left_arm") for c in exp.conditions}
    assert by["stretch"] == ("--limb", "left_arm")
    assert "--golgi" in by["golgi"] and "--reciprocal" not in by["golgi"]
    assert "--reciprocal" in by["all"] and "--golgi" in by["all"]
    assert "--stretch-delay" in by["delayed"]
    built = exp.build(exp.params({}), "left_arm")
    assert built["scenario"]["scenario"]["name"] == "arcs"
    assert [d["kind"] for d in built["scenario"]["disturbance"]] == ["fix_upper_arm", "impact", "impact"]


def test_table_has_no_paper_columns_for_arcs(tmp_path: Path) -> None:
    row = {"max_elbow_pitch": 0.001, "peak_tension": 160.0, "cocontraction_mean": 240.0,
           "cocontraction_peak": 250.0, "reflexes": {"9": 2}, "golgi": {}, "reciprocal": {"7": 2}}
    write_table({"arcs": {"stretch": row}}, tmp_path / "r.md")
    text = (tmp_path / "r.md").read_text()
    header = next(line for line in text.splitlines() if line.startswith("| condition"))
    assert "paper" not in header
    assert "| 0.001 | 160 | 240 | 250 | #9: 2 | none | #7: 2 |" in text


def test_feedback_load_held_is_the_flexors_extra_tension_at_the_end() -> None:
    t = np.arange(0, 4.0, 0.002)
    tension = np.full((len(t), 3), 40.0)
    tension[t >= 1.0, 1] += 90.0  # #9 takes the bag's load at the drop ...
    tension[t >= 1.0, 2] += 60.0  # ... and #10
    q = np.full((len(t), 1), -1.57)
    arr = {"t": t, "tension": tension, "joint_angle": q, "limb": "left_arm"}
    held = exp_metrics.feedback(arr, {"reflexes": []}, INFO, 1.0, 4.0)  # type: ignore[arg-type]
    assert held["load_held"] == pytest.approx(150.0)
    tension[t >= 2.5, 1:] = 40.0  # the bag slid off: back to the tensions before the drop
    fell = exp_metrics.feedback(arr, {"reflexes": []}, INFO, 1.0, 4.0)  # type: ignore[arg-type]
    assert fell["load_held"] == pytest.approx(0.0)
