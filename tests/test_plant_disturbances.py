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


def _rel_rotation(drv: MujocoDriver, side: str) -> np.ndarray:
    """The bar's grip-site frame relative to the hand's grip frame (3x3)."""
    hand = drv.d.site_xmat[drv.dist.hand_site[side]].reshape(3, 3)
    bar = drv.d.site_xmat[drv.dist.bar_site[side]].reshape(3, 3)
    return hand.T @ bar


def test_the_grasp_is_a_firm_grip_that_carries_the_bar_without_twisting_the_forearm() -> None:
    """A power grip holds the bar in position and orientation (a weld, not a ball joint): with
    a ball joint the loaded biceps (#9, a supinator) spun E-y toward its limit (1.1 rad) while
    the hands pivoted on the bar. The grip starts satisfied (no jerk) and the bar leaves its
    support when the posture commands the elbows up."""
    start = np.array([0.0, 0.0, 0.0, -0.9, 0.0])
    opts = {"tension_noise": "0", "angle_noise": "0", "posture_left_arm": "0,0,0,-0.9,0",
            "posture_right_arm": "0,0,0,-0.9,0"}
    drv, h = MujocoDriver.from_options(opts), MujocoDriver.from_options(opts)
    drv.activate()
    f9 = drv.table.index_of(9)
    before = drv.true_tensions("right_arm")[f9]
    drv.disturb(Disturbance("dumbbell", "", {"mass": 10.0}))
    run(drv, DT)  # one step: MuJoCo's frames are then those of the state right after the grasp
    for side in ("left", "right"):
        assert np.allclose(_rel_rotation(drv, side), np.eye(3), atol=1e-4)
    run(drv, 0.1)
    assert abs(drv.true_tensions("right_arm")[f9] - before) < 1.0  # no jerk at the grasp
    z0 = float(drv.d.qpos[drv.dist.bar_qadr + 2])
    for k in range(60):  # the posture's h(θ) from E-p -0.9 to -1.57 over 0.6 s, 50 Hz bases
        q = start.copy()
        q[3] += (-1.57 + 0.9) * (k + 1) / 60
        drv.write(0.0, DT, {lb: h.initial_references(lb, q) for lb in ("left_arm", "right_arm")})
        run(drv, 0.01)
    run(drv, 0.4)
    assert float(drv.d.qpos[drv.dist.bar_qadr + 2]) > z0 + 0.005  # lifted off the support
    for limb, side in (("left_arm", "left"), ("right_arm", "right")):
        assert abs(drv.joint_angles(limb)[4]) < 0.05  # E-y: the grip holds the forearm's twist
        rel = _rel_rotation(drv, side)
        angle = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
        assert angle < 0.02  # rad: hand and bar turn together


def test_fix_upper_arm_holds_shoulder_and_release_frees_it() -> None:
    drv = active()
    drv.disturb(Disturbance("fix_upper_arm", "left_arm"))
    s0 = drv.joint_angles("left_arm")[:3]
    drv.disturb(Disturbance("impact", "left_arm", {"fz": -150.0, "distance": 0.25}))
    run(drv, 0.2)
    assert np.abs(drv.joint_angles("left_arm")[:3] - s0).max() < 2e-3
    drv.disturb(Disturbance("release", "left_arm"))
    assert not drv.d.eq_active[drv.dist.fix_eq["left"]].any()
