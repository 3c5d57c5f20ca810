"""Generate ``musashi_arms.xml`` (the committed, plain MJCF) from one left-arm description.

The right arm is the mirror image of the left one through the sagittal (x-z) plane, so every
y coordinate flips and the roll/yaw axes (x, z) flip sign while pitch axes (y) stay. That makes
the same joint vector mean the same anatomical posture on both arms (see plant/README.md).

Run ``uv run python -m musclenet.plant.musashi.mjcf_gen`` after editing; the XML is what the driver and
MuJoCo's own viewer load. Numbers here are the physical model; their reasons are in README.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

XML_PATH = Path(__file__).with_name("musashi_arms.xml")

SHOULDER = (0.0, 0.19, 1.32)  # m, left shoulder centre in the torso (world) frame
UPPER_ARM_LEN = 0.28  # m, shoulder centre -> elbow axis
HAND_OFFSET = 0.26  # m, elbow -> palm centre (forearm 0.22 + half hand)

# (name, axis in left-arm frame, lower, upper) per DOF; radians.
SHOULDER_JOINTS = (
    ("S_p", (0, 1, 0), -3.0, 1.0),  # negative = forward flexion
    ("S_r", (1, 0, 0), -0.2, 2.6),  # positive = abduction (arm away from the torso)
    ("S_y", (0, 0, 1), -1.4, 1.4),  # positive = external rotation
)
ELBOW_P = ("E_p", (0, 1, 0), -2.4, 0.0)  # 0 = fully extended limit, negative = flexion
ELBOW_Y = ("E_y", (0, 0, 1), -1.4, 1.4)  # positive = supination (the way #9 turns it)


@dataclass(frozen=True)
class Site:
    """A named point in one of the arm's bodies (left-arm coordinates, that body's frame)."""

    name: str
    body: str  # torso | upper_arm | ulna | radius
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class Wrap:
    """A wrapping geom (by short name) and its optional side site, inserted after ``after``."""

    geom: str
    side: str | None


# Muscle paths: an ordered list of sites and wraps. Torso sites are relative to the shoulder.
MUSCLES: tuple[tuple[int, str, tuple[Site | Wrap, ...]], ...] = (
    (1, "deltoid_anterior", (
        Site("o", "torso", (0.05, -0.01, 0.05)),
        Wrap("head", "m01_side"),
        Site("i", "upper_arm", (0.025, 0.025, -0.13)),
    )),
    (2, "deltoid_posterior", (
        Site("o", "torso", (-0.05, -0.01, 0.05)),
        Wrap("head", "m02_side"),
        Site("i", "upper_arm", (-0.025, 0.025, -0.13)),
    )),
    (3, "deltoid_middle", (
        Site("o", "torso", (0.0, 0.02, 0.06)),
        Wrap("head", "m03_side"),
        Site("i", "upper_arm", (0.0, 0.038, -0.13)),
    )),
    (4, "latissimus_pectoral", (
        Site("o", "torso", (0.02, -0.10, -0.10)),
        Site("i", "upper_arm", (0.01, -0.03, -0.10)),
    )),
    (5, "infraspinatus", (
        Site("o", "torso", (-0.07, -0.05, -0.015)),
        Wrap("humerus", "m05_side"),
        Site("i", "upper_arm", (0.012, 0.03, -0.015)),
    )),
    (6, "subscapularis", (
        Site("o", "torso", (0.06, -0.05, -0.015)),
        Wrap("humerus", "m06_side"),
        Site("i", "upper_arm", (-0.012, 0.03, -0.015)),
    )),
    (7, "triceps", (
        Site("o", "upper_arm", (-0.03, 0.0, -0.08)),
        Wrap("elbow", "m07_side"),
        Site("i", "ulna", (-0.025, 0.0, 0.015)),
    )),
    (8, "pronator", (
        Site("o", "ulna", (0.0, -0.03, -0.17)),
        Wrap("radius", "m08_side"),
        Site("i", "radius", (0.006, 0.02, -0.17)),
    )),
    (9, "biceps_brachii", (
        Site("o", "torso", (0.015, 0.0, 0.055)),
        Wrap("head", "m09_side_head"),
        Site("via", "upper_arm", (0.035, 0.0, -0.10)),
        Wrap("elbow", "m09_side_elbow"),
        Site("via2", "ulna", (0.028, 0.0, -0.045)),
        Wrap("radius", "m09_side_radius"),
        Site("i", "radius", (-0.008, -0.02, -0.05)),
    )),
    (10, "brachialis", (
        Site("o", "upper_arm", (0.025, 0.0, -0.16)),
        Site("i", "ulna", (0.02, 0.0, -0.04)),
    )),
)

# Side sites (body, position): near the middle of each wrapped arc (MuJoCo 4 semantics).
SIDE_SITES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "m01_side": ("upper_arm", (0.045, 0.03, 0.0)),
    "m02_side": ("upper_arm", (-0.045, 0.03, 0.0)),
    "m03_side": ("upper_arm", (0.0, 0.06, 0.0)),
    "m05_side": ("upper_arm", (-0.03, 0.035, -0.015)),
    "m06_side": ("upper_arm", (0.03, 0.035, -0.015)),
    "m07_side": ("upper_arm", (-0.04, 0.0, -0.28)),
    "m08_side": ("ulna", (0.035, 0.0, -0.17)),
    "m09_side_head": ("upper_arm", (0.05, 0.0, 0.01)),
    "m09_side_elbow": ("upper_arm", (0.045, 0.0, -0.28)),
    "m09_side_radius": ("radius", (0.0, -0.035, -0.05)),
}

# Wrapping geoms: body, type, size, pos, (optional) quat.
WRAPS: dict[str, tuple[str, str, str, tuple[float, float, float], str]] = {
    "head": ("upper_arm", "sphere", "0.04", (0.0, 0.0, 0.0), ""),
    "humerus": ("upper_arm", "cylinder", "0.025 0.02", (0.0, 0.0, -0.015), ""),
    "elbow": ("upper_arm", "cylinder", "0.02 0.03", (0.0, 0.0, -UPPER_ARM_LEN), "0.7071068 0.7071068 0 0"),
    "radius": ("radius", "cylinder", "0.015 0.03", (0.0, 0.0, -0.10), ""),
}

# Physical parameters baked into the XML (see README.md for reasons).
TENDON_FRICTIONLOSS = 6.0  # N, dry friction along each wire path
TENDON_DAMPING = 20.0  # N s/m, viscous loss of the elastic element
MAX_TENSION = 500.0  # N, motor / load-cell physical maximum (ctrlrange)
JOINT_DAMPING = 0.05  # N m s/rad, joint-module bearings
JOINT_FRICTION = 0.02  # N m, joint-module bearings / potentiometer wiper
JOINT_ARMATURE = 0.002  # kg m^2, rotor-like inertia of each joint module (and conditioning)

MASS_UPPER_ARM = 1.6  # kg, incl. the elbow/forearm muscle modules it carries
MASS_ULNA = 0.7  # kg, forearm frame + elbow joint module
MASS_RADIUS_HAND = 0.5  # kg, rotating forearm part + hand

DROP_PARK = (1.5, 0.0, 0.2)
BAR_PARK = (1.5, 0.6, 0.2)
SUPPORT_PARK = (1.5, 0.6, -0.5)


def _fmt(v: tuple[float, ...]) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def _mirror(v: tuple[float, float, float], side: str) -> tuple[float, float, float]:
    return (v[0], -v[1], v[2]) if side == "right" else v


def _axis(a: tuple[int, int, int], side: str) -> tuple[float, float, float]:
    # Mirror of a rotation axis through the x-z plane: -M a (pitch axes keep, roll/yaw flip).
    if side == "right":
        return (-a[0], a[1], -a[2])
    return (float(a[0]), float(a[1]), float(a[2]))


def _sites_for(side: str, body: str) -> list[str]:
    out = []
    for num, _name, path in MUSCLES:
        for el in path:
            if isinstance(el, Site) and el.body == body:
                pos = el.pos
                if body == "torso":
                    pos = (pos[0] + SHOULDER[0], pos[1] + SHOULDER[1], pos[2] + SHOULDER[2])
                out.append(
                    f'<site name="{side}_m{num:02d}_{el.name}" pos="{_fmt(_mirror(pos, side))}" '
                    f'size="0.004" rgba="0.9 0.3 0.3 1" group="3"/>'
                )
    for sname, (sbody, pos) in SIDE_SITES.items():
        if sbody == body:
            out.append(
                f'<site name="{side}_{sname}" pos="{_fmt(_mirror(pos, side))}" size="0.003" '
                f'rgba="0.3 0.9 0.3 1" group="4"/>'
            )
    return out


def _wraps_for(side: str, body: str) -> list[str]:
    out = []
    for wname, (wbody, wtype, size, pos, quat) in WRAPS.items():
        if wbody != body:
            continue
        q = f' quat="{quat}"' if quat else ""
        out.append(
            f'<geom name="{side}_wrap_{wname}" type="{wtype}" size="{size}" '
            f'pos="{_fmt(_mirror(pos, side))}"{q} class="wrap"/>'
        )
    return out


def _joint(side: str, spec: tuple[str, tuple[int, int, int], float, float]) -> str:
    name, axis, lo, hi = spec
    return (
        f'<joint name="{side}_{name}" axis="{_fmt(_axis(axis, side))}" '
        f'range="{lo:.6g} {hi:.6g}" class="arm_joint"/>'
    )


def _arm(side: str) -> str:
    sh = _fmt(_mirror(SHOULDER, side))
    ind = "\n      "
    ua_sites = ind.join(_sites_for(side, "upper_arm") + _wraps_for(side, "upper_arm"))
    ul_sites = ind.join(_sites_for(side, "ulna") + _wraps_for(side, "ulna"))
    ra_sites = ind.join(_sites_for(side, "radius") + _wraps_for(side, "radius"))
    sj = ind.join(_joint(side, j) for j in SHOULDER_JOINTS)
    return f"""
    <body name="{side}_upper_arm" pos="{sh}">
      {sj}
      <inertial pos="0 0 -0.12" mass="{MASS_UPPER_ARM}" diaginertia="0.0111 0.0111 0.0013"/>
      <geom name="{side}_upper_arm_geom" type="capsule" fromto="0 0 -0.03 0 0 -0.25" size="0.035"
            class="bone"/>
      {ua_sites}
      <body name="{side}_ulna" pos="0 0 {-UPPER_ARM_LEN}">
        {_joint(side, ELBOW_P)}
        <inertial pos="0 0 -0.10" mass="{MASS_ULNA}" diaginertia="0.0030 0.0030 0.0004"/>
        <geom name="{side}_forearm_geom" type="capsule" fromto="0 0 -0.02 0 0 -0.22" size="0.03"
              class="bone"/>
        <site name="{side}_elbow" pos="0 0 0" size="0.006" rgba="1 1 0 1" group="3"/>
        {ul_sites}
        <body name="{side}_radius" pos="0 0 0">
          {_joint(side, ELBOW_Y)}
          <inertial pos="0 0 -0.20" mass="{MASS_RADIUS_HAND}" diaginertia="0.0012 0.0012 0.0004"/>
          <geom name="{side}_hand_geom" type="box" pos="0 0 {-HAND_OFFSET}" size="0.02 0.045 0.04"
                class="bone"/>
          <site name="{side}_grip" pos="0 0 {-HAND_OFFSET}" size="0.008" rgba="0 0.6 1 1"
                group="3"/>
          {ra_sites}
        </body>
      </body>
    </body>"""


def _tendons(side: str) -> str:
    lines = []
    for num, name, path in MUSCLES:
        parts = []
        for el in path:
            if isinstance(el, Site):
                parts.append(f'<site site="{side}_m{num:02d}_{el.name}"/>')
            else:
                ss = f' sidesite="{side}_{el.side}"' if el.side else ""
                parts.append(f'<geom geom="{side}_wrap_{el.geom}"{ss}/>')
        body = "\n      ".join(parts)
        lines.append(
            f'<spatial name="{side}_m{num:02d}_{name}" class="muscle">\n      {body}\n    </spatial>'
        )
    return "\n    ".join(lines)


def _actuators(side: str) -> str:
    return "\n    ".join(
        f'<motor name="{side}_m{num:02d}_motor" tendon="{side}_m{num:02d}_{name}" gear="1" '
        f'ctrlrange="{-MAX_TENSION:.6g} 0"/>'
        for num, name, _ in MUSCLES
    )


def _torso_sites() -> str:
    return "\n      ".join(_sites_for("left", "torso") + _sites_for("right", "torso"))


def generate() -> str:
    """The complete MJCF text."""
    return f"""<!-- GENERATED by plant/musashi/mjcf_gen.py: edit that file and regenerate. Units: SI. -->
