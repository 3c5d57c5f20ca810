"""`musclenet bench`: the synthetic driver, the latency-log analysis, and a tiny full run.

These tests check behaviour and the JSON shape, never speed (the machine may be loaded).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from musclenet.nodes.lab.bench import cli as bench
from musclenet.plant.drivers.synthetic import SyntheticDriver, limb_names
from musclenet.plant.registry import make_driver


def test_synthetic_driver_jumps_on_its_timetable() -> None:
    drv = make_driver("synthetic", {"limbs": "3", "muscles": "4", "jump_every": "5", "seed": "0",
                                    "control_hz": "500"})
    assert isinstance(drv, SyntheticDriver)
    desc = drv.describe()
    assert [lb.name for lb in desc.limbs] == ["limb0", "limb1", "limb2"]
    assert all(lb.n_muscles == 4 for lb in desc.limbs)
    drv.activate()
    prev = drv.read(0.0, 0.0)
    jumps = []
    for k in range(1, 21):
        cur = drv.read(k / 500.0, 1 / 500.0)
        df = cur["limb1"].tension - prev["limb1"].tension
        if (df > 15.0).any():
            jumps.append((k, int(np.flatnonzero(df > 15.0)[0])))
        prev = cur
    assert jumps == [(5, 1), (10, 2), (15, 3), (20, 0)]
    refs = drv.write(0.0, 0.002, {"limb0": np.full(4, 0.3)})
    assert np.array_equal(refs["limb0"], np.full(4, 0.3))
    assert np.array_equal(drv.read(0.002, 0.002)["limb0"].length, np.full(4, 0.3))
    assert limb_names(2) == ("left_arm", "right_arm")


def test_synthetic_driver_refuses_bad_options() -> None:
    with pytest.raises(ValueError):
        make_driver("synthetic", {"wheels": "4"})
    with pytest.raises(ValueError):
        make_driver("synthetic", {"limbs": "0"})


def test_latencies_split_reflex_from_ordinary_commands(tmp_path) -> None:
    # two limbs; limb 0 reflexes at its 2nd and 4th command, limb 1 at its 3rd
    limb = np.array([0, 1, 0, 1, 0, 1, 0, 1])
    n_active = np.array([0, 0, 1, 0, 0, 2, 1, 2])
    stamp = np.arange(8) * 1_000_000
    take = stamp + np.array([100, 200, 300, 400, 500, 600, 700, 800]) * 1000
    path = tmp_path / "lat.npz"
    np.savez(path, limbs=np.array(["a", "b"]), limb=limb, seq=np.arange(8), frame_stamp_ns=stamp,
             recv_ns=take, take_ns=take, n_active=n_active)
    reflex, ordinary = bench.latencies(str(path))
    assert sorted(reflex.tolist()) == [300.0, 600.0, 700.0]
    assert sorted(ordinary.tolist()) == [100.0, 200.0, 400.0, 500.0, 800.0]
    p = bench.pcts(reflex)
    assert p["n"] == 3 and p["p50"] == 600.0


def _finite_numbers(obj, path="") -> list[str]:
    bad = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            bad += _finite_numbers(v, f"{path}/{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            bad += _finite_numbers(v, f"{path}[{i}]")
    elif isinstance(obj, float) and not math.isfinite(obj):
        bad.append(path)
    return bad


def test_quick_bench_writes_the_documented_json(tmp_path) -> None:
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "musclenet.nodes.cli", "bench", "--quick", "--out", str(out),
                           "--workdir", str(tmp_path / "runs")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    r = json.loads(out.read_text())
    for key in ("zenoh_rtt_us", "reflex_latency_us", "command_latency_us"):
        assert {"p50", "p99", "p999"} <= set(r[key]), key
        assert 0 < r[key]["p50"] <= r[key]["p99"] <= r[key]["p999"], key
    assert r["reflex_latency_us"]["n"] > 0 and r["command_latency_us"]["n"] > 0
    assert r["lockstep_rtf"] > 0 and r["plant_alone_rtf"] > 0
    assert r["composed_rtf"] > 0 and r["composed"]["ticks"] == round(r["meta"]["lockstep_s"] * 500)
    assert r["composed"]["deadline_misses"] == 0
    rec = r["recorder"]
    assert rec["drops"] == rec["lockstep"]["drops"] + rec["realtime"]["drops"]
    assert rec["lockstep"]["drops"] == 0, rec["lockstep"]  # every stream BLOCK: nothing may be lost
    for run in ("lockstep", "realtime"):
        assert rec[run]["streams"], run
        for key, counts in rec[run]["streams"].items():
            if run == "realtime" and key.endswith("/sensors"):
                # a realtime plant's frames are congestion DROP (docs/protocol.md §3.1): a
                # recorder starved of CPU (it runs SCHED_IDLE) may lose some under load; how
                # many is the bench's figure to report, not this test's to assert
                assert 0 < counts["received"] <= counts["published"], (run, key, counts)
            else:  # BLOCK streams, and since NodeRuntime.close flushes, their ends too
                assert counts["received"] == counts["published"], (run, key, counts)
        assert 0 <= rec[run]["cpu_share"] <= 2.0
    assert r["scaling"] and {"limbs", "muscles", "lockstep_ticks_per_s", "reflex_latency_p99_us"} <= set(
        r["scaling"][0])
    m = r["meta"]
    assert m["cores"] >= 1 and m["versions"]["eclipse-zenoh"]
    assert not _finite_numbers({k: v for k, v in r.items() if k != "meta"})
    assert "reflex latency" in proc.stdout


def test_composed_bench_pairs_plant_alone_with_composed(tmp_path) -> None:
    from musclenet.nodes.cli import main as cli_main

    out = tmp_path / "composed.json"
    args = ["bench", "--composed", "1", "--quick", "--out", str(out), "--workdir", str(tmp_path)]
    assert cli_main(args) == 0
    pair = json.loads(out.read_text())["pairs"][0]
    assert pair["plant_alone_rtf"] > 0 and pair["composed_rtf"] > 0 and pair["composed_cpu_us_per_tick"] > 0
    assert abs(pair["vs_plant_alone"] - pair["composed_rtf"] / pair["plant_alone_rtf"]) < 0.01
    assert set(pair["tick_phase_p50_us"]) == {"publish", "collect", "step"}
    assert cli_main(["bench", "--composed", "0", "--out", str(out)]) == 2
