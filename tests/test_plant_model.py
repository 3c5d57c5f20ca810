"""The MJCF and the muscle table: loading, names, conventions, moment arms."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from musclenet.plant.musashi import mjcf_gen, muscle_table
from musclenet.plant.musashi.config import DOFS, LIMBS, XML_PATH, default_config
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

POSTURES = [
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (0.0, 0.0, 0.0, -1.57, 0.0),
    (0.0, 0.0, 0.0, -0.04, 0.0),
    (-0.8, 0.4, 0.3, -1.2, 0.6),
    (-1.2, 0.5, 0.5, -2.2, 1.0),
    (0.5, 1.0, -0.6, -0.5, -1.0),
]
MIN_ARM = 0.005  # m, a moment arm counts as "acting" above this


@pytest.fixture(scope="module")
def drv() -> MujocoDriver:
    return MujocoDriver(default_config())


def test_xml_loads_plain_and_matches_generator() -> None:
    m = mujoco.MjModel.from_xml_path(str(XML_PATH))  # what MuJoCo's own viewer does
    assert m.ntendon == 20 and m.nu == 20
    assert XML_PATH.read_text() == mjcf_gen.generate(), "regenerate: python -m ...mjcf_gen"


def test_joint_names_limits_and_elbow_convention(drv: MujocoDriver) -> None:
    desc = drv.describe()
    assert [lb.name for lb in desc.limbs] == list(LIMBS)
    for limb in desc.limbs:
        prefix = LIMBS[limb.name]
        assert limb.joint_names == tuple(f"{prefix}_{s}" for s in DOFS)
        ep = limb.joint_names.index(f"{prefix}_E_p")
        assert limb.joint_upper[ep] == 0.0  # fully extended limit
        assert -2.6 < limb.joint_lower[ep] < -2.2
        assert limb.n_muscles == 10 and limb.muscle_numbers == tuple(range(1, 11))
        assert all(lo < hi for lo, hi in zip(limb.length_min, limb.length_max, strict=True))


def test_bent_90_reads_minus_1_57_and_forearm_points_forward(drv: MujocoDriver) -> None:
    drv.configure()
    drv.activate()
    for limb in LIMBS:
        q = drv.joint_angles(limb)
        assert q[3] == pytest.approx(-1.57, abs=0.01)
    m, d = drv.m, drv.d
    mujoco.mj_kinematics(m, d)
    for prefix in ("left", "right"):
        elbow = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{prefix}_elbow")]
        hand = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{prefix}_grip")]
        v = hand - elbow
        assert v[0] > 0.25 and abs(v[2]) < 0.02  # flexion is forward, horizontal at -1.57


def test_every_dof_has_muscles_on_both_sides(drv: MujocoDriver) -> None:
    for limb in LIMBS:
        for q in POSTURES:
            R = drv.moment_arms_at(limb, np.array(q))
            for j, dof in enumerate(DOFS):
                assert (R[j] > MIN_ARM).any() and (R[j] < -MIN_ARM).any(), (limb, q, dof, R[j])


def test_moment_arms_match_finite_differences(drv: MujocoDriver) -> None:
    q = np.array(POSTURES[3])
    R = drv.moment_arms_at("left_arm", q)
    eps = 1e-6
    for j in range(len(DOFS)):
        dq = np.zeros(len(DOFS))
        dq[j] = eps
        fd = -(drv.tendon_lengths_at("left_arm", q + dq)
               - drv.tendon_lengths_at("left_arm", q - dq)) / (2 * eps)
        np.testing.assert_allclose(R[j], fd, atol=1e-5)


def test_arms_are_mirror_images(drv: MujocoDriver) -> None:
    for q in POSTURES:
        np.testing.assert_allclose(drv.moment_arms_at("left_arm", np.array(q)),
                                   drv.moment_arms_at("right_arm", np.array(q)), atol=1e-9)


def test_biceps_is_biarticular_and_brachialis_monoarticular(drv: MujocoDriver) -> None:
    t = drv.table
    i9, i10 = t.index_of(9), t.index_of(10)
    assert t.by_number(9).name == "biceps_brachii" and t.by_number(10).name == "brachialis"
    R = drv.moment_arms_at("left_arm", np.array(POSTURES[1]))
    sp, ep = DOFS.index("S_p"), DOFS.index("E_p")
    assert abs(R[sp, i9]) > 0.02 and R[ep, i9] < -0.02  # crosses shoulder; flexes elbow
    assert R[ep, i10] < -0.02  # brachialis flexes the elbow
    assert np.all(np.abs(np.delete(R[:, i10], ep)) < 1e-9)  # and nothing else


def test_table_matches_model_signs(drv: MujocoDriver) -> None:
    """Every declared joint action has the declared sign and >= 10 mm at the reference posture."""
    R = drv.moment_arms_at("left_arm", np.array(POSTURES[1]))
    for i, mu in enumerate(drv.table.muscles):
        for j, s in zip(mu.joints, mu.directions, strict=True):
            r = R[DOFS.index(j), i]
            assert np.sign(r) == s and abs(r) >= 0.010, (mu.number, j, r)


def test_table_inhibits_is_sharing_a_dof_and_antagonists_are_opposite() -> None:
    t = muscle_table.load()
    for a in t.muscles:
        share = {b.number for b in t.muscles if b is not a and set(a.joints) & set(b.joints)}
        assert set(a.inhibits) == share, a.number
        opp = {
            b.number for b in t.muscles if b is not a and any(
                j in b.joints and b.directions[b.joints.index(j)] == -s
                for j, s in zip(a.joints, a.directions, strict=True))
        }
        assert set(a.antagonists) == opp, a.number


@pytest.mark.parametrize(("text", "msg"), [
    ("", "at least one"),
    ("[[muscle]]\nnumber = 1\nname='a'\norigin='o'\ninsertion='i'\njoints=['X']\n"
     "directions=[1]\n", "unknown joints"),
    ("[[muscle]]\nnumber = 1\nname='a'\norigin='o'\ninsertion='i'\njoints=['E_p']\n"
     "directions=[1]\ninhibits=[7]\n", "unknown"),
    ("[[muscle]]\nnumber = 1\nname='a'\norigin='o'\ninsertion='i'\njoints=['E_p']\n"
     "directions=[2]\n", "directions"),
    ("[[muscle]]\nnumber = 1\nname='a'\norigin='o'\ninsertion='i'\njoints=['E_p']\n"
     "directions=[1]\n[[muscle]]\nnumber = 1\nname='b'\norigin='o'\ninsertion='i'\n"
     "joints=['E_p']\ndirections=[1]\n", "duplicate"),
    ("not toml [", "TOML"),
])
def test_table_validation_errors(text: str, msg: str) -> None:
    with pytest.raises(muscle_table.MuscleTableError, match=msg):
        muscle_table.parse(text)
