"""The dropped bag's body model (plant option ``bag_model``): one rigid body, or handles with a
dumbbell hanging from them.

``"rigid"`` (default) is the MJCF as committed: the bag is one 3.6 kg body whose only give is its
soft contact with the forearm (``bag_timeconst``, ``bag_dampratio``). ``"hanging"`` splits it at
load time (``mujoco.MjSpec``, the committed XML is untouched): the ``drop_bag`` body keeps the
handles/fabric geoms and contact pairs but only ``bag_handle_mass``; a contact-free child body
``drop_bag_dumbbell`` carries the rest of the mass and hangs from it on a slide joint
``drop_bag_link`` along the handles' z axis, a linear spring-damper of stiffness
``bag_link_stiffness`` and damping ratio ``bag_link_dampratio`` (the bag's fabric and straps).
Reasons and ranges: plant/README.md ("The bag's body").
"""
from __future__ import annotations

import math

import mujoco

BAG_MODELS = ("rigid", "hanging")
BAG_BODY = "drop_bag"
DUMBBELL_BODY = "drop_bag_dumbbell"
LINK_JOINT = "drop_bag_link"
#: the dumbbell's rest position below the handles' frame (m): under the bag's sides, clear of
#: the forearm; it has no contacts, so it only sets the pendulum arm of the hanging mass
DUMBBELL_DROP = 0.12
#: a 3.6 kg dumbbell as a solid cylinder of radius 4 cm, length 20 cm, axis along x (kg m² per kg)
DUMBBELL_INERTIA_PER_KG = (0.5 * 0.04**2, (3 * 0.04**2 + 0.2**2) / 12, (3 * 0.04**2 + 0.2**2) / 12)


def link_damping(stiffness: float, mass: float, dampratio: float) -> float:
    """Damping (N s/m) of a spring-damper of ``stiffness`` (N/m) carrying ``mass`` (kg) with
    damping ratio ``dampratio``: 2 ζ √(k m)."""
    return 2.0 * dampratio * math.sqrt(stiffness * mass)


def load_model(xml_path: str, bag_model: str, handle_mass: float, stiffness: float,
               dampratio: float) -> mujoco.MjModel:
    """The MJCF at ``xml_path`` with the bag of ``bag_model`` (module docstring). ``"rigid"``
    compiles the file as it is; ``"hanging"`` keeps the rigid bag's total mass, split into
    ``handle_mass`` and a dumbbell."""
    if bag_model == "rigid":
        return mujoco.MjModel.from_xml_path(xml_path)
    if bag_model != "hanging":
        raise ValueError(f"bag_model must be one of {BAG_MODELS}, got {bag_model!r}")
    spec = mujoco.MjSpec.from_file(xml_path)
    bag = spec.body(BAG_BODY)
    total = float(mujoco.MjModel.from_xml_path(xml_path).body(BAG_BODY).mass[0])
    if not 0.0 < handle_mass < total:
        raise ValueError(f"bag_handle_mass must be in (0, {total:g}) kg, got {handle_mass}")
    dumbbell_mass = total - handle_mass
    bag.mass = handle_mass
    bag.inertia = [i * handle_mass / total for i in bag.inertia]
    dumbbell = bag.add_body(name=DUMBBELL_BODY, pos=[0.0, 0.0, -DUMBBELL_DROP])
    dumbbell.explicitinertial = True
    dumbbell.mass = dumbbell_mass
    dumbbell.inertia = [i * dumbbell_mass for i in DUMBBELL_INERTIA_PER_KG]
    link = dumbbell.add_joint(name=LINK_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    link.stiffness = [stiffness, 0.0, 0.0]
    link.damping = [link_damping(stiffness, dumbbell_mass, dampratio), 0.0, 0.0]
    dumbbell.add_geom(name="drop_bag_dumbbell_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[0.04, 0.1, 0.0], quat=[0.7071068, 0.0, 0.7071068, 0.0],
                      contype=0, conaffinity=0, mass=0.0, rgba=[0.2, 0.2, 0.2, 1.0])
    return spec.compile()


def contact_timeconst(m: mujoco.MjModel, timeconst: float) -> float:
    """The bag contact's solref time constant (s) that gives the compiled bag the stiffness in N/m
    that ``timeconst`` gives the rigid bag of the same total mass.

    MuJoCo's soft contact is a spring-damper per unit of the constrained mass (stiffness ∝ m/τ²):
    the same τ on the light handles alone would be ~12× softer, and the dumbbell's pull would
    sink them through the forearm. τ √(m_handles / m_total) keeps the contact's N/m (and its
    sink under the whole weight, bag_timeconst's documented meaning) and the damping ratio.
    For the rigid bag it is ``timeconst`` itself."""
    dumbbell = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, DUMBBELL_BODY)
    if dumbbell < 0:
        return timeconst
    handle = float(m.body(BAG_BODY).mass[0])
    return timeconst * math.sqrt(handle / (handle + float(m.body_mass[dumbbell])))
