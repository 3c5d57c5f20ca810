"""The limb process over Zenoh, driven frame by frame by the test (which plays the plant).

The test session answers the plant's ``info`` query (mock robot, lockstep clock), publishes
SensorFrames on ``left_arm/sensors`` and watches the limb's commands, reflexes, events, status.

* runtime reflex parameters: ``params`` returns the current ones; a valid ``params_set`` takes
  effect at its apply_seq (``params_applied`` with that seq, and the next reflex uses it); an
  out-of-range one is refused (``params_refused``) and the old ones stay.
* robustness: malformed bytes, another limb's frame, wrong array lengths and out-of-order
  seqs are counted and reported, and valid frames are still answered, each exactly once.
"""
from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from net_helpers import Collector, Net, Proc, key, network, raw_from, serve_plant_info, wait_until

from musclenet.plant.drivers.mock import MockDriver
from musclenet.protocol.codec import decode_as, encode
from musclenet.protocol.messages import (
    MuscleCommand,
    NodeEvent,
    NodeStatus,
    PlantInfo,
    ReflexEvent,
    ReflexParams,
    SensorFrame,
)

N, J = 10, 5
REST = 0.25


class FakePlant:
    """The test as the plant of one limb process."""

    def __init__(self, net: Net, limb_proc: Proc) -> None:
        desc = MockDriver().describe()
        self.info = PlantInfo(robot=desc.robot, limbs=desc.limbs, control_hz=500.0, physics_hz=500.0,
                              clock="lockstep", driver="test")
        self.s = net.session()
        self.queryable = serve_plant_info(self.s, self.info)
        self.pub = self.s.declare_publisher(key("left_arm", "sensors"))
        self.params_pub = self.s.declare_publisher(key("left_arm", "params_set"))
        self.commands = Collector(self.s, key("left_arm", "command"))
        self.reflexes = Collector(self.s, key("left_arm", "reflex"))
        self.events = Collector(self.s, key("left_arm", "events"))
        self.status = Collector(self.s, key("left_arm", "status"))
        limb_proc.wait_line("[limb/left_arm] up", 30)
        wait_until(lambda: self.pub.matching_status.matching and self.params_pub.matching_status.matching,
                   10, "the limb's subscriptions")

    def frame(self, seq: int, tension: np.ndarray | None = None, **kw) -> SensorFrame:  # noqa: ANN003
        fields = dict(limb="left_arm", seq=seq, t=seq / 500.0, stamp_ns=time.time_ns(),
                      tension=np.full(N, 30.0) if tension is None else tension,
                      length=np.full(N, REST), joint_angle=np.zeros(J), ref_length=np.full(N, REST))
        fields.update(kw)
        return SensorFrame(**fields)

    def send(self, payload: bytes | SensorFrame) -> None:
        self.pub.put(payload if isinstance(payload, bytes) else encode(payload))

    def command(self, seq: int, timeout: float = 5.0) -> MuscleCommand:
        return self.commands.wait_for(lambda m: isinstance(m, MuscleCommand) and m.seq == seq, timeout,
                                      f"the command for tick {seq}")

    def step(self, seq: int, tension: np.ndarray | None = None) -> MuscleCommand:
        self.send(self.frame(seq, tension))
        return self.command(seq)

    def params(self) -> ReflexParams:
        replies = [r.ok.payload.to_bytes() for r in self.s.get(key("left_arm", "params"), timeout=2.0)
                   if r.ok is not None]
        assert replies, "no answer from the params queryable"
        return decode_as(replies[0], ReflexParams)

    def event(self, kind: str, pred=lambda e: True, timeout: float = 5.0) -> NodeEvent:  # noqa: ANN001
        return self.events.wait_for(lambda e: isinstance(e, NodeEvent) and e.kind == kind and pred(e),
                                    timeout, f"a {kind} event")


@pytest.fixture
def fake() -> Iterator[FakePlant]:
    with network() as net:
        limb = net.start("limb", "limb", "--limb", "left_arm", hub=True)
        yield FakePlant(net, limb)


