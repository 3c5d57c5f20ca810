"""The plant process over Zenoh (mock driver): the command gate, the watchdog, shutdown.

* Bad commands (wrong shape, NaN, out of range, another limb's, an unknown limb's key) are
  counted, reported as NodeEvents and never applied; so is a second, different command for a
  tick already taken (a conflict); a big reference step is slew-limited.
* Realtime watchdog: a SIGKILLed limb process is held at once (controller_lost) while the
  other limb goes on; a restarted limb process takes over again (watchdog_resume).
* SIGINT / SIGTERM stop the plant with exit code 0 and its summary line.
"""
from __future__ import annotations

import json
import signal
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from net_helpers import (
    ROBOT,
    ROOT,
    Collector,
    key,
    network,
    raw_from,
    wait_until,
)

from musclenet.protocol.codec import encode
from musclenet.protocol.messages import (
    BaseReference,
    MuscleCommand,
    NodeEvent,
    NodeStatus,
    SensorFrame,
)

N = 10  # muscles per limb
REST = 0.25  # the mock's initial reference (m)
MAX_STEP = 0.12 / 500.0  # the mock's max_length_rate * dt (m per tick)


def frames_of(col: Collector, limb: str) -> list[SensorFrame]:
    return [m for m in col.messages(SensorFrame) if m.limb == limb]


def summary_of(output: str) -> dict:
    line = next(ln for ln in output.splitlines() if ln.startswith("[plant] summary "))
    return json.loads(line.removeprefix("[plant] summary "))


