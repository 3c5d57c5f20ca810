"""The hanging bag (plant option ``bag_model="hanging"``, bag.py): its law.

Handles on a soft contact with the dumbbell hanging from them through a lossy spring-damper: the
same 3.6 kg dropped the same height onto a fixed bar lands with a lower, longer force than the
one rigid body, and once settled the bar carries the whole weight, m g.
"""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from musclenet.plant.driver import Disturbance, DriverError
from musclenet.plant.musashi.bag import DUMBBELL_BODY, LINK_JOINT, contact_timeconst, load_model
from musclenet.plant.musashi.config import XML_PATH, config_from_options, default_config
from musclenet.plant.musashi.disturbances import set_bag_contact
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

G = 9.81
MASS = 3.6

#: a 3.6 kg bag (the disturbance's body name, explicit inertia as in the MJCF) over a fixed flat
#: bar (flat, so the frictionless landing stays put)
FIXED_BAR = """
<mujoco>
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="bar" type="box" size="0.2 0.2 0.03" contype="0" conaffinity="0"/>
    <body name="drop_bag" pos="0 0 0.25">
      <freejoint/>
      <inertial pos="0 0 0" mass="3.6" diaginertia="0.012 0.010 0.012"/>
      <geom name="bag" type="box" size="0.08 0.06 0.01" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <contact><pair geom1="bag" geom2="bar" solref="0.02 1.5" solimp="0.9 0.95 0.01" condim="1"/></contact>
</mujoco>
"""


def drop_on_fixed_bar(tmp_path, bag_model: str, stiffness: float = 2000.0,
                      dampratio: float = 1.5) -> dict[str, float]:
    """Drop the bag 0.19 m onto the bar and let it settle 3 s: peak contact force (N), how long
    the force stays above half its peak (s), the settled force (N), the bag's total mass (kg),
    the handles' settled sink into the bar (m)."""
    path = tmp_path / "bar.xml"
    path.write_text(FIXED_BAR)
    m = load_model(str(path), bag_model, 0.3, stiffness, dampratio)
    set_bag_contact(m, contact_timeconst(m, 0.02), 1.5)
    d = mujoco.MjData(m)
    force, series = np.zeros(6), []
    for _ in range(3000):
        mujoco.mj_step(m, d)
        total = 0.0
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, force)
            total += float(force[0])
        series.append(total)
    f = np.array(series)
    peak = float(f.max())
    bag_mass = sum(float(m.body_mass[b]) for b in range(m.nbody)
                   if m.body(b).name in ("drop_bag", DUMBBELL_BODY))
    return {"peak": peak, "half_width": float((f > 0.5 * peak).sum() * m.opt.timestep),
            "settled": float(f[-200:].mean()), "mass": bag_mass,
            "sink": 0.03 + 0.01 - float(d.qpos[2])}  # bar top + plate half - plate centre


def test_the_hanging_bag_lands_softer_and_longer_and_then_carries_m_g(tmp_path) -> None:
    rigid = drop_on_fixed_bar(tmp_path, "rigid")
    hanging = drop_on_fixed_bar(tmp_path, "hanging")
    assert hanging["mass"] == pytest.approx(MASS) and rigid["mass"] == pytest.approx(MASS)
    assert hanging["peak"] < 0.7 * rigid["peak"]
    assert hanging["half_width"] > 1.5 * rigid["half_width"]
    for run in (rigid, hanging):
        assert run["settled"] == pytest.approx(MASS * G, rel=0.01)
    # the handles' contact keeps about the rigid bag's N/m (contact_timeconst): a sink under the
    # whole weight like the rigid bag's (0.8x measured; four box contact points), not the ~12x
    # deeper one the light handles would get from the same solref
    assert rigid["sink"] > 1e-4 and 0.5 < hanging["sink"] / rigid["sink"] < 2.0


def test_a_stiffer_link_brings_the_landing_back_toward_the_rigid_bag(tmp_path) -> None:
    soft = drop_on_fixed_bar(tmp_path, "hanging", stiffness=1000.0)["peak"]
    stiff = drop_on_fixed_bar(tmp_path, "hanging", stiffness=20000.0)["peak"]
    rigid = drop_on_fixed_bar(tmp_path, "rigid")["peak"]
    assert soft < stiff < rigid


def test_the_rigid_default_is_the_committed_mjcf_and_hanging_keeps_3_6_kg() -> None:
    committed = mujoco.MjModel.from_xml_path(str(XML_PATH))
    rigid = MujocoDriver(default_config()).m
    assert (rigid.nbody, rigid.nq, rigid.nv) == (committed.nbody, committed.nq, committed.nv)
    drv = MujocoDriver(config_from_options({"bag_model": "hanging", "bag_handle_mass": "0.5"}))
    m = drv.m
    assert m.nq == committed.nq + 1 and m.nv == committed.nv + 1
    assert float(m.body("drop_bag").mass[0]) == pytest.approx(0.5)
    assert float(m.body(DUMBBELL_BODY).mass[0]) == pytest.approx(3.1)
    assert m.jnt_type[m.joint(LINK_JOINT).id] == mujoco.mjtJoint.mjJNT_SLIDE
    drv.activate()
    drv.disturb(Disturbance("drop", "left_arm", {"mass": 5.0}))  # the handles keep 0.5 kg
    assert float(m.body(DUMBBELL_BODY).mass[0]) == pytest.approx(4.5)
    with pytest.raises(DriverError, match="handles"):
        drv.disturb(Disturbance("drop", "left_arm", {"mass": 0.4}))


def test_bad_values_are_refused() -> None:
    with pytest.raises(ValueError, match="bag_model"):
        default_config(bag_model="floppy")
    with pytest.raises(ValueError, match="bag_link_dampratio"):
        default_config(bag_link_dampratio=0.5)
    with pytest.raises(ValueError, match="bag_link_stiffness"):
        default_config(bag_link_stiffness=0.0)
    with pytest.raises(ValueError, match="bag_handle_mass"):
        MujocoDriver(default_config(bag_model="hanging", bag_handle_mass=3.6))
