"""The router SIGKILLed and restarted mid-run (issue 8), every node a client of it.

Real processes on loopback, realtime clock (the plant does not wait for anyone): router,
plant (mock driver), both limbs, and the test's own client session. The router is killed
and, 0.5 s later, started again on the same port. The clients reconnect by themselves: the
plant kept ticking through the outage (its seq jumped on), sensor frames and commands
resume, the plant saw the limbs go and come back, and a limb that saw the plant go
(``plant_lost``; usually, not always) found it again (``plant_back``).
"""
from __future__ import annotations

import signal
import time

from fault_helpers import Cluster

from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.session import NetworkOptions


def test_clients_reconnect_after_a_router_restart() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    net = ("--mode", "client", "--connect", endpoint)
    cl = Cluster()
    try:
        router = cl.start("router", "router", "--listen", endpoint)
        router.wait_line("router listening", 30)
        plant = cl.start("plant", "plant", "--driver", "mock", "--clock", "realtime", *net)
        limbs = [cl.start(n, "limb", "--limb", n, *net) for n in ("left_arm", "right_arm")]
        for limb in limbs:
            limb.wait_line("up:", 30)
        obs = cl.observe(NetworkOptions(mode="client", connect=(endpoint,)))
        deadline = time.monotonic() + 10
        while obs.commands_after("left_arm", 0) < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        seq_before = obs.last_seq("left_arm")
        assert seq_before > 0, cl.dump()

        t_kill = time.time_ns()
        router.signal(signal.SIGKILL)
        assert router.wait(5) == -signal.SIGKILL
        time.sleep(0.5)
        router2 = cl.start("router2", "router", "--listen", endpoint)
        router2.wait_line("router listening", 30)
        t_up = time.time_ns()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (
                obs.frames_after("left_arm", t_up) > 50 and obs.frames_after("right_arm", t_up) > 50
                and obs.commands_after("left_arm", t_up) > 50
                and obs.commands_after("right_arm", t_up) > 50):
            time.sleep(0.02)
        # received (polled every 20 ms) after the restart, stamped after it by the plant
        first = min(r for t, _, r in obs.frames["left_arm"] if t >= t_up)
        print(f"\nrouter restarted -> first new sensor frame at a client {(first - t_up) / 1e6:.0f} ms "
              f"(outage from the kill: {(first - t_kill) / 1e6:.0f} ms)")
        assert obs.commands_after("right_arm", t_up) > 50, cl.dump()
        # the plant ticked on through the outage
        assert obs.last_seq("left_arm") > seq_before + 200
        for limb in limbs:  # a limb that saw the plant go (not always: a race) saw it come back
            if limb.find("plant_lost") is not None:
                limb.wait_line("plant_back", 10)
        assert "controller_lost" in plant.output() and plant.popen.poll() is None
        assert plant.stop() == 0, plant.output()
    finally:
        cl.close()