def test_runtime_params_applied_at_their_tick_and_bad_ones_refused(fake: FakePlant) -> None:
    p0 = fake.params()
    assert (p0.limb, p0.c_prime, p0.dl_stretch, p0.dt_loose) == ("left_arm", 15.0, 0.010, 0.5)
    for seq in range(1, 4):
        np.testing.assert_array_equal(fake.step(seq).ref_length, np.full(N, REST))

    new = ReflexParams(limb="left_arm", c_prime=5.0, dl_stretch=0.004, dt_loose=0.1, apply_seq=8)
    fake.params_pub.put(encode(new))
    time.sleep(0.2)
    assert fake.params().dl_stretch == 0.010  # not before its tick
    jump = np.full(N, 30.0)
    jump[8] += 10.0  # Δf = 10 N: below C' = 15 (no reflex), above the new C' = 5
    for seq in range(4, 8):
        fake.step(seq, jump if seq == 5 else None)
    assert not fake.reflexes.messages(ReflexEvent)
    assert not [e for e in fake.events.messages(NodeEvent) if e.kind == "params_applied"]
    fake.step(8)
    applied = fake.event("params_applied")
    assert applied.seq == 8 and applied.data["dl_stretch"] == 0.004
    now = fake.params()
    assert (now.c_prime, now.dl_stretch, now.dt_loose, now.apply_seq) == (5.0, 0.004, 0.1, 8)
    cmd = fake.step(9, jump)  # Δf = 10 N > 5 N: the new parameters trigger a 4 mm contraction
    rx = fake.reflexes.wait_for(lambda m: isinstance(m, ReflexEvent), 5, "the reflex")
    assert (rx.seq, rx.muscle_index, rx.contraction) == (9, 8, 0.004)
    assert cmd.ref_length[8] == pytest.approx(REST - 0.004, abs=1e-12)

    refused = 0
    for field, value in (("dl_stretch", -0.01), ("dt_loose", 0.0), ("c_prime", 0.0), ("c_prime", -3.0)):
        fake.params_pub.put(raw_from(ReflexParams(limb="left_arm", apply_seq=12), **{field: value}))
        refused += 1
        # 20 s: how soon the event comes is not what is tested (5 s ran out once at load ~25)
        fake.events.wait_for(lambda e, field=field: isinstance(e, NodeEvent) and
                             e.kind == "params_refused" and field in e.text, 20,
                             f"params_refused for {field}={value}")
    for seq in range(10, 16):
        fake.step(seq)
    assert len([e for e in fake.events.messages(NodeEvent) if e.kind == "params_refused"]) == refused
    assert len([e for e in fake.events.messages(NodeEvent) if e.kind == "params_applied"]) == 1
    again = fake.params()
    assert (again.c_prime, again.dl_stretch, again.dt_loose) == (5.0, 0.004, 0.1)


def test_limb_counts_bad_frames_and_keeps_answering(fake: FakePlant) -> None:
    fake.step(1)
    good = fake.frame(2)
    bad = [
        ("malformed bytes", b"\x93\x01\x02garbage", "sensors"),
        ("another limb's frame", encode(fake.frame(2, limb="right_arm")), "right_arm"),
        ("wrong array length", encode(fake.frame(2, tension=np.full(N - 1, 30.0), length=np.full(N - 1, REST),
                                                 ref_length=np.full(N - 1, REST))), "elements"),
        ("NaN tension", raw_from(good, tension=np.full(N, np.nan)), "non-finite"),
    ]
    seq = 1
    for i, (what, payload, text) in enumerate(bad, start=1):
        time.sleep(1.05)  # bad_input events are rate-limited to one a second per kind
        fake.send(payload)
        ev = fake.event("bad_input", lambda e, text=text: text in e.text)
        assert ev.data["count"] == i, (what, ev)
        seq += 1
        fake.step(seq)  # still answering
    # out of order: an old seq after newer ones
    time.sleep(1.05)
    fake.send(fake.frame(seq - 1))
    ev = fake.event("bad_input", lambda e: "stale seq" in e.text)
    assert ev.data["count"] == len(bad) + 1
    seq += 1
    fake.step(seq)
    st = fake.status.wait_for(lambda m: isinstance(m, NodeStatus) and
                              m.counters.get("dropped_sensors", 0) == len(bad) + 1, 5, "status counters")
    assert st.counters["dropped_sensors"] == len(bad) + 1
    cmds = [m.seq for m in fake.commands.messages(MuscleCommand)]
    assert cmds == list(range(1, seq + 1))  # every valid frame answered once, nothing else
