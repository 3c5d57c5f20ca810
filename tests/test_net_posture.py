"""The posture node in the process network (MuJoCo plant in lockstep, one limb process).

With feedback on and a constant θref different from the arm's posture, the 5 Hz joint-angle
feedback pulls the measured elbow angle E_p toward θref; bases are published every 10 ticks,
each announcing the next (next_seq = seq + 10).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from net_helpers import Collector, Net, key, run_scenario, write_scenario

from musclenet.protocol.messages import BaseReference

E_P = 3  # joint order S_p, S_r, S_y, E_p, E_y
TARGET = -1.25  # rad; the arm starts bent to -1.57


def test_posture_feedback_pulls_the_elbow_to_its_reference(tmp_path: Path) -> None:
    duration = 2.0
    scenario = write_scenario(tmp_path / "p.toml", "posture", duration, target=[
        {"t": 0.0, "limb": "left_arm", "joint_angle": [0.0, 0.0, 0.0, TARGET, 0.0], "feedback": 1}])
    seen: list[Collector] = []

    def watch(net: Net) -> None:
        seen.append(Collector(net.session(), key("left_arm", "base")))

    trace, _, _ = run_scenario(tmp_path, scenario, duration=duration, limbs=("left_arm",),
                               limb_args=("--no-reflex",), on_net=watch)
    tr = trace["left_arm"]
    q = tr["joint_angle"][:, E_P]
    seq = tr["seq"]
    err = np.abs(q - TARGET)
    at = {int(s): e for s, e in zip(seq, err, strict=True)}
    # the error at each 5 Hz feedback tick (ticks 100, 200, ...; 1.8 s is the last one)
    per_period = [at[k] for k in range(100, round(duration * 500), 100)]
    print("E_p error at the 5 Hz feedback ticks (rad):", np.round(per_period, 4))
    assert err[0] > 0.25
    # closer at every feedback period, then within 0.05 rad (the arm is slow: about 0.17 rad/s at
    # the calibrated defaults, whose tension loop is 4.1e-4 m/s per N; 0.25 rad/s before)
    assert all(b < a for a, b in zip(per_period, per_period[1:], strict=False)), per_period
    assert per_period[-1] < 0.05

    bases = seen[0].messages(BaseReference)
    assert [b.seq for b in bases] == list(range(0, round(duration * 500), 10))
    assert all(b.next_seq == b.seq + 10 for b in bases)
    assert list(tr["base_seq"]) == [b.seq for b in bases]
