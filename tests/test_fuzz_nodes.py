"""Every subscriber of every node, fed bad input over Zenoh: nobody crashes, everything is counted.

One realtime network (mock plant, both limb processes, posture node, recorder). The test
publishes, on every key some node subscribes to, a batch of bad messages of each kind:
random bytes, truncated and byte-flipped valid messages, a valid message of the wrong type,
an unknown schema major version, NaN, wrong array lengths, an oversized payload, and (on the
sensor keys) stale and duplicate seqs. Then it checks that

* every node is still running and answers the plant (commands keep coming),
* each node's dropped-message counters (NodeStatus) grew by at least the number of messages
  that are invalid by construction (flipped bytes may happen to be valid, so they are not
  counted as certain drops; a realtime limb counts frames superseded before it got to them
  as skipped),
* the plant never applied an invalid reference (every applied ref_length stays finite and
  inside the limb's length range),
* every node exits 0 on SIGINT.
"""
from __future__ import annotations

import random
import time

import numpy as np
from net_helpers import ROBOT, ROOT, Collector, key, network, raw_from, wait_until

from musclenet.plant.drivers.mock import MockDriver
from musclenet.protocol.codec import MAX_MESSAGE_BYTES, encode
from musclenet.protocol.messages import (
    BaseReference,
    DisturbanceRequest,
    MuscleCommand,
    NodeEvent,
    NodeStatus,
    PostureTarget,
    ReflexParams,
    SensorFrame,
)

N, J = 10, 5


def _valid(stream: str, limb: str, seq: int) -> object:
    arr = np.full(N, 0.25)
    if stream == "sensors":
        return SensorFrame(limb=limb, seq=seq, t=seq / 500, stamp_ns=1, tension=np.full(N, 30.0),
                           length=arr, joint_angle=np.zeros(J), ref_length=arr)
    if stream == "command":
        return MuscleCommand(limb=limb, seq=seq, t=seq / 500, stamp_ns=1, ref_length=arr)
    if stream == "base":
        return BaseReference(limb=limb, seq=seq, t=seq / 500, stamp_ns=1, ref_length=arr)
    if stream == "params_set":
        return ReflexParams(limb=limb)
    if stream == "target":
        return PostureTarget(limb=limb, joint_angle=np.zeros(J), t_start=1e6)
    return DisturbanceRequest(kind="impact", limb=limb, t_apply=1e6)


def bad_batch(stream: str, limb: str, rng: random.Random) -> tuple[list[bytes], int]:
    """Bad payloads for ``stream`` and how many of them are invalid by construction."""
    good = encode(_valid(stream, limb, 5))  # type: ignore[arg-type]
    certain: list[bytes] = []
    certain += [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))) for _ in range(10)]
    certain += [good[: rng.randint(1, len(good) - 1)] for _ in range(10)]
    other = NodeEvent(node="x", kind="x", text="wrong type")
    certain.append(encode(other))
    certain.append(raw_from(_valid(stream, limb, 5), v=[99, 0]))  # type: ignore[arg-type]
    certain.append(b"\x00" * (MAX_MESSAGE_BYTES + 1))
    if stream in ("sensors", "command", "base"):
        certain.append(raw_from(_valid(stream, limb, 6), ref_length=np.full(N, np.nan)))  # type: ignore[arg-type]
        certain.append(raw_from(_valid(stream, limb, 7), ref_length=np.full(N - 3, 0.25)))  # type: ignore[arg-type]
    if stream == "params_set":
        certain.append(raw_from(ReflexParams(limb=limb), dl_stretch=-0.01))
        certain.append(raw_from(ReflexParams(limb=limb), dt_loose=0.0))
    flipped = []
    for _ in range(10):
        b = bytearray(good)
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        flipped.append(bytes(b))
    return certain + flipped, len(certain)