def test_plant_gate_rejects_bad_commands_and_slew_limits(tmp_path) -> None:  # noqa: ANN001
    with network() as net:
        plant = net.start("plant", "plant", "--driver", "mock", "--clock", "realtime",
                          "--watchdog", "10", hub=True)
        plant.wait_line("[plant] running", 30)
        s = net.session()
        sensors = Collector(s, key("left_arm", "sensors"))
        plant_events = Collector(s, key("plant", "events"))
        status = Collector(s, key("plant", "status"))
        pub = s.declare_publisher(key("left_arm", "command"))
        pub_unknown = s.declare_publisher(key("leg", "command"))
        wait_until(lambda: pub.matching_status.matching and frames_of(sensors, "left_arm"), 20,
                   "the plant's subscription and frames")
        seq = [frames_of(sensors, "left_arm")[-1].seq]

        def command(ref, limb: str = "left_arm") -> MuscleCommand:
            # a frame newer than the last command's: a command answers a frame already published
            seq[0] = wait_until(lambda: (s := frames_of(sensors, "left_arm")[-1].seq) > seq[0] and s,
                                10, "a newer frame")
            return MuscleCommand(limb=limb, seq=seq[0], t=seq[0] / 500.0, stamp_ns=time.time_ns(),
                                 ref_length=np.asarray(ref, dtype=np.float64))

        def applied_after(t_sent: float, n: int = 25) -> list[np.ndarray]:
            """ref_length of the frames received after t_sent (waiting for n of them)."""
            def got():
                rows = [m.ref_length for t, _, m in sensors.items
                        if t > t_sent and isinstance(m, SensorFrame)]
                return rows if len(rows) >= n else None
            sensors.poll()
            return wait_until(lambda: (sensors.poll(), got())[1], 10, "frames")

        # a valid small step is applied as is (the baseline for the bad ones below)
        good = np.full(N, REST) + 0.0001
        t0 = time.monotonic()
        taken = command(good)
        pub.put(encode(taken))
        rows = applied_after(t0)
        np.testing.assert_array_equal(rows[-1], good)

        # for the tick just taken, a copy is a mere duplicate; a different command is a
        # conflict (two publishers, or a forgery): dropped, counted and reported
        pub.put(encode(taken))
        t_sent = time.monotonic()
        pub.put(encode(replace(taken, ref_length=good + 0.0002)))
        ev = plant_events.wait_for(lambda e: isinstance(e, NodeEvent) and e.kind == "bad_input"
                                   and "second, different command" in e.text, 5, "the conflict")
        assert ev.data["count"] == 1, ev
        for row in applied_after(t_sent, n=10):
            np.testing.assert_array_equal(row, good, err_msg="the conflicting command was applied")

        bad = good + 0.001  # would move the limb if any bad command were applied
        wrong_shape = encode(command(bad[:9]))
        nan = bad.copy()
        nan[3] = np.nan
        nan_bytes = raw_from(command(bad), ref_length=nan)  # the encoder refuses NaN
        out_of_range = bad.copy()
        out_of_range[5] = 0.70  # length_max is 0.60
        cases = [
            ("wrong shape", pub, wrong_shape, "9 elements"),
            ("NaN", pub, nan_bytes, "non-finite"),
            ("out of range", pub, encode(command(out_of_range)), "outside"),
            ("wrong limb", pub, encode(command(bad, limb="right_arm")), "'right_arm'"),
            ("unknown limb key", pub_unknown, encode(command(bad, limb="leg")), "no limb 'leg'"),
        ]
        for i, (what, p, payload, text) in enumerate(cases, start=1):
            time.sleep(1.05)  # bad_input events are rate-limited to one a second per kind
            t_sent = time.monotonic()
            p.put(payload)
            ev = plant_events.wait_for(lambda e, text=text: isinstance(e, NodeEvent) and
                                       e.kind == "bad_input" and text in e.text, 5, f"event for {what}")
            assert ev.data["count"] == i, (what, ev)
            for row in applied_after(t_sent, n=10):
                np.testing.assert_array_equal(row, good, err_msg=f"{what} was applied")
        st = status.wait_for(lambda m: isinstance(m, NodeStatus) and
                             m.counters.get("dropped_command", 0) == len(cases), 5, "status counters")
        assert st.counters["dropped_command"] == len(cases)

        # a step of 5 mm is slew-limited to max_length_rate * dt per tick
        target = good + 0.005
        t_sent = time.monotonic()
        pub.put(encode(command(target)))
        wait_until(lambda: np.array_equal(frames_of(sensors, "left_arm")[-1].ref_length, target), 5,
                   "the applied reference to reach the target")
        frames = sorted((m for t, _, m in sensors.items if t > t_sent and isinstance(m, SensorFrame)),
                        key=lambda m: m.seq)
        # per tick between received frames: a realtime plant's frames are congestion DROP, so
        # under load some never reach this session, and a pair may be several ticks apart
        steps = np.asarray([(b.ref_length - a.ref_length) / (b.seq - a.seq)
                            for a, b in zip(frames, frames[1:], strict=False) if b.seq > a.seq])
        assert steps.max() <= MAX_STEP + 1e-12 and steps.min() >= -1e-12
        assert np.isclose(steps.max(), MAX_STEP, rtol=1e-6)  # the limiter was what held it back
        # the ramp took at least 5 mm / MAX_STEP ticks: from the last frame still at `good` to
        # the first at the target (a lost frame at either end only makes the span longer)
        every = frames_of(sensors, "left_arm")
        there = min(m.seq for m in every if np.array_equal(m.ref_length, target))
        still = max(m.seq for m in every if m.seq < there and np.array_equal(m.ref_length, good))
        assert there - still >= 0.005 / MAX_STEP, (still, there)
        assert plant.stop() == 0
    summary = summary_of(plant.output)
    assert summary["rejected_commands"] == 3  # shape, range, limb (NaN fails decoding; leg: no limb)
    assert summary["dropped"]["dropped_command"] == len(cases)
    assert summary["dropped"]["dropped_conflicting_command"] == 1
    assert summary["applied_commands"] == 2


def triangle(t: float, amplitude: float = 0.005, period: float = 0.5) -> float:
    x = (t / period) % 1.0
    return amplitude * (4 * x - 1 if x < 0.5 else 3 - 4 * x)


