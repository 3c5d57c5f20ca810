"""Why the demo's forearm rotation (E-y) drifts more than the elbow (E-p): E-y is held by two
muscles with short moment arms, so its stiffness is ~10x lower and its wire-friction dead band
~2.6x wider (docs/experiments.md). ``uv run pytest -s tests/test_plant_forearm_rotation.py``
prints the numbers quoted there."""
from __future__ import annotations

import numpy as np

from musclenet.plant.musashi.config import BENT_90
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

TENDON_FRICTION_N = 6.0  # frictionloss of the MJCF's muscle class


def test_forearm_rotation_is_held_weakly() -> None:
    drv = MujocoDriver()
    cfg, limb = drv.cfg, drv.describe().limb("left_arm")
    q = np.array(BENT_90)
    arms = drv.moment_arms_at("left_arm", q).T  # (muscles, joints), m
    f = drv.holding_tensions("left_arm", q)
    k_wire = cfg.elastic_k * (f + cfg.elastic_f0)  # elastic element dF/dl, N/m
    k = 1.0 / (1.0 / k_wire + 1.0 / cfg.k_stiff)  # in series with the motor's stiffness law
    stiffness = (arms ** 2 * k[:, None]).sum(axis=0)  # N m / rad
    band = TENDON_FRICTION_N * np.abs(arms).sum(axis=0) / stiffness  # rad
    j = {name.split("_", 1)[1]: i for i, name in enumerate(limb.joint_names)}
    acting = {name: sorted(f"#{limb.muscle_numbers[m]} {arms[m, i] * 1e3:+.1f} mm"
                           for m in np.flatnonzero(np.abs(arms[:, i]) > 1e-4))
              for name, i in j.items() if name in ("E_p", "E_y")}
    for name in ("E_p", "E_y"):
        print(f"{name}: stiffness {stiffness[j[name]]:.2f} N m/rad, friction dead band "
              f"±{band[j[name]]:.3f} rad, muscles {acting[name]}")
    assert len(acting["E_y"]) == 2 and len(acting["E_p"]) == 3  # #8, #9 vs #7, #9, #10
    assert stiffness[j["E_y"]] < stiffness[j["E_p"]] / 5
    assert band[j["E_y"]] > 2 * band[j["E_p"]]
