"""A limb process frozen with SIGSTOP (issue 8): detected, held, and the run goes on or stops.

Real processes on loopback: the plant (mock driver) as the hub, both limbs, and the test's
own observing session. Lockstep: the frozen limb misses ``--deadline`` (0.1 s) ticks; after
``--miss-limit`` (3) it is ``unresponsive`` and no longer waited for, so the plant ticks on
(``run_continues``) or ends the run with exit code 3 (``run_stopping``). Realtime: the
watchdog (0.1 s) holds the limb. With a 1 s lease the frozen limb's token also goes
(``node_down``). Detection times (SIGSTOP to the event's stamp) are printed for
docs/reliability.md.
"""
from __future__ import annotations

import signal
import time

import pytest
from fault_helpers import Cluster

from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.session import NetworkOptions

LEASE_MS = "1000"


def start_robot(cl: Cluster, clock: str, policy: str) -> str:
    hub = f"tcp/127.0.0.1:{free_port()}"
    plant = cl.start("plant", "plant", "--driver", "mock", "--clock", clock, "--deadline", "0.1",
                     "--miss-limit", "3", "--watchdog", "0.1", "--on-unresponsive", policy,
                     "--wait-for", "left_arm,right_arm", "--listen", hub, "--lease-ms", LEASE_MS)
    plant.wait_line("waiting for", 20)
    for limb in ("left_arm", "right_arm"):
        cl.start(limb, "limb", "--limb", limb, "--connect", hub, "--listen", "tcp/127.0.0.1:0",
                 "--lease-ms", LEASE_MS)
    plant.wait_line("running", 20)
    return hub


def ms(ns: int) -> float:
    return ns / 1e6


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_sigstopped_limb_is_detected_and_the_run_continues(clock: str) -> None:
    cl = Cluster()
    try:
        hub = start_robot(cl, clock, "continue")
        obs = cl.observe(NetworkOptions(connect=(hub,)))
        plant, left = cl.nodes[0], cl.nodes[1]
        time.sleep(0.5)
        assert obs.last_seq("right_arm") > 0, cl.dump()
        t_stop = time.time_ns()
        left.signal(signal.SIGSTOP)
        is_left = lambda e: e.limb == "left_arm" or "left_arm" in e.text  # noqa: E731
        hold = obs.wait_event("watchdog_hold", 5, is_left, after_ns=t_stop, context=cl.nodes)
        if clock == "lockstep":
            bad = obs.wait_event("unresponsive", 5, is_left, context=cl.nodes)
            print(f"\n[{clock}] SIGSTOP -> watchdog_hold {ms(hold.stamp_ns - t_stop):.0f} ms, "
                  f"-> unresponsive {ms(bad.stamp_ns - t_stop):.0f} ms")
        else:
            print(f"\n[{clock}] SIGSTOP -> watchdog_hold {ms(hold.stamp_ns - t_stop):.0f} ms")
        verdict = obs.wait_event("run_continues", 5, after_ns=t_stop, context=cl.nodes)
        assert "left_arm" in verdict.text
        plant.wait_line("run_continues", 2)  # the log line says it too
        # the plant keeps ticking without the frozen limb
        seq = obs.last_seq("right_arm")
        time.sleep(0.5)
        assert obs.last_seq("right_arm") > seq + 50, cl.dump()
        # the lease ends the frozen process's session: its token goes
        down = obs.wait_event("node_down", 5, lambda e: "left_arm" in e.text, context=cl.nodes)
        print(f"[{clock}] SIGSTOP -> node_down (lease {LEASE_MS} ms) "
              f"{ms(down.stamp_ns - t_stop):.0f} ms")
        assert plant.popen.poll() is None
        # thawed, the limb comes back (its session reconnects) and is commanded again
        left.signal(signal.SIGCONT)
        obs.wait_event("node_up", 10, lambda e: "left_arm" in e.text, after_ns=down.stamp_ns,
                       context=cl.nodes)
        assert plant.stop() == 0, plant.output()
        print(plant.find("summary").text)
    finally:
        cl.close()


def test_sigstopped_limb_stops_the_run_by_policy() -> None:
    cl = Cluster()
    try:
        hub = start_robot(cl, "lockstep", "stop")
        obs = cl.observe(NetworkOptions(connect=(hub,)))
        plant, left = cl.nodes[0], cl.nodes[1]
        time.sleep(0.3)
        t_stop = time.time_ns()
        left.signal(signal.SIGSTOP)
        stopping = obs.wait_event("run_stopping", 5, context=cl.nodes)
        assert "left_arm" in stopping.text
        assert plant.wait(10) == 3, plant.output()
        assert "run_stopping" in plant.output() and "plant_stopped" in plant.output()
        print(f"\n[lockstep, stop] SIGSTOP -> run_stopping {ms(stopping.stamp_ns - t_stop):.0f} ms")
    finally:
        cl.close()
