"""The plant's optional BodyPoses: every ``control_hz / poses_hz`` ticks, the driver's body poses
on ``plant/poses``; a driver without poses (a real robot, the mock) makes the plant send none."""
from __future__ import annotations

from typing import Any

import numpy as np

from musclenet.nodes.plant.process import Plant, PlantConfig
from musclenet.plant.drivers.mock import MockDriver
from musclenet.plant.musashi.mujoco_driver import MujocoDriver
from musclenet.protocol import codec
from musclenet.protocol.messages import BodyPoses


class _Runtime:
    """The two NodeRuntime calls ``Plant._publish_poses`` makes, recording what is published
    (as the wire bytes)."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []
        self.drop: list[bool] = []

    def key(self, segment: str, stream: str) -> str:
        return f"musclenet/musashi/{segment}/{stream}"

    def publish(self, key: str, msg: Any, realtime: bool = False, drop: bool = False) -> None:
        self.drop.append(drop)
        self.sent.append((key, codec.encode(msg)))


def test_plant_publishes_the_drivers_body_poses_at_poses_hz() -> None:
    driver = MujocoDriver()
    rt = _Runtime()
    plant = Plant(driver, rt, PlantConfig(poses_hz=50.0))  # type: ignore[arg-type]  # 500 Hz: every 10th tick
    driver.configure()
    driver.activate()
    driver.read(0.0, 0.0)
    for seq in range(25):
        plant._publish_poses(seq, seq * 0.002)
    assert [k for k, _ in rt.sent] == ["musclenet/musashi/plant/poses"] * 3 and all(rt.drop)
    msgs = [codec.decode_as(p, BodyPoses) for _, p in rt.sent]
    assert [m.seq for m in msgs] == [0, 10, 20]
    truth = driver.body_poses()
    assert msgs[-1].bodies == truth.names == tuple(driver.m.body(b).name for b in range(1, driver.m.nbody))
    assert np.allclose(msgs[-1].pos.reshape(-1, 3), truth.pos)
    assert np.allclose(msgs[-1].quat.reshape(-1, 4), truth.quat)


def test_a_driver_without_poses_makes_the_plant_send_none() -> None:
    driver = MockDriver()
    rt = _Runtime()
    plant = Plant(driver, rt, PlantConfig())  # type: ignore[arg-type]
    driver.configure()
    driver.activate()
    for seq in range(40):
        plant._publish_poses(seq, seq * 0.002)
    assert rt.sent == [] and plant._poses_every == 0
