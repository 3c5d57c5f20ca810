"""A node's close delivers what it sent, even to an observer that is not reading just then.

Closing a Zenoh session can drop what is still queued for a peer that is not reading. Under
load a lockstep plant finished while its scenario observer (``SCHED_IDLE``) got no CPU, and
the trace lost every frame after the ones the observer's socket held (the posture test
"missed tick 300"). ``NodeRuntime.close`` now first asks every node's ``info`` at the
lowest priority (``NodeRuntime.flush``), whose answer comes only after everything queued
before it. Here the observer (a real scenario process) is frozen with SIGSTOP from the
plant's first tick until 2.5 s later; the mock plant's 1000 ticks take ~0.2 s, so it closes
while the observer is frozen. Without the flush the trace held 122-125 of 1000 frames per
limb (4 runs); with it, all 1000 (4 runs).
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from net_helpers import network, write_scenario

from musclenet.nodes.scenario.trace import load

DURATION = 2.0  # s of sim: 1000 ticks at 500 Hz
STALL_S = 2.5  # below the flush's 3 s bound (FLUSH_TIMEOUT_S in protocol/runtime/node.py)


def test_a_plant_closing_while_its_observer_is_frozen_loses_it_no_frame(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path / "quiet.toml", "quiet", DURATION)
    out = tmp_path / "run"
    with network() as net:
        plant = net.start("plant", "plant", "--driver", "mock", "--clock", "lockstep",
                          "--duration", str(DURATION), "--wait-for", "scenario", hub=True)
        plant.wait_line("waiting for", 60)
        observer = net.start("scenario", "scenario", str(scenario), "--out", str(out))
        plant.wait_line("[plant] running", 60)
        observer.signal(signal.SIGSTOP)
        try:
            time.sleep(STALL_S)
            assert "stopped after 1000 ticks" in plant.output, net.dump()  # closed while frozen
        finally:
            os.kill(observer.pid, signal.SIGCONT)
        assert plant.wait(30) == 0, net.dump()
        assert observer.wait(30) == 0, net.dump()
    trace, _ = load(out)
    for limb, rows in trace.items():
        assert list(rows["seq"]) == list(range(1000)), (limb, len(rows["seq"]))
