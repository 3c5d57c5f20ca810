"""The scenario's waits for the plant and the limbs survive a malformed reply."""
from __future__ import annotations

from collections import Counter

from musclenet.nodes.scenario.node import _wait_query
from musclenet.protocol.codec import encode
from musclenet.protocol.messages import PlantInfo
from musclenet.protocol.runtime.node import StopFlag


class _Runtime:
    """What ``_wait_query`` uses of a NodeRuntime: queries answered from a script."""

    def __init__(self, replies: list[list[bytes]]) -> None:
        self.stop = StopFlag()
        self.replies = replies
        self.counters: Counter[str] = Counter()

    def query(self, key: str, timeout: float) -> list[bytes]:
        return self.replies.pop(0) if self.replies else []

    def bad_input(self, what: str, key_expr: str, error: Exception | str, **_: object) -> None:
        self.counters[f"dropped_{what}"] += 1


def test_a_malformed_plant_info_reply_is_counted_and_the_wait_goes_on() -> None:
    info = PlantInfo(robot="musashi", limbs=(), control_hz=500.0, physics_hz=1000.0)
    rt = _Runtime([[b"\x93not msgpack of a PlantInfo", encode(info)]])
    got = _wait_query(rt, "musclenet/musashi/plant/info", "the plant", 5.0, PlantInfo)  # type: ignore[arg-type]
    assert got == info
    assert rt.counters["dropped_PlantInfo_reply"] == 1


def test_only_malformed_replies_end_the_wait_at_its_timeout_without_raising() -> None:
    rt = _Runtime([[b"garbage"]] * 3)
    assert _wait_query(rt, "k", "the plant", 0.3, PlantInfo) is None  # type: ignore[arg-type]
    assert rt.counters["dropped_PlantInfo_reply"] == 3
