"""Disturbance kinds of the MuJoCo driver: drop, dumbbell pick-up, fixing the upper arm."""
from __future__ import annotations

import numpy as np
import pytest

from musclenet.plant.driver import Disturbance, DriverError
from musclenet.plant.musashi.config import default_config
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

DT = 0.002


def active() -> MujocoDriver:
    drv = MujocoDriver(default_config(tension_noise=0.0, angle_noise=0.0))
    drv.activate()
    return drv


def run(drv: MujocoDriver, seconds: float) -> None:
    for _ in range(int(round(seconds / DT))):
        drv.read(0.0, DT)


def test_bad_requests_are_rejected() -> None:
    drv = active()
    with pytest.raises(DriverError):
        drv.disturb(Disturbance("earthquake", "left_arm"))
    with pytest.raises(DriverError):
        drv.disturb(Disturbance("impact", "left_arm", {"peak_forse": 10.0}))
    with pytest.raises(DriverError):
        drv.disturb(Disturbance("impact", "tail", {}))


def test_dropped_bag_lands_and_stays_on_the_forearm() -> None:
    drv = active()
    q0 = drv.joint_angles("left_arm")[3]
    drv.disturb(Disturbance("drop", "left_arm", {"mass": 3.6, "height": 0.2}))
    zs, vz = [], []
    for _ in range(int(1.5 / DT)):
        drv.read(0.0, DT)
        zs.append(drv.d.qpos[drv.dist.bag_qadr + 2])
        vz.append(drv.d.qvel[drv.dist.bag_vadr + 2])
    assert drv.joint_angles("left_arm")[3] > q0 + 0.05  # the load pushed the elbow open
    assert zs[-1] > 0.8  # resting on the forearm (elbow at ~1.04 m), not fallen off
    after = np.array(vz)[int(np.argmin(vz)):]
    assert after.max() < 0.3  # no bounce worth the name


def test_dumbbell_rests_on_support_until_the_flexors_lift_it() -> None:
    drv = active()
    drv.disturb(Disturbance("dumbbell", "", {"mass": 10.0}))
    z = lambda: float(drv.d.qpos[drv.dist.bar_qadr + 2])  # noqa: E731
    z0 = z()
    run(drv, 0.3)
    assert abs(z() - z0) < 0.005  # the support carries it while references are held
    refs = {lb: drv.references(lb) for lb in ("left_arm", "right_arm")}
    idx = [drv.table.index_of(n) for n in (1, 9, 10)]
    for k in range(500):  # wind the flexors in by 60 mm over 1 s
        cmd = {}
        for lb, r in refs.items():
            r = r.copy()
            r[idx] -= 0.06 * (k + 1) / 500
            cmd[lb] = r
        drv.write(0.0, DT, cmd)
        drv.read(0.0, DT)
    run(drv, 0.5)
    assert z() > z0 + 0.03


def test_fix_upper_arm_holds_shoulder_and_release_frees_it() -> None:
    drv = active()
    drv.disturb(Disturbance("fix_upper_arm", "left_arm"))
    s0 = drv.joint_angles("left_arm")[:3]
    drv.disturb(Disturbance("impact", "left_arm", {"fz": -150.0, "distance": 0.25}))
    run(drv, 0.2)
    assert np.abs(drv.joint_angles("left_arm")[:3] - s0).max() < 2e-3
    drv.disturb(Disturbance("release", "left_arm"))
    assert not drv.d.eq_active[drv.dist.fix_eq["left"]].any()