def _dropped(status: list[NodeStatus], node: str) -> float:
    mine = [s for s in status if s.node == node]
    if not mine:
        return 0.0
    c = mine[-1].counters
    # In realtime a limb takes the newest frame and skips (counts, without decoding) the ones
    # that queued behind it, so on its sensor key a bad frame is either dropped or skipped.
    return sum(v for k, v in c.items()
               if k.startswith("dropped_") or k in ("params_refused", "skipped_frames"))


def test_every_subscriber_survives_and_counts_bad_input(tmp_path) -> None:  # noqa: ANN001
    rng = random.Random(1234)
    lo = np.asarray(MockDriver().describe().limbs[0].length_min)
    hi = np.asarray(MockDriver().describe().limbs[0].length_max)
    with network() as net:
        plant = net.start("plant", "plant", "--driver", "mock", "--clock", "realtime", "--watchdog", "2.0",
                          hub=True)
        plant.wait_line("[plant] running", 60)
        limbs = [net.start(f"limb_{lb}", "limb", "--limb", lb) for lb in ("left_arm", "right_arm")]
        posture = net.start("posture", "posture")
        recorder = net.start("recorder", "record", "--out", str(tmp_path / "rec.rrd"), "--no-3d")
        for p in limbs:
            p.wait_line("] up:", 60)
        posture.wait_line("[posture] serving", 60)
        recorder.wait_line("record", 60)
        s = net.session()
        frames = Collector(s, f"{ROOT}/{ROBOT}/*/sensors")
        status = Collector(s, f"{ROOT}/{ROBOT}/*/status")
        wait_until(lambda: len(frames.messages(SensorFrame)) > 50, 30, "sensor frames")
        targets = {  # key -> the node that must count the drops
            key("left_arm", "command"): "plant/plant",
            key("right_arm", "command"): "plant/plant",
            key("plant", "disturbance"): "plant/plant",
            key("left_arm", "sensors"): "limb/left_arm",
            key("left_arm", "params_set"): "limb/left_arm",
            key("right_arm", "base"): "limb/right_arm",
            key("left_arm", "target"): "posture/posture",
        }
        expected: dict[str, int] = {}
        pubs = {k: s.declare_publisher(k) for k in targets}
        time.sleep(0.5)
        for k, node in targets.items():
            stream, limb = k.split("/")[-1], k.split("/")[-2]
            payloads, certain = bad_batch(stream, limb if limb != "plant" else "left_arm", rng)
            for p in payloads:
                pubs[k].put(p)
            expected[node] = expected.get(node, 0) + certain
        # stale and duplicate seqs on a limb's sensor key (after the flood, so they are old)
        stale = encode(_valid("sensors", "left_arm", 1))
        for _ in range(3):
            pubs[key("left_arm", "sensors")].put(stale)
        expected["limb/left_arm"] += 3

        def counted() -> bool:
            got = status.messages(NodeStatus)
            return all(_dropped(got, node) >= n for node, n in expected.items())

        try:
            wait_until(counted, 20, "every node to count the bad messages")
        finally:
            got = status.messages(NodeStatus)
            print({node: (_dropped(got, node), n) for node, n in expected.items()})
        n_before = len(frames.messages(SensorFrame))
        wait_until(lambda: len(frames.messages(SensorFrame)) > n_before + 100, 20, "frames after the flood")
        for proc in (plant, *limbs, posture, recorder):
            assert proc.alive(), f"{proc.name} died:\n{proc.output[-2000:]}"
        for f in frames.messages(SensorFrame):
            assert np.isfinite(f.ref_length).all()
            assert (f.ref_length >= lo - 1e-12).all() and (f.ref_length <= hi + 1e-12).all()
        cmds_alive = Collector(s, f"{ROOT}/{ROBOT}/*/command")
        wait_until(lambda: {c.limb for c in cmds_alive.messages(MuscleCommand)} == {"left_arm", "right_arm"},
                   10, "both limbs still commanding")
        for proc in (recorder, posture, *limbs, plant):
            assert proc.stop() == 0, f"{proc.name} did not exit 0:\n{proc.output[-2000:]}"
