"""Where the lift's 10 kg go: the support, the hands, the elbow (driver alone, no reflex).

The lift experiment's command without the network: both arms at E-p -0.9 rad grasp the bar on
its support at 0.5 s, then the posture's h(θ) moves E-p to -1.57 rad over 1 s (bases at 50 Hz,
feedback off). ``uv run pytest -s tests/test_plant_lift_load_path.py`` prints the load path
(docs/experiments.md, "The lift: where the bar's weight goes" quotes it).
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from musclenet.plant.driver import Disturbance
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

DT = 0.002  # s, control sample
START, END = -0.9, -1.57  # rad, E-p before and after the lift
T_GRASP, T_LIFT, LIFT_TIME, TAIL = 0.5, 1.0, 1.0, 1.0  # s
MASS = 10.0  # kg
ARMS = ("left_arm", "right_arm")


@dataclass
class LiftRun:
    drv: MujocoDriver
    t: np.ndarray  # s
    support: np.ndarray  # N, the support's normal force on the bar
    grip_z: np.ndarray  # N, sum of both grips' vertical constraint forces
    bar_z: np.ndarray  # m, bar height
    f9: np.ndarray  # N, right #9


def _support_force(drv: MujocoDriver, sup: int, bar: int) -> float:
    m, d, c, total = drv.m, drv.d, np.zeros(6), 0.0
    for i in range(d.ncon):
        if {d.contact[i].geom1, d.contact[i].geom2} == {sup, bar}:
            mujoco.mj_contactForce(m, d, i, c)
            total += c[0]
    return total


def _grip_z(drv: MujocoDriver) -> float:
    """Vertical force of both grasp welds (MuJoCo's constraint force, world frame: rows 0-2)."""
    d, total = drv.d, 0.0
    for eq in drv.dist.grasp_eq.values():
        rows = np.flatnonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id == eq))
        if len(rows) >= 3:
            total += float(d.efc_force[rows[2]])
    return total


@pytest.fixture(scope="module")
def lift() -> LiftRun:
    posture = f"0,0,0,{START},0"
    opts = {"tension_noise": "0", "angle_noise": "0", "posture_left_arm": posture,
            "posture_right_arm": posture}
    drv, h = MujocoDriver.from_options(opts), MujocoDriver.from_options(opts)
    drv.activate()
    name = lambda n: mujoco.mj_name2id(drv.m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    sup, bar = name("bar_support_geom"), name("dumbbell_geom")
    rows = []
    q = np.array([0.0, 0.0, 0.0, START, 0.0])
    for k in range(int(round((T_LIFT + LIFT_TIME + TAIL) / DT))):
        t = k * DT
        if k == int(round(T_GRASP / DT)):
            drv.disturb(Disturbance("dumbbell", "", {"mass": MASS}))
        if k % 10 == 0:
            q[3] = START + min(1.0, max(0.0, (t - T_LIFT) / LIFT_TIME)) * (END - START)
            drv.write(t, DT, {arm: h.initial_references(arm, q) for arm in ARMS})
        drv.read(t, DT)
        rows.append((t + DT, _support_force(drv, sup, bar), _grip_z(drv),
                     drv.d.qpos[drv.dist.bar_qadr + 2], drv.true_tensions("right_arm")[8]))
    a = np.array(rows)
    return LiftRun(drv, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def test_the_hands_take_the_bar_off_its_support_and_carry_its_whole_weight(lift: LiftRun) -> None:
    weight = MASS * 9.81
    before = lift.t < T_LIFT
    after = lift.t > T_LIFT + LIFT_TIME + 0.5
    print(f"\nsupport force before the lift {lift.support[before][-1]:.1f} N, after "
          f"{lift.support[after].max():.2f} N (bar weight {weight:.1f} N); first 0 N at "
          f"t = {lift.t[np.argmax((lift.t > T_LIFT) & (lift.support == 0))]:.3f} s; grips' vertical "
          f"force after {lift.grip_z[after].mean():.1f} N; bar raised "
          f"{1e3 * (lift.bar_z[-1] - lift.bar_z[before][-1]):.1f} mm")
    assert lift.support[before][-1] > 0.9 * weight  # resting on the support until the lift
    assert lift.support[after].max() == 0.0  # lifted off: no contact force left
    assert lift.grip_z[after].mean() == pytest.approx(-weight, rel=0.02)  # the hands hold it all
    assert lift.bar_z[-1] > lift.bar_z[before][-1] + 0.005


def test_the_elbow_stops_where_the_stiffness_law_yields_under_the_load(lift: LiftRun) -> None:
    """h(θ) holds a posture with the arm's own gravity-balanced tensions (#9 ~29 N at E-p -1.57);
    the load needs more, and the stiffness law f = T_const + K (w - l_ref) gives it by paying
    out (f - f_h)/K of wire while the elastic element stretches Δn(f) - Δn(f_h): the flexors'
    path is that much longer than the commanded posture's, and the elbow stops short."""
    drv = lift.drv
    arm = "right_arm"
    q = drv.joint_angles(arm)
    commanded = np.array([0.0, 0.0, 0.0, END, 0.0])
    f = drv.true_tensions(arm)
    f_h = drv.holding_tensions(arm, commanded)
    predicted = (f - f_h) / drv.cfg.k_stiff + drv.elastic.elongation(f) - drv.elastic.elongation(f_h)
    short = drv.tendon_lengths_at(arm, q) - drv.tendon_lengths_at(arm, commanded)
    flexors = [drv.table.index_of(n) for n in (9, 10)]
    tau = drv.moment_arms_at(arm, q) @ f
    print(f"\nright arm after the lift: q {np.round(q, 3)}; #9/#10 {f[flexors].round(1)} N "
          f"(load-free h: {f_h[flexors].round(1)} N); #9 max {lift.f9.max():.1f} N; path short of "
          f"the command {np.round(1e3 * short[flexors], 1)} mm, stiffness-law yield "
          f"{np.round(1e3 * predicted[flexors], 1)} mm; E-p torque of the muscles {tau[3]:.2f} N m, "
          f"of the arm's own weight {drv.gravity_torque_at(arm, q)[3]:.2f} N m; "
          f"largest #9 rise per sample {np.diff(lift.f9).max():.2f} N")
    assert q[3] > END + 0.2  # the 10 kg stop the elbow well short of -1.57
    # wire friction (6 N) and damping are all that may differ: < 6 N / K_stiff + slack = 1.5 mm
    np.testing.assert_allclose(short[flexors], predicted[flexors], atol=1.5e-3)
    assert np.diff(lift.f9).max() < 2.0  # a commanded lift raises #9 far slower than C' = 15 N/sample