def test_watchdog_holds_a_killed_limb_and_resumes_on_restart() -> None:
    with network() as net:
        plant = net.start("plant", "plant", "--driver", "mock", "--clock", "realtime",
                          "--watchdog", "0.1", hub=True)
        plant.wait_line("[plant] running", 30)
        s = net.session()
        sensors = Collector(s, f"{ROOT}/{ROBOT}/*/sensors")
        commands = Collector(s, key("right_arm", "command"))
        plant_events = Collector(s, key("plant", "events"))
        bases = {lb: s.declare_publisher(key(lb, "base")) for lb in ("left_arm", "right_arm")}
        left = net.start("left", "limb", "--limb", "left_arm")
        net.start("right", "limb", "--limb", "right_arm")
        stop = threading.Event()
        t_start = time.monotonic()

        def feed() -> None:  # moving bases, so that holding is visible
            seq = 0
            while not stop.is_set():
                seq += 1
                off = triangle(time.monotonic() - t_start)
                for lb, p in bases.items():
                    p.put(encode(BaseReference(limb=lb, seq=seq, t=seq / 500.0, stamp_ns=0,
                                               ref_length=np.full(N, REST + off))))
                time.sleep(0.005)

        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        try:
            for lb in ("left_arm", "right_arm"):
                wait_until(lambda lb=lb: len({round(float(f.ref_length[0]), 6) for f in
                                              frames_of(sensors, lb)[-50:]}) > 5, 20,
                           f"{lb} to follow its moving base")
            t_kill = time.monotonic()
            kill_ns = time.time_ns()
            left.signal(signal.SIGKILL)
            lost = plant_events.wait_for(lambda e: isinstance(e, NodeEvent) and e.limb == "left_arm" and
                                         e.kind in ("controller_lost", "watchdog_hold"), 2, "the hold")
            detect_s = (lost.stamp_ns - kill_ns) / 1e9
            print(f"watchdog: {lost.kind} {detect_s * 1e3:.1f} ms after SIGKILL "
                  f"(seen by the test {1e3 * (time.monotonic() - t_kill):.1f} ms after)")
            assert detect_s < 0.1, lost
            time.sleep(0.4)
            left_frames = [f for f in frames_of(sensors, "left_arm") if f.seq > lost.seq + 1]
            assert len(left_frames) > 100
            held = left_frames[0].ref_length
            for f in left_frames:
                np.testing.assert_array_equal(f.ref_length, held)
            right_frames = [f for f in frames_of(sensors, "right_arm") if f.seq > lost.seq + 1]
            assert len({round(float(f.ref_length[0]), 7) for f in right_frames}) > 20  # still moving
            assert max(c.seq for c in commands.messages(MuscleCommand)) > lost.seq + 100
            assert not [e for e in plant_events.messages(NodeEvent)
                        if e.limb == "right_arm" and e.kind == "controller_lost"]

            # a new limb process takes over
            net.start("left2", "limb", "--limb", "left_arm")
            resumed = plant_events.wait_for(lambda e: isinstance(e, NodeEvent) and e.kind ==
                                            "watchdog_resume" and e.limb == "left_arm", 30, "resume")
            time.sleep(0.3)
            after = [f for f in frames_of(sensors, "left_arm") if f.seq > resumed.seq]
            assert len({round(float(f.ref_length[0]), 7) for f in after}) > 20  # follows again
        finally:
            stop.set()
            feeder.join(timeout=2)
        assert plant.stop() == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("phase", ["running", "waiting"])
def test_plant_stops_cleanly_on_signal(sig: int, phase: str) -> None:
    with network() as net:
        if phase == "running":
            plant = net.start("plant", "plant", "--driver", "mock", "--clock", "realtime", hub=True)
            plant.wait_line("[plant] running", 30)
            time.sleep(0.2)
        else:  # lockstep, still waiting for a node that never comes
            plant = net.start("plant", "plant", "--driver", "mock", "--clock", "lockstep",
                              "--wait-for", "nobody", hub=True)
            plant.wait_line("[plant] waiting for", 30)
        t0 = time.monotonic()
        plant.signal(sig)
        rc = plant.wait(5)
        elapsed = time.monotonic() - t0
    assert rc == 0, plant.output
    assert elapsed < 2.0, elapsed
    summary = summary_of(plant.output)
    if phase == "running":
        assert summary["ticks"] > 50
        assert f"by {signal.Signals(sig).name}" in plant.output
