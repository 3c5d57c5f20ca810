"""CPU cost of each per-tick stage of the limb and the plant, hot and cold.

``python -m musclenet.nodes.lab.bench.stages [-n N] [--gap-ms G]`` prints, per stage, the CPU
time of one call (``time.thread_time_ns``; median and mean) measured three ways: *hot*, calls
back to back; after ``G`` ms (default 1) of unrelated *busy* work; and after ``G`` ms of
*sleep*, which is what a stage meets in a running network, where it runs once per tick and
the process sleeps in between (docs/performance.md, "the cold tax"). The data are a MuJoCo
plant's real frames and commands for the left arm (a held posture, so the reflex ticks are
quiet ones); nothing is sent on the network.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np

from musclenet.nodes.plant.gate import CommandGate
from musclenet.nodes.reflex import arcs
from musclenet.plant.registry import make_driver
from musclenet.protocol import keys
from musclenet.protocol.codec import decode, encode
from musclenet.protocol.messages import MuscleCommand, ReflexParams, SensorFrame

LIMB = "left_arm"


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def stages() -> list[tuple[str, Callable[[int], object]]]:
    """(name, call(k)) for every stage; ``k`` is the tick, so stateful stages advance."""
    driver = make_driver("mujoco", {"seed": "0"})
    desc = driver.describe()
    driver.configure()
    driver.activate()
    state = driver.read(0.0, 0.0)[LIMB]
    refs = driver.write(0.0, 0.0, {})[LIMB]
    info = desc.limb(LIMB)
    gate = CommandGate(info, 1.0 / desc.control_hz, refs.copy())
    settings = arcs.ArcSettings.from_params(ReflexParams(limb=LIMB), info.n_muscles, info.inhibition,
                                            antagonists=info.antagonists)
    dt = 1.0 / desc.control_hz

    def frame(k: int) -> SensorFrame:
        return SensorFrame(limb=LIMB, seq=k, t=k * dt, stamp_ns=time.time_ns(), tension=state.tension,
                           length=state.length, joint_angle=state.joint_angle, ref_length=gate.applied,
                           base_seq=-1)

    frames = [decode(encode(frame(k)), SensorFrame) for k in range(64)]  # held posture: quiet ticks
    frame_bytes = encode(frames[0])
    arc_state = [arcs.ArcState.initial(info.n_muscles)]

    def arc_step(k: int) -> arcs.ArcResult:
        f = frames[k % len(frames)]
        if f.seq == 0:  # the frames start over: so does the reflex state
            arc_state[0] = arcs.ArcState.initial(info.n_muscles)
        r = arcs.step(arc_state[0], f, settings)
        arc_state[0] = r.state
        return r

    command = MuscleCommand(limb=LIMB, seq=1, t=dt, stamp_ns=1, ref_length=refs, frame_stamp_ns=1,
                            base_seq=-1, n_active=0)
    command_bytes = encode(command)
    command_key = keys.key(keys.DEFAULT_ROOT, keys.DEFAULT_ROBOT, LIMB, keys.COMMAND)
    offsets = np.zeros(info.n_muscles)
    lo, hi = np.asarray(info.length_min), np.asarray(info.length_max)
    return [
        ("limb: decode frame", lambda k: decode(frame_bytes, SensorFrame)),
        ("limb: expect_shape", lambda k: frames[0].expect_shape(info.n_muscles, info.n_joints)),
        ("limb: arcs.step", arc_step),
        ("limb: reference + clip", lambda k: np.clip(refs + offsets, lo, hi, out=np.empty_like(refs))),
        ("limb: MuscleCommand()", lambda k: MuscleCommand(limb=LIMB, seq=k, t=k * dt, stamp_ns=1,
                                                          ref_length=refs, frame_stamp_ns=1, base_seq=-1,
                                                          n_active=0)),
        ("limb: encode command", lambda k: encode(command)),
        ("plant: SensorFrame()", frame),
        ("plant: encode frame", lambda k: encode(frames[0])),
        ("plant: parse_key", lambda k: keys.parse_key(command_key)),
        ("plant: decode command", lambda k: decode(command_bytes, MuscleCommand)),
        ("plant: gate.check", lambda k: gate.check(command)),
        ("plant: gate.slew", lambda k: gate.slew(refs)),
    ]


MODES = ("hot", "busy", "sleep")


def measure(n: int, gap_s: float) -> dict[str, dict[str, tuple[float, float]]]:
    """{stage: {mode: (median, mean)}}: CPU µs per call, ``n`` calls per mode.

    Modes: ``hot`` back to back; ``busy`` after ``gap_s`` of busy work; ``sleep`` after
    sleeping ``gap_s``, as a node does between ticks. The mean is what a stage costs the CPU
    budget, the median a typical call (the difference is rare long calls: interrupts and page
    faults land in thread time too)."""
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for name, call in stages():
        out[name] = {}
        for mode in MODES:
            times = np.empty(n)
            for k in range(n):
                if mode == "busy":
                    _busy(gap_s)
                elif mode == "sleep":
                    time.sleep(gap_s)
                t0 = time.thread_time_ns()
                call(k)
                times[k] = time.thread_time_ns() - t0
            out[name][mode] = (float(np.median(times)) / 1e3, float(np.mean(times)) / 1e3)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m musclenet.nodes.lab.bench.stages", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", type=int, default=2000, help="calls per stage and mode (default 2000)")
    ap.add_argument("--gap-ms", type=float, default=1.0,
                    help="busy work / sleep before each call of the busy / sleep modes (ms, default 1)")
    a = ap.parse_args(argv)
    if a.n < 1 or a.gap_ms <= 0:
        ap.error("-n must be >= 1 and --gap-ms > 0")
    print(f"CPU µs per call (median / mean), n={a.n} per mode; busy, sleep = after {a.gap_ms:g} ms "
          "of busy work / of sleep", flush=True)
    print(f"{'stage':<26}" + "".join(f"{m:>16}" for m in MODES), flush=True)
    for name, modes in measure(a.n, a.gap_ms / 1e3).items():
        print(f"{name:<26}" + "".join(f"{modes[m][0]:>8.1f}/{modes[m][1]:<7.1f}" for m in MODES), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