<!-- Musashi-like fixed upper body with two 5-DOF arms and 10 wire muscles per arm. -->
<mujoco model="musashi_arms">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <size memory="8M"/>
  <visual><global offwidth="1280" offheight="960"/></visual>

  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <default class="bone"><geom rgba="0.85 0.85 0.8 1"/></default>
    <default class="wrap"><geom rgba="0.4 0.6 0.9 0.3" group="3"/></default>
    <default class="arm_joint">
      <joint type="hinge" limited="true" damping="{JOINT_DAMPING}" frictionloss="{JOINT_FRICTION}"
             armature="{JOINT_ARMATURE}" solreflimit="0.002 1" solimplimit="0.99 0.999 0.001"
             solimpfriction="0.999 0.999 0.001"/>
    </default>
    <default class="muscle">
      <tendon frictionloss="{TENDON_FRICTIONLOSS}" damping="{TENDON_DAMPING}"
              solimpfriction="0.999 0.999 0.001" width="0.003" rgba="0.8 0.2 0.2 1"/>
    </default>
    <default class="parked"><equality solref="0.005 1"/></default>
  </default>

  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.3 0.3 0.35 1"/>
    <body name="torso" pos="0 0 0">
      <geom name="chest" type="box" pos="0 0 1.15" size="0.10 0.14 0.22" class="bone"/>
      <geom name="head" type="sphere" pos="0 0 1.55" size="0.10" class="bone"/>
      <geom name="pelvis" type="box" pos="0 0 0.85" size="0.09 0.13 0.08" class="bone"/>
      {_torso_sites()}
    </body>
    {_arm("left")}
    {_arm("right")}

    <!-- Disturbance bodies, parked out of the way until a disturbance request uses them. -->
    <body name="drop_bag" pos="{_fmt(DROP_PARK)}">
      <freejoint name="drop_bag_free"/>
      <!-- A bag that drapes over the forearm: a top and two hanging sides (COM below the
           contact, so it rests on a round forearm instead of tipping off). -->
      <inertial pos="0 0 -0.03" mass="3.6" diaginertia="0.012 0.010 0.012"/>
      <geom name="drop_bag_top" type="box" size="0.08 0.06 0.01" rgba="0.5 0.35 0.2 1"/>
      <geom name="drop_bag_side1" type="box" pos="0 0.05 -0.06" size="0.08 0.01 0.05"
            rgba="0.5 0.35 0.2 1"/>
      <geom name="drop_bag_side2" type="box" pos="0 -0.05 -0.06" size="0.08 0.01 0.05"
            rgba="0.5 0.35 0.2 1"/>
    </body>
    <body name="dumbbell" pos="{_fmt(BAR_PARK)}">
      <freejoint name="dumbbell_free"/>
      <geom name="dumbbell_geom" type="capsule" size="0.02 0.2" mass="10"
            rgba="0.2 0.2 0.2 1"/>
      <site name="bar_grip_left" pos="0 0 0.19" size="0.008"/>
      <site name="bar_grip_right" pos="0 0 -0.19" size="0.008"/>
    </body>
    <body name="bar_support" mocap="true" pos="{_fmt(SUPPORT_PARK)}">
      <geom name="bar_support_geom" type="box" size="0.08 0.35 0.02" rgba="0.5 0.5 0.4 1"/>
    </body>
  </worldbody>

  <contact>
    <!-- The bag: soft, overdamped contact (no bounce); only with the forearms. -->
    <pair geom1="drop_bag_top" geom2="left_forearm_geom" solref="0.03 1.5"
          solimp="0.9 0.95 0.01" friction="1 1 0.005 0.0001 0.0001" condim="3"/>
    <pair geom1="drop_bag_top" geom2="right_forearm_geom" solref="0.03 1.5"
          solimp="0.9 0.95 0.01" friction="1 1 0.005 0.0001 0.0001" condim="3"/>
    <pair geom1="drop_bag_side1" geom2="left_forearm_geom" solref="0.03 1.5"
          solimp="0.9 0.95 0.01" friction="1 1 0.005 0.0001 0.0001" condim="3"/>
    <pair geom1="drop_bag_side1" geom2="right_forearm_geom" solref="0.03 1.5"
          solimp="0.9 0.95 0.01" friction="1 1 0.005 0.0001 0.0001" condim="3"/>
    <pair geom1="drop_bag_side2" geom2="left_forearm_geom" solref="0.03 1.5"
          solimp="0.9 0.95 0.01" friction="1 1 0.005 0.0001 0.0001" condim="3"/>
    <pair geom1="drop_bag_side2" geom2="right_forearm_geom" solref="0.03 1.5"
          solimp="0.9 0.95 0.01" friction="1 1 0.005 0.0001 0.0001" condim="3"/>
    <pair geom1="dumbbell_geom" geom2="bar_support_geom" solref="0.01 1"
          friction="1 1 0.005 0.0001 0.0001" condim="3"/>
  </contact>

  <equality>
    <weld name="drop_bag_park" body1="drop_bag" class="parked"/>
    <weld name="dumbbell_park" body1="dumbbell" class="parked"/>
    <!-- A firm power grip: each hand's grip frame welded to the bar (position and orientation);
         the bar's grip sites are placed on the hands' frames when the bar is grasped. -->
    <weld name="left_grasp" site1="left_grip" site2="bar_grip_left" active="false"
          solref="0.005 1"/>
    <weld name="right_grasp" site1="right_grip" site2="bar_grip_right" active="false"
          solref="0.005 1"/>
    <joint name="left_fix_S_p" joint1="left_S_p" active="false" solref="0.005 1"/>
    <joint name="left_fix_S_r" joint1="left_S_r" active="false" solref="0.005 1"/>
    <joint name="left_fix_S_y" joint1="left_S_y" active="false" solref="0.005 1"/>
    <joint name="right_fix_S_p" joint1="right_S_p" active="false" solref="0.005 1"/>
    <joint name="right_fix_S_r" joint1="right_S_r" active="false" solref="0.005 1"/>
    <joint name="right_fix_S_y" joint1="right_S_y" active="false" solref="0.005 1"/>
  </equality>

  <tendon>
    {_tendons("left")}
    {_tendons("right")}
  </tendon>

  <actuator>
    {_actuators("left")}
    {_actuators("right")}
  </actuator>
</mujoco>
"""


def main() -> None:
    XML_PATH.write_text(generate())
    print(f"wrote {XML_PATH}")


if __name__ == "__main__":
    main()
