"""The visible geoms of an MJCF as Rerun 3D primitives, each in its body's frame.

``body_shapes(model)`` returns, per body that has visible geoms, the static archetypes to log
under that body's entity (whose Transform3D is the body's world pose, see ``arm_view.py``):

    capsule   -> Capsules3D   (MuJoCo: centred, axis local z, half-length size[1])
    cylinder  -> Cylinders3D  (centred, axis local z, half-height size[1])
    box       -> Boxes3D      (half sizes size[0:3])
    sphere    -> Ellipsoids3D (radius size[0])
    ellipsoid -> Ellipsoids3D (semi-axes size[0:3])

What MuJoCo's own viewer hides by default is left out: geoms in groups 3-5 (the tendon
wrapping geoms of ``musashi_arms.xml``), fully transparent geoms, and planes (the floor:
infinite in effect, it would only push the 3D view's framing out). Meshes, height fields and
SDFs are left out too, and named in ``skipped``. Colours are the geoms' ``rgba`` (materials
are not read).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import rerun as rr

FloatArray = npt.NDArray[np.float64]

#: MuJoCo's viewer shows geom groups 0, 1 and 2 unless told otherwise.
VISIBLE_GROUPS = (0, 1, 2)


@dataclass
class BodyShapes:
    """Per body id: (geom entity name, archetype) pairs; plus the geoms not drawn and why."""

    shapes: dict[int, list[tuple[str, Any]]] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)


def xyzw(wxyz: FloatArray) -> rr.Quaternion:
    """A MuJoCo quaternion (w x y z) as Rerun's (x y z w)."""
    w, x, y, z = (float(v) for v in wxyz)
    return rr.Quaternion(xyzw=[x, y, z, w])


def rotate(wxyz: FloatArray, v: FloatArray) -> FloatArray:
    """``v`` rotated by the unit quaternion ``wxyz``."""
    w, u = float(wxyz[0]), np.asarray(wxyz[1:], dtype=np.float64)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def geom_name(model: Any, g: int) -> str:
    """The geom's name, or ``geom{g}`` if it has none (entity-path safe either way)."""
    name = model.geom(g).name or f"geom{g}"
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)


def _shape(model: Any, g: int, rgba: tuple[int, int, int, int]) -> Any | None:
    import mujoco

    kind = int(model.geom_type[g])
    size, pos, quat = model.geom_size[g], model.geom_pos[g], model.geom_quat[g]
    G = mujoco.mjtGeom
    solid = rr.components.FillMode.Solid
    if kind == G.mjGEOM_CAPSULE:
        half = float(size[1])
        start = pos + rotate(quat, np.array([0.0, 0.0, -half]))  # Rerun's capsule starts at one cap
        return rr.Capsules3D(lengths=[2 * half], radii=[float(size[0])], translations=[start],
                             quaternions=[xyzw(quat)], colors=[rgba])
    if kind == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * float(size[1])], radii=[float(size[0])], centers=[pos],
                              quaternions=[xyzw(quat)], colors=[rgba], fill_mode=solid)
    if kind == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size[:3]], centers=[pos], quaternions=[xyzw(quat)],
                          colors=[rgba], fill_mode=solid)
    if kind == G.mjGEOM_SPHERE:
        r = float(size[0])
        return rr.Ellipsoids3D(half_sizes=[[r, r, r]], centers=[pos], colors=[rgba], fill_mode=solid)
    if kind == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size[:3]], centers=[pos], quaternions=[xyzw(quat)],
                               colors=[rgba], fill_mode=solid)
    return None


def body_shapes(model: Any) -> BodyShapes:
    """The visible geoms of ``model`` as archetypes, grouped by body (see module docstring)."""
    import mujoco

    out = BodyShapes()
    for g in range(model.ngeom):
        rgba = tuple(int(round(255 * float(c))) for c in model.geom_rgba[g])
        if int(model.geom_group[g]) not in VISIBLE_GROUPS or rgba[3] == 0:
            continue
        if int(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        shape = _shape(model, g, rgba)  # type: ignore[arg-type]
        if shape is None:
            out.skipped.append(f"{geom_name(model, g)} ({mujoco.mjtGeom(int(model.geom_type[g])).name})")
            continue
        out.shapes.setdefault(int(model.geom_bodyid[g]), []).append((geom_name(model, g), shape))
    return out
