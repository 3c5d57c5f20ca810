"""The dropped bag's contact (plant options ``bag_timeconst``, ``bag_dampratio``): its law.

MuJoCo's contact is a spring-damper whose stiffness falls as 1/timeconst²: a softer bag
stops the same drop over a longer time with a lower peak force; the damping ratio sets how
much of the impact comes back as a bounce.
"""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from musclenet.plant.driver import Disturbance
from musclenet.plant.musashi.config import default_config
from musclenet.plant.musashi.disturbances import set_bag_contact
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

DT = 0.002


#: a 3.6 kg bag (the disturbance's body name) above a fixed bar, with one contact pair
FIXED_BAR = """
<mujoco>
  <option timestep="0.001"/>
  <worldbody>
    <geom name="bar" type="capsule" fromto="-0.2 0 0 0.2 0 0" size="0.03" contype="0" conaffinity="0"/>
    <body name="drop_bag" pos="0 0 0.25">
      <freejoint/>
      <geom name="bag" type="box" size="0.08 0.06 0.01" mass="3.6" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <contact><pair geom1="bag" geom2="bar" solref="0.02 1" solimp="0.9 0.95 0.01" condim="1"/></contact>
</mujoco>
"""


def drop_on_fixed_bar(timeconst: float, dampratio: float) -> tuple[float, float, float]:
    """Drop the bag 0.21 m onto the fixed bar: (peak contact force, N; time from touching to
    the bag's first stop, s; largest upward bag speed after it, m/s)."""
    m = mujoco.MjModel.from_xml_string(FIXED_BAR)
    assert set_bag_contact(m, timeconst, dampratio) == 1
    d = mujoco.MjData(m)
    force = np.zeros(6)
    peak, touched, stopped, rebound = 0.0, None, None, 0.0
    for _ in range(1500):
        mujoco.mj_step(m, d)
        vz = float(d.qvel[2])
        if d.ncon:
            mujoco.mj_contactForce(m, d, 0, force)
            peak = max(peak, float(force[0]))
            touched = d.time if touched is None else touched
        if touched is not None and stopped is None and vz >= 0.0:
            stopped = d.time
        if stopped is not None:
            rebound = max(rebound, vz)
    assert touched is not None and stopped is not None
    return peak, stopped - touched, rebound


def drop_on_forearm(**options: float) -> float:
    """Drop the 3.6 kg bag 0.2 m on the left forearm: the bag's peak upward acceleration over
    the first 60 ms of contact (m/s²)."""
    drv = MujocoDriver(default_config(tension_noise=0.0, angle_noise=0.0, **options))
    drv.activate()
    drv.disturb(Disturbance("drop", "left_arm", {"mass": 3.6, "height": 0.2}))
    vz: list[float] = []
    touched = None
    while touched is None or len(vz) < touched + 30:
        drv.read(0.0, DT)
        vz.append(float(drv.d.qvel[drv.dist.bag_vadr + 2]))
        if touched is None and drv.d.ncon > 0:
            touched = len(vz) - 1
        assert len(vz) < 500, "the bag never touched the forearm"
    return float((np.diff(vz[touched - 1:]) / DT).max())


def test_the_options_reach_every_bag_pair() -> None:
    drv = MujocoDriver(default_config(bag_timeconst=0.05, bag_dampratio=2.0))
    m = drv.m
    bag = m.body("drop_bag").id
    pairs = [i for i in range(m.npair)
             if bag in (m.geom_bodyid[m.pair_geom1[i]], m.geom_bodyid[m.pair_geom2[i]])]
    assert len(pairs) == 6  # three bag geoms x two forearms
    assert np.allclose(m.pair_solref[pairs], (0.05, 2.0))
    others = [i for i in range(m.npair) if i not in pairs]
    assert others and not np.allclose(m.pair_solref[others], (0.05, 2.0))  # the bar's support untouched


def test_a_softer_bag_stops_over_a_longer_time_with_a_lower_peak_force() -> None:
    stiff, default, soft = (drop_on_fixed_bar(tc, 1.5) for tc in (0.01, 0.02, 0.035))
    assert stiff[0] > 1.5 * default[0] > 1.5 * 1.3 * soft[0]  # peak force ~ 1/timeconst
    assert stiff[1] < 0.7 * default[1] < 0.7 * 0.7 * soft[1]  # stopping time ~ timeconst


def test_more_damping_gives_less_bounce() -> None:
    # restitution measured: 0.56 at dampratio 0.2, 0.13 at 1, 0.07 at 1.5 (touch at 1.97 m/s)
    springy, critical, lossy = (drop_on_fixed_bar(0.03, z)[2] for z in (0.2, 1.0, 1.5))
    assert springy > 2 * critical > 2 * 1.3 * lossy
    assert lossy < 0.2


def test_on_the_robot_a_softer_bag_decelerates_less() -> None:
    assert drop_on_forearm(bag_timeconst=0.01) > 1.5 * drop_on_forearm(bag_timeconst=0.03)


def test_bad_values_are_refused() -> None:
    with pytest.raises(ValueError, match="bag_timeconst"):
        default_config(bag_timeconst=0.001)  # under two 1 ms physics steps
    with pytest.raises(ValueError, match="bag_dampratio"):
        default_config(bag_dampratio=0.0)
