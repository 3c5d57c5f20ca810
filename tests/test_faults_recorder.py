"""The recorder SIGKILLed and restarted mid-run (issue 8).

Real processes on loopback: plant (mock driver, lockstep, waiting for the recorder before
tick 0 so it is a registered node), both limbs, the recorder with ``--segment 1``. The
recorder is SIGKILLed: the plant keeps ticking (the recorder owes no answers, so lockstep
never waits for it; no deadline is missed), every completed segment of the killed recording
passes ``rerun rrd verify`` (the open one lacks its footer, as any killed .rrd does), and a
restarted recorder records on and finalizes its file.
"""
from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from fault_helpers import Cluster

from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.session import NetworkOptions


def rerun_binary() -> str:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def verify(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([rerun_binary(), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=60)


def test_recorder_killed_and_restarted(tmp_path: Path) -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    net = ("--connect", hub, "--listen", "tcp/127.0.0.1:0")
    cl = Cluster()
    try:
        plant = cl.start("plant", "plant", "--driver", "mock", "--clock", "lockstep",
                         "--control-hz", "200", "--deadline", "0.5",
                         "--wait-for", "left_arm,right_arm,recorder", "--listen", hub)
        plant.wait_line("waiting for", 30)
        for limb in ("left_arm", "right_arm"):
            cl.start(limb, "limb", "--limb", limb, *net)
        first = tmp_path / "first" / "recording.rrd"
        rec = cl.start("recorder", "record", "--out", str(first), "--segment", "1", "--no-3d",
                       *net)
        plant.wait_line("running", 30)
        obs = cl.observe(NetworkOptions(connect=(hub,)))
        rec.wait_line(f"{first.with_name('recording.0001.rrd')} complete", 30)
        t_kill = time.time_ns()
        rec.signal(signal.SIGKILL)
        assert rec.wait(5) == -signal.SIGKILL
        # the robot side does not notice: the plant ticks on at full speed
        time.sleep(0.2)
        seq = obs.last_seq("left_arm")
        time.sleep(1.0)
        assert obs.last_seq("left_arm") > seq + 100, cl.dump()
        down = obs.wait_event("node_down", 5, lambda e: "recorder" in e.text, after_ns=t_kill,
                              context=cl.nodes)
        print(f"\nSIGKILL recorder -> plant's node_down {(down.stamp_ns - t_kill) / 1e6:.1f} ms")
        # every completed segment is a valid recording; the open one is not (no footer)
        segments = sorted(first.parent.glob("recording.*.rrd"))
        assert len(segments) >= 3, segments
        for path in segments[:-1]:
            r = verify(path)
            assert r.returncode == 0, (path, r.stdout, r.stderr)
        assert verify(segments[-1]).returncode != 0  # documents why segments exist
        # a restarted recorder joins the running robot
        second = tmp_path / "second" / "recording.rrd"
        rec2 = cl.start("recorder2", "record", "--out", str(second), "--no-3d", *net)
        rec2.wait_line("plant info", 30)
        time.sleep(0.5)
        assert rec2.stop() == 0, rec2.output()
        r = verify(second)
        assert r.returncode == 0, (r.stdout, r.stderr)
        stats = json.loads((second.parent / "recorder_stats.json").read_text())
        assert stats["samples"] > 100
        assert plant.stop() == 0
        summary = json.loads(re.search(r"\[plant\] summary (\{.*\})", plant.output()).group(1))
        assert summary["deadline_misses"] == 0, summary
    finally:
        cl.close()
