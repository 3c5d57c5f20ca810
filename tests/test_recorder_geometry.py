"""The recorder's 3D view of the real plant model: one entity per body, its geoms as Rerun
primitives, and poses equal to MuJoCo's ``xpos``/``xquat`` at a tick (from BodyPoses, and from
the joint angles when a driver sends no poses)."""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from musclenet.nodes.record.arm_view import TENSION_COLORMAP, ArmView, tension_color
from musclenet.nodes.record.body_geometry import rotate
from musclenet.nodes.record.rerun_log import RecordLogger
from musclenet.plant.driver import Disturbance
from musclenet.plant.musashi.mujoco_driver import MujocoDriver
from musclenet.protocol import codec
from musclenet.protocol.messages import BodyPoses, PlantInfo, SensorFrame

ROBOT = "musashi"


def _driver_after_an_impact(ticks: int = 150) -> tuple[MujocoDriver, PlantInfo]:
    """A driver 0.3 s into a run with an impact on the left forearm (a pose that is not the model's
    rest pose), and its PlantInfo."""
    drv = MujocoDriver()
    desc = drv.describe()
    drv.configure()
    drv.activate()
    drv.read(0.0, 0.0)
    drv.disturb(Disturbance("impact", "left_arm"))
    for k in range(ticks):
        drv.write(k * 0.002, 0.002, {})
        drv.read((k + 1) * 0.002, 0.002)
    info = PlantInfo(robot=desc.robot, limbs=desc.limbs, control_hz=desc.control_hz,
                     physics_hz=desc.physics_hz, clock="lockstep")
    return drv, info


def _reference_poses(drv: MujocoDriver) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's own xpos/xquat of the driver's current state, computed here independently."""
    d = mujoco.MjData(drv.m)
    assert drv.d is not None
    d.qpos[:] = drv.d.qpos
    d.mocap_pos[:], d.mocap_quat[:] = drv.d.mocap_pos, drv.d.mocap_quat
    mujoco.mj_kinematics(drv.m, d)
    return d.xpos.copy(), d.xquat.copy()


def _transform(archetype: rr.Transform3D) -> tuple[np.ndarray, np.ndarray]:
    """(translation, quaternion as w x y z) of a logged Transform3D."""
    pos = np.asarray(archetype.translation.as_arrow_array().to_pylist()[0])
    x, y, z, w = archetype.quaternion.as_arrow_array().to_pylist()[0]
    return pos, np.array([w, x, y, z])


def test_geometry_entities_one_per_body() -> None:
    drv, info = _driver_after_an_impact(ticks=1)
    view, warnings = ArmView.load(info, ROBOT)
    assert view is not None and warnings == []
    m = view.model
    statics = dict(view.statics())
    kinds = {path.rsplit("/", 1)[1]: type(a).__name__ for path, a in statics.items()}
    assert kinds["left_upper_arm_geom"] == kinds["right_forearm_geom"] == "Capsules3D"
    assert kinds["chest"] == kinds["left_hand_geom"] == kinds["drop_bag_top"] == "Boxes3D"
    assert kinds["head"] == "Ellipsoids3D"
    assert "floor" not in kinds and not any("wrap" in k for k in kinds)  # plane; group 3, hidden
    # every geom sits under the entity of its own body
    for g in range(m.ngeom):
        name = m.geom(g).name
        if name in kinds:
            assert f"{ROBOT}/arms/bodies/{m.body(m.geom_bodyid[g]).name}/{name}" in statics
    # Rerun's capsule runs from one cap centre along its local +z: MuJoCo's fromto 0 0 -0.03 ->
    # 0 0 -0.25 must come out as the segment between those two points, 0.22 m long
    cap = statics[f"{ROBOT}/arms/bodies/left_upper_arm/left_upper_arm_geom"]
    length = cap.lengths.as_arrow_array().to_pylist()[0]
    start = np.asarray(cap.translations.as_arrow_array().to_pylist()[0])
    x, y, z, w = cap.quaternions.as_arrow_array().to_pylist()[0]
    end = start + rotate(np.array([w, x, y, z]), np.array([0.0, 0.0, length]))
    assert np.isclose(length, 0.22, atol=1e-6)
    assert sorted([round(float(start[2]), 6), round(float(end[2]), 6)]) == [-0.25, -0.03]
    assert np.allclose(start[:2], 0, atol=1e-6) and np.allclose(end[:2], 0, atol=1e-6)
    drawn = [p for p, a in view.draw() if isinstance(a, rr.Transform3D)]
    assert sorted(drawn) == sorted(f"{ROBOT}/arms/bodies/{m.body(b).name}" for b in range(1, m.nbody))


def test_poses_match_mujoco_xpos_xquat_at_a_tick(tmp_path: Path) -> None:
    """BodyPoses from the driver, over the wire and through the recorder into a file: every body's
    transform is MuJoCo's xpos/xquat of that tick (float32 in Rerun: 1e-6)."""
    drv, info = _driver_after_an_impact()
    poses = drv.body_poses()
    xpos, xquat = _reference_poses(drv)
    assert np.allclose(poses.pos, xpos[1:]) and np.allclose(poses.quat, xquat[1:])
    msg = BodyPoses(seq=150, t=0.3, stamp_ns=0, bodies=poses.names, pos=poses.pos.ravel(),
                    quat=poses.quat.ravel())
    view, _ = ArmView.load(info, ROBOT)
    assert view is not None
    logger = RecordLogger("musclenet", ROBOT, pose_hook=view.poses, frame_hook=view.update)
    logger.set_plant_info(info)
    logger.add_statics(view.statics())
    logger.ingest(f"musclenet/{ROBOT}/plant/poses", codec.encode(msg))
    assert view.posed_by == "BodyPoses" and not view.unknown_bodies
    out = tmp_path / "poses.rrd"
    rec = rr.RecordingStream("musclenet-test")
    rec.set_sinks(rr.FileSink(str(out)))
    logger.flush(rec)
    rec.flush()
    rec.disconnect()
    got: dict[str, np.ndarray] = {}
    for chunk in RrdReader(out).stream().to_chunks():
        batch = chunk.to_record_batch()
        column = next((n for n in batch.schema.names if n.endswith("Transform3D:translation")), None)
        if column and chunk.entity_path.startswith(f"/{ROBOT}/arms/bodies/"):
            got[chunk.entity_path.rsplit("/", 1)[1]] = np.asarray(batch.column(column).to_pylist()[0])
    m = drv.m
    assert set(got) == {m.body(b).name for b in range(1, m.nbody)}
    for b in range(1, m.nbody):
        assert np.allclose(got[m.body(b).name], xpos[b], atol=1e-6), m.body(b).name
    for path, archetype in view.poses(msg):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, path.rsplit("/", 1)[1])
        pos, quat = _transform(archetype)
        assert np.allclose(pos, xpos[b], atol=1e-6) and np.allclose(quat, xquat[b], atol=1e-6)
    # the left forearm was knocked out of the rest pose: the test is not of a trivial pose
    rest = mujoco.MjData(m)
    mujoco.mj_kinematics(m, rest)
    assert not np.allclose(xpos[m.body("left_radius").id], rest.xpos[m.body("left_radius").id], atol=1e-3)


