"""The plant process killed (SIGKILL, issue 8): the limbs notice through liveliness, stop
commanding, and wait for a new plant or exit by ``--on-plant-loss``; the launcher reports it.

Real processes on loopback. In the first test the test's own session is the hub (so the
network outlives the plant); in the second the launcher runs plant + limbs from a launch file.
"""
from __future__ import annotations

import re
import signal
import time
from pathlib import Path

from fault_helpers import PY, Cluster, Node
from launch_helpers import kill_all, wait_gone

from musclenet.nodes.lab.bench.net import cpu_seconds
from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.session import NetworkOptions


def test_limbs_notice_a_killed_plant_and_wait_or_exit() -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    cl = Cluster()
    try:
        obs = cl.observe(NetworkOptions(listen=(hub,)))
        net = ("--connect", hub, "--listen", "tcp/127.0.0.1:0")
        plant_args = ("plant", "--driver", "mock", "--clock", "realtime", *net)
        plant = cl.start("plant", *plant_args)
        waiter = cl.start("left_arm", "limb", "--limb", "left_arm", "--on-plant-loss", "wait", *net)
        quitter = cl.start("right_arm", "limb", "--limb", "right_arm", "--on-plant-loss", "exit",
                           *net)
        for limb in (waiter, quitter):
            limb.wait_line("up:", 20)
        deadline = time.monotonic() + 10
        while min(obs.commands_after(lb, 0) for lb in ("left_arm", "right_arm")) < 100 \
                and time.monotonic() < deadline:  # both: one may have found the plant later
            time.sleep(0.05)
        assert obs.commands_after("right_arm", 0) >= 100, cl.dump()
        assert obs.commands_after("left_arm", 0) >= 100, cl.dump()

        t_kill = time.time_ns()
        plant.signal(signal.SIGKILL)
        assert plant.wait(5) == -signal.SIGKILL
        for name in ("left_arm", "right_arm"):
            lost = obs.wait_event("plant_lost", 5, lambda e, n=name: e.limb == n, context=cl.nodes)
            print(f"\nSIGKILL plant -> {name} plant_lost {(lost.stamp_ns - t_kill) / 1e6:.1f} ms")
        assert quitter.wait(10) == 0, quitter.output()
        # the waiting limb stays up and sends nothing (it has no frames to answer)
        time.sleep(0.3)
        t_quiet = time.time_ns()
        time.sleep(0.5)
        assert waiter.popen.poll() is None, waiter.output()
        assert obs.commands_after("left_arm", t_quiet) == 0
        # ... and waits without spinning (its plant queries once came back at once, in a loop)
        cpu0 = cpu_seconds(waiter.popen.pid)
        time.sleep(1.0)
        used = cpu_seconds(waiter.popen.pid) - cpu0
        assert used < 0.3, f"the waiting limb used {used:.2f} s of CPU in 1 s"
        # a new plant: the waiting limb finds it and commands again
        t_new = time.time_ns()
        cl.start("plant2", *plant_args)
        obs.wait_event("plant_back", 20, lambda e: e.limb == "left_arm", after_ns=t_new,
                       context=cl.nodes)
        deadline = time.monotonic() + 10
        while obs.commands_after("left_arm", t_new) < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert obs.commands_after("left_arm", t_new) >= 50, cl.dump()
        for limb in (waiter, quitter):
            assert "Traceback" not in limb.output() and "error" not in limb.output().lower(), \
                limb.output()
        assert waiter.stop() == 0
    finally:
        cl.close()


LAUNCH = """
[launch]
grace_period = 3.0
[network]
mode = "peer"
host = "127.0.0.1"
hub_port = 0
[[process]]
name = "plant"
command = "plant"
args = ["--driver", "mock", "--clock", "realtime"]
hub = true
restart = "on-failure"
max_restarts = 1
wait_ready = "running"
[[process]]
name = "left_limb"
command = "limb"
args = ["--limb", "left_arm", "--on-plant-loss", "exit"]
required = false
[[process]]
name = "right_limb"
command = "limb"
args = ["--limb", "right_arm", "--on-plant-loss", "wait"]
"""


def test_launcher_reports_a_killed_plant(tmp_path: Path) -> None:
    """The launcher says the plant was killed and restarts it (restart = "on-failure"); the
    limb with ``--on-plant-loss exit`` ends (0, not required), the waiting one finds the new
    plant; Ctrl-C then ends the launch cleanly."""
    launch = tmp_path / "launch.toml"
    launch.write_text(LAUNCH)
    launcher = Node("launch", [PY, "-m", "musclenet.nodes.cli", "launch", str(launch),
                               "--color", "never"])
    try:
        plant_pid = int(launcher.wait_match(r"started plant \(pid (\d+)\)", 30).group(1))
        launcher.wait_match(r"left_limb .*\] up:", 30)
        launcher.wait_match(r"right_limb .*\] up:", 30)
        time.sleep(0.3)
        kill_all([plant_pid])
        launcher.wait_match(r"right_limb .*plant_back", 30)
        launcher.wait_match(r"left_limb exited with code 0", 10)
        launcher.signal(signal.SIGINT)
        rc = launcher.wait(30)
    finally:
        launcher.stop(5)
    text = launcher.output()
    pids = [int(m) for m in re.findall(r"\(pid (\d+)\)", text)]
    assert "plant was killed by SIGKILL; restarting" in text, text
    assert re.search(r"left_limb\s+\| .*plant_lost", text), text
    assert "left_limb exited with code 0 (not required; the launch goes on)" in text, text
    assert re.search(r"right_limb\s+\| .*plant_lost", text), text
    assert "Traceback" not in text, text
    assert rc == 0, text
    assert wait_gone(pids, 5) == []
