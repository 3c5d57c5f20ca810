"""``musclenet conformance`` against real plant processes (loopback, a free port each, cleaned up by pid).

Realtime runs get slack (watchdog 0.3 s, margin 0.5 s, rate ±25 %): CI machines are loaded
and the probe is a Python process too; on a machine with more runnable work than cores
neither the frame rate nor gaps in the seq are judged (``_overloaded``). Lockstep runs are
exact.
"""
from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from musclenet.nodes.scenario.trace import Trace
from musclenet.plant.conformance.checks import format_table
from musclenet.plant.conformance.harness import PlantRun, check_plant_process
from musclenet.plant.conformance.probe import ProbeConfig
from musclenet.protocol.messages import SensorFrame
from musclenet.protocol.runtime.children import free_port

EXAMPLES = Path(__file__).resolve().parents[1] / "deploy" / "examples"
SLACK = ProbeConfig(wait_s=30.0, window_s=0.5, watchdog_s=0.3, margin_s=0.5, rate_tolerance=0.25)


def _overloaded() -> bool:
    """More runnable work than cores (1-minute load average): a realtime plant then ticks at
    the machine's speed, not its own (seen: 280 Hz of 500 with every seq in order, load ~20)."""
    return os.getloadavg()[0] > (os.cpu_count() or 1)


def _assert(results, skipped: set[str]) -> None:
    table = format_table(results)
    status = {r.name: r.status for r in results}
    detail = {r.name: r.detail for r in results}
    if "lockstep" in skipped and _overloaded():  # a realtime plant on an overloaded machine
        # a wall-clock rate is then a speed figure (the benchmarks report it); and its frames
        # are congestion DROP, so this process, starved too, may miss some (seen: 16 ticks of
        # both limbs at load ~30): gaps, but nothing out of order or mistimed. Enforced as
        # before on a machine with spare cores.
        seq = detail.get("seq_time", "")
        gaps_only = "more)" not in seq and all("tick(s) missing between" in issue
                                               for issue in seq.split("; "))
        for name, waived in (("frame_rate", True), ("seq_time", gaps_only)):
            if status.get(name) == "FAIL" and waived:
                print(f"{name} not judged at load {os.getloadavg()[0]:.1f}:\n{table}")
                status[name] = "PASS"
    assert all(status[n] == "SKIP" for n in skipped), table
    assert all(s == "PASS" for n, s in status.items() if n not in skipped), table


def test_mock_realtime_passes() -> None:
    _assert(check_plant_process(PlantRun(driver="mock"), SLACK), {"lockstep"})


def test_mujoco_lockstep_passes() -> None:
    results = check_plant_process(PlantRun(driver="mujoco", clock="lockstep"), SLACK)
    _assert(results, {"frame_rate"})
    assert "30 answers gave 30 steps" in {r.name: r.detail for r in results}["lockstep"]


def test_the_elbow3_example_passes() -> None:
    """The worked example of docs/drivers.md, uninstalled: importable from deploy/examples."""
    run = PlantRun(driver="elbow3.driver:Elbow3Driver", cwd=EXAMPLES, robot="elbow3")
    results = check_plant_process(run, SLACK)
    _assert(results, {"lockstep"})
    assert "elbow (3m/1j)" in results[0].detail


def test_replay_through_the_plant(tmp_path: Path) -> None:
    """The replay driver serves a recorded 3-muscle limb; only command_response cannot pass."""
    trace = Trace()
    for k in range(400):
        f = 20.0 + np.array([0.0, 1.0, 2.0]) + 0.01 * k
        trace.add(SensorFrame(limb="elbow", seq=k, t=k / 500, stamp_ns=0, tension=f, length=np.full(3, 0.2),
                              joint_angle=np.array([1.0]), ref_length=np.full(3, 0.19)))
    path = trace.save(tmp_path)
    cfg = replace(SLACK, skip=frozenset({"command_response"}))
    out = tmp_path / "cmds.npz"
    results = check_plant_process(PlantRun(driver="replay", clock="lockstep",
                                           options={"file": str(path), "loop": "1", "out": str(out)}), cfg)
    _assert(results, {"frame_rate", "command_response"})
    with np.load(out) as data:
        assert data["elbow/ref_length"].shape[1] == 3 and len(data["elbow/seq"]) > 100
        ref = data["elbow/ref_length"]
        assert np.isclose(ref[:, 0], 0.19 - 0.005, atol=1e-9).any()  # the probe's step on muscle 0
        np.testing.assert_array_equal(data["elbow/recorded_applied"], np.full_like(ref, 0.19))


def test_command_fails_without_a_plant() -> None:
    port = free_port()
    proc = subprocess.run([sys.executable, "-m", "musclenet.nodes.cli", "conformance", "--wait", "1",
                           "--connect", f"tcp/127.0.0.1:{port}"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "plant_info" in proc.stdout and "FAIL" in proc.stdout
    assert "needs plant_info" in proc.stdout
