"""deploy/multihost/ on one machine (issue 5): the router, plant-host and limb-host launch
files, each run by its own ``musclenet launch``, every node a Zenoh client of the router on
loopback. The limb host starts first (its clients wait for the router), then the router,
then the plant host, whose scenario ends the run: reflexes must have happened on both arms.

The launch and Zenoh files are used as shipped, copied to the test's folder with only the
router port (a free one), the scenario (a short one) and the output folders changed.

With root and ``ip``, ``test_multihost_in_network_namespaces`` runs the same three launches
in three network namespaces joined by veth pairs to a bridge, talking only through the
router's address (10.77.0.1).
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import pytest
from fault_helpers import PY, REPO, Node
from launch_helpers import wait_gone

from musclenet.protocol.runtime.children import free_port

SCENARIO = """
[scenario]
name = "multihost-short"
duration = 1.6

[[disturbance]]
t = 0.6
kind = "impact"
limb = "left_arm"

[[disturbance]]
t = 1.0
kind = "impact"
limb = "right_arm"
"""


def prepare(tmp_path: Path, router_host: str, port: int) -> Path:
    """A copy of deploy/multihost pointing at ``router_host:port``, a short scenario and tmp."""
    dest = tmp_path / "multihost"
    shutil.copytree(REPO / "deploy" / "multihost", dest)
    (tmp_path / "short.toml").write_text(SCENARIO)
    out = tmp_path / "runs"
    for path in [*dest.glob("*.toml"), *dest.glob("zenoh/*.json5")]:
        text = path.read_text()
        text = text.replace("127.0.0.1:7447", f"{router_host}:{port}")
        text = text.replace('host = "127.0.0.1"', f'host = "{router_host}"')
        text = text.replace("hub_port = 7447", f"hub_port = {port}")
        text = text.replace("deploy/scenarios/demo.toml", str(tmp_path / "short.toml"))
        text = text.replace("runs/multihost", str(out))
        path.write_text(text)
    return dest


def launch(name: str, file: Path, prefix: list[str] | None = None) -> Node:
    return Node(name, [*(prefix or []), PY, "-m", "musclenet.nodes.cli", "launch", str(file),
                       "--color", "never"])


def check_run(tmp_path: Path, plant_host: Node) -> None:
    summary = json.loads((tmp_path / "runs" / "summary.json").read_text())
    for limb in ("left_arm", "right_arm"):
        assert summary["limbs"][limb]["reflexes_total"] > 0, (limb, summary["limbs"][limb])
    assert "OK after" in plant_host.output()


def stop_all(nodes: list[Node]) -> list[int]:
    """SIGINT each launcher (each stops its own children); the pids of everything started."""
    for node in nodes:
        node.stop(timeout=15)
    pids = [n.pid for n in nodes]
    for node in nodes:
        pids += [int(p) for p in __import__("re").findall(r"\(pid (\d+)\)", node.output())]
    return pids


def test_multihost_launch_files_on_loopback(tmp_path: Path) -> None:
    port = free_port()
    files = prepare(tmp_path, "127.0.0.1", port)
    nodes: list[Node] = []
    try:
        limbs = launch("limb-host", files / "limb-host.toml")
        nodes.append(limbs)
        router = launch("router-host", files / "router.toml")
        nodes.append(router)
        router.wait_line("router listening", 30)
        plant = launch("plant-host", files / "plant-host.toml")
        nodes.append(plant)
        assert plant.wait(120) == 0, "\n".join(n.output()[-5000:] for n in nodes)
        check_run(tmp_path, plant)
        # the limbs saw the plant end and wait for a new one (their line may come after the
        # plant host's exit on a loaded machine: wait for it, do not just look)
        limbs.wait_line("plant_lost", 15)
        assert limbs.popen.poll() is None
        assert any(tmp_path.joinpath("runs").glob("recording.0000.rrd"))
    finally:
        # the limb host before the router, as on real hosts: its clients stop with their
        # router still there
        order = ("plant-host", "limb-host", "router-host")
        pids = stop_all(sorted(nodes, key=lambda n: order.index(n.name)))
    for node in nodes:
        assert node.popen.returncode == 0, node.output()[-3000:]
    assert wait_gone(pids, 5) == []


# -- network namespaces ------------------------------------------------------------------------

#: Names of this test run's namespaces and links carry our pid: two runs at once (several
#: suites share the machine) or a previous run's devices the kernel is still tearing down
#: would otherwise collide on fixed names (seen: "ip link add" failing with File exists, and
#: one run's clean-up deleting the other's namespaces). Interface names stay within 15 chars.
_TAG = f"{os.getpid() % 100_000:05d}"
NS = {role: f"mnet-{role}-{_TAG}" for role in ("router", "plant", "limbs")}
ADDR = {"router": "10.77.0.1", "plant": "10.77.0.2", "limbs": "10.77.0.3"}
BRIDGE = f"mnb{_TAG}"
VETH = {role: (f"mnh{i}{_TAG}", f"mnp{i}{_TAG}") for i, role in enumerate(NS)}


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: exit {done.returncode}: {done.stderr.strip()}")


def _cleanup_netns() -> None:
    for ns in NS.values():
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
    for host, _ in VETH.values():  # a pair whose peer never reached its namespace
        subprocess.run(["ip", "link", "del", host], capture_output=True, timeout=10)
    subprocess.run(["ip", "link", "del", BRIDGE], capture_output=True, timeout=10)


def _can_netns() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    probe = f"mnet-probe-{_TAG}"
    ok = subprocess.run(["ip", "netns", "add", probe], capture_output=True).returncode == 0
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ok


@contextlib.contextmanager
def namespaces():
    """Three namespaces on one bridge (10.77.0.0/24, the test's own addresses); always removed."""
    _cleanup_netns()
    try:
        _ip("link", "add", BRIDGE, "type", "bridge")
        _ip("link", "set", BRIDGE, "up")
        for role, ns in NS.items():
            _ip("netns", "add", ns)
            host, peer = VETH[role]
            _ip("link", "add", host, "type", "veth", "peer", "name", peer)
            _ip("link", "set", peer, "netns", ns)
            _ip("link", "set", host, "master", BRIDGE)
            _ip("link", "set", host, "up")
            _ip("-n", ns, "addr", "add", f"{ADDR[role]}/24", "dev", peer)
            _ip("-n", ns, "link", "set", peer, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield
    finally:
        _cleanup_netns()


@pytest.mark.skipif(not _can_netns(), reason="needs root and iproute2 (ip netns)")
def test_multihost_in_network_namespaces(tmp_path: Path) -> None:
    files = prepare(tmp_path, ADDR["router"], 7447)
    nodes: list[Node] = []
    with namespaces():
        try:
            router = launch("router-host", files / "router.toml",
                            ["ip", "netns", "exec", NS["router"]])
            nodes.append(router)
            router.wait_line("router listening on tcp/10.77.0.1:7447", 30)
            limbs = launch("limb-host", files / "limb-host.toml",
                           ["ip", "netns", "exec", NS["limbs"]])
            nodes.append(limbs)
            plant = launch("plant-host", files / "plant-host.toml",
                           ["ip", "netns", "exec", NS["plant"]])
            nodes.append(plant)
            assert plant.wait(120) == 0, "\n".join(n.output()[-5000:] for n in nodes)
            check_run(tmp_path, plant)
        finally:
            pids = stop_all(list(reversed(nodes)))
            assert wait_gone(pids, 5) == []
    for node in nodes:
        assert node.popen.returncode in (0, -signal.SIGINT), node.output()[-3000:]