def test_without_body_poses_the_joint_angles_pose_the_limbs() -> None:
    """A driver without BodyPoses (a real robot): forward kinematics of the frames' joint angles
    gives MuJoCo's poses of every body a limb joint moves; tendons are coloured by tension."""
    drv, info = _driver_after_an_impact()
    xpos, xquat = _reference_poses(drv)
    view, _ = ArmView.load(info, ROBOT)
    assert view is not None
    logs: list = []
    for limb in ("left_arm", "right_arm"):
        frame = SensorFrame(limb=limb, seq=150, t=0.3, stamp_ns=0, tension=drv.true_tensions(limb),
                            length=drv.references(limb), joint_angle=drv.joint_angles(limb),
                            ref_length=drv.references(limb))
        logs = view.update(limb, frame) or logs
    logs = view.draw()
    by_path = dict(logs)
    m = drv.m
    for name in ("torso", "left_upper_arm", "left_ulna", "left_radius", "right_upper_arm", "right_radius"):
        pos, quat = _transform(by_path[f"{ROBOT}/arms/bodies/{name}"])
        b = m.body(name).id
        assert np.allclose(pos, xpos[b], atol=1e-6) and np.allclose(quat, xquat[b], atol=1e-6), name
    assert view.posed_by == "joint angles"
    assert f"{ROBOT}/arms/tendons" in by_path


def test_tension_colour_map_ends_and_middle() -> None:
    assert tension_color(0.0, 500.0) == TENSION_COLORMAP[0]
    assert tension_color(500.0, 500.0) == tension_color(900.0, 500.0) == TENSION_COLORMAP[-1]
    assert tension_color(250.0, 500.0) == TENSION_COLORMAP[2]
