"""ModelMuscleMap: h(θ) equals the model's own initial references, remembered or not."""
from __future__ import annotations

import numpy as np

from musclenet.nodes.posture.posture_map import ModelMuscleMap
from musclenet.plant.musashi.mujoco_driver import MujocoDriver


def test_remembered_values_equal_fresh_evaluations() -> None:
    h = ModelMuscleMap()
    model = MujocoDriver.from_options({})
    q1 = np.array([0.0, 0.2, 0.0, -1.57, 0.0])
    q2 = np.array([0.1, 0.2, 0.0, -1.2, 0.0])
    for limb, q, pre in (("left_arm", q1, None), ("left_arm", q1, None), ("left_arm", q2, None),
                         ("right_arm", q1, None), ("left_arm", q2, 30.0), ("left_arm", q1, None)):
        got = h.lengths(limb, q, pre)
        np.testing.assert_array_equal(got, model.initial_references(limb, q, pre))
        got[:] = 0.0  # the caller owns what it got: the remembered value must not change
    np.testing.assert_array_equal(h.lengths("left_arm", q1), model.initial_references("left_arm", q1))
