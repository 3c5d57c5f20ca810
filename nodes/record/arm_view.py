"""The recorder's 3D view: the plant model's bodies and tendons, posed as the plant has them.

Static, once PlantInfo is known: every visible geom of the MJCF as a Rerun primitive under its
body's entity (``body_geometry.py``). Per update, at most ``rate_hz`` times per simulated second:

    {robot}/arms/bodies/{body}          Transform3D: the body's world pose, one entity per body
    {robot}/arms/bodies/{body}/{geom}   the body's geoms (static, in the body's frame)
    {robot}/arms/tendons                LineStrips3D, each tendon's wrap path, coloured by the
                                        tension of its muscle on ``TENSION_COLORMAP`` (0 N to the
                                        limb's ``max_tension``, stated in the 3D view's name)

Poses come from the plant's optional BodyPoses stream (``poses``) when it sends one: the
simulation's own ``xpos``/``xquat``, free bodies (the disturbance objects) included. Until one
arrives, and for drivers that send none (a real robot), the bodies are posed by forward
kinematics of the frames' ``joint_angle`` (``update``): bodies that no limb joint moves stay
where the model puts them. Tendon paths always come from that forward kinematics (the frames'
angles carry the potentiometer noise, ~0.002 rad).

Joint names in PlantInfo may be the model's names or the names without a limb prefix
(``E_p`` for ``l_E_p``); ``_find_joint`` tries both. ``ArmView.load`` returns ``None`` and a
reason instead of raising, so the recorder keeps recording without a 3D view.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import rerun as rr

from musclenet.nodes.record.body_geometry import BodyShapes, body_shapes, xyzw
from musclenet.protocol.messages import BodyPoses, LimbInfo, PlantInfo, SensorFrame

FloatArray = npt.NDArray[np.float64]

#: Tendon colour by tension / max_tension: blue (slack) - cyan - green - yellow - red (f_max);
#: bright at both ends, so every tendon stays visible on the viewer's dark background.
TENSION_COLORMAP: tuple[tuple[int, int, int], ...] = (
    (40, 110, 255), (0, 200, 210), (110, 215, 60), (255, 205, 0), (230, 30, 30))
TENSION_COLORMAP_TEXT = "blue 0 N → cyan → green → yellow → red f_max"


def tension_color(tension: float, max_tension: float) -> tuple[int, int, int]:
    """``TENSION_COLORMAP`` at ``tension / max_tension`` (clipped to 0..1), linearly interpolated."""
    x = float(np.clip(tension / max_tension, 0.0, 1.0)) * (len(TENSION_COLORMAP) - 1)
    i = min(int(x), len(TENSION_COLORMAP) - 2)
    a, b, w = TENSION_COLORMAP[i], TENSION_COLORMAP[i + 1], x - i
    return tuple(int(round(ca + (cb - ca) * w)) for ca, cb in zip(a, b, strict=True))  # type: ignore[return-value]


def body_part(name: str, index: int) -> str:
    """The entity segment of body ``index``: its name made path-safe, ``world`` for body 0."""
    if index == 0:
        return "world"
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name) or f"body{index}"


def default_model_path() -> Path:
    """Where the plant's MJCF lives: ``musclenet/plant/musashi/musashi_arms.xml``."""
    import musclenet.plant.musashi

    return Path(musclenet.plant.musashi.__file__).parent / "musashi_arms.xml"


def _prefixes(limb: str) -> list[str]:
    """Likely joint-name prefixes of a limb: ``left_arm`` -> left_arm_, left_, l_, L_."""
    head = limb.split("_")[0]
    return [f"{limb}_", f"{head}_", f"{head[:1]}_", f"{head[:1].upper()}_"]


def _find_joint(names: list[str], limb: str, joint: str) -> int:
    """Index in ``names`` of ``joint`` of ``limb`` (exact, prefixed, or unique suffix); -1 if none."""
    if joint in names:
        return names.index(joint)
    for p in _prefixes(limb):
        if p + joint in names:
            return names.index(p + joint)
    hits = [i for i, n in enumerate(names) if n.endswith("_" + joint) and n[:1].lower() == limb[:1].lower()]
    return hits[0] if len(hits) == 1 else -1


@dataclass
class _LimbMap:
    qpos_adr: list[int]
    joint_ids: list[int]
    tension: FloatArray | None = None
    max_tension: float = 100.0


@dataclass
class ArmView:
    """The model's bodies and tendons; ``update``/``poses`` return the 3D logs due now."""

    model: Any
    data: Any
    robot: str
    limbs: dict[str, _LimbMap]
    tendon_owner: dict[int, tuple[str, int]]  # tendon id -> (limb, muscle index)
    rate_hz: float = 30.0
    warnings: list[str] = field(default_factory=list)
    shapes: BodyShapes = field(default_factory=BodyShapes)
    #: what poses the bodies: "joint angles" until the first BodyPoses, then "BodyPoses"
    posed_by: str = "joint angles"
    unknown_bodies: set[str] = field(default_factory=set)
    _next_t: float = -1.0
    _body_index: dict[str, int] = field(default_factory=dict)

    @classmethod
    def load(cls, info: PlantInfo, robot: str, path: Path | None = None,
             rate_hz: float = 30.0) -> tuple[ArmView | None, list[str]]:
        """Build the view for ``info``'s limbs from the MJCF at ``path``; (None, reasons) if impossible."""
        path = path or default_model_path()
        if not path.is_file():
            return None, [f"3D view off: no model at {path}"]
        try:
            os.environ.setdefault("MUJOCO_GL", "egl")
            import mujoco

            model = mujoco.MjModel.from_xml_path(str(path))
            data = mujoco.MjData(model)
        except Exception as exc:  # noqa: BLE001 - any load failure only disables the view
            return None, [f"3D view off: cannot load {path}: {type(exc).__name__}: {exc}"]
        names = [model.joint(i).name for i in range(model.njnt)]
        warnings: list[str] = []
        limbs: dict[str, _LimbMap] = {}
        for limb in info.limbs:
            ids = [_find_joint(names, limb.name, j) for j in limb.joint_names]
            missing = [j for j, i in zip(limb.joint_names, ids, strict=True) if i < 0]
            if missing:
                warnings.append(f"3D view: limb {limb.name}: joints {missing} not in {path.name}; "
                                "limb not drawn")
                continue
            limbs[limb.name] = _LimbMap([int(model.jnt_qposadr[i]) for i in ids], ids,
                                        max_tension=max(limb.max_tension, 1e-6))
        if not limbs:
            return None, warnings + ["3D view off: no limb's joints found in the model"]
        shapes = body_shapes(model)
        if shapes.skipped:
            warnings.append(f"3D view: geoms not drawn (no primitive for them): {', '.join(shapes.skipped)}")
        mujoco.mj_fwdPosition(model, data)
        view = cls(model, data, robot, limbs, _tendon_owners(model, info), rate_hz, warnings, shapes)
        view._body_index = {model.body(b).name: b for b in range(1, model.nbody)}
        return view, warnings

    @property
    def base(self) -> str:
        return f"{self.robot}/arms"

    def body_path(self, b: int) -> str:
        """The entity of body ``b`` (its Transform3D; its geoms are children)."""
        return f"{self.base}/bodies/{body_part(self.model.body(b).name, b)}"

    def max_tension(self) -> float:
        """The top of the tendon colour scale: the largest ``max_tension`` of the drawn limbs (N)."""
        return max(lm.max_tension for lm in self.limbs.values())

    def statics(self) -> list[tuple[str, Any]]:
        """What is logged once: axes convention and every body's geoms in its own frame."""
        out: list[tuple[str, Any]] = [(self.base, rr.ViewCoordinates.RIGHT_HAND_Z_UP)]
        for b, items in sorted(self.shapes.shapes.items()):
            out += [(f"{self.body_path(b)}/{name}", shape) for name, shape in items]
        return out

    def update(self, limb: str, frame: SensorFrame) -> list[tuple[str, Any]]:
        """Take ``frame``'s angles; if a 1/rate_hz sim-time step has passed, return the logs."""
        lm = self.limbs.get(limb)
        if lm is None or len(frame.joint_angle) != len(lm.qpos_adr):
            return []
        self.data.qpos[lm.qpos_adr] = frame.joint_angle
        lm.tension = frame.tension
        if frame.t < self._next_t:
            return []
        self._next_t = frame.t + 1.0 / self.rate_hz
        return self.draw()

    def poses(self, msg: BodyPoses) -> list[tuple[str, Any]]:
        """The body transforms of a BodyPoses message (from then on, frames pose no bodies)."""
        self.posed_by = "BodyPoses"
        pos, quat = msg.pos.reshape(-1, 3), msg.quat.reshape(-1, 4)
        out: list[tuple[str, Any]] = []
        for i, name in enumerate(msg.bodies):
            b = self._body_index.get(name)
            if b is None:
                self.unknown_bodies.add(name)
                continue
            out.append((self.body_path(b), rr.Transform3D(translation=pos[i], quaternion=xyzw(quat[i]))))
        return out

    def draw(self) -> list[tuple[str, Any]]:
        """Forward kinematics of the current ``qpos``: tendons, and the bodies unless BodyPoses pose them."""
        import mujoco

        m, d = self.model, self.data
        mujoco.mj_fwdPosition(m, d)
        out: list[tuple[str, Any]] = []
        if self.posed_by != "BodyPoses":
            out += [(self.body_path(b), rr.Transform3D(translation=d.xpos[b], quaternion=xyzw(d.xquat[b])))
                    for b in range(1, m.nbody)]
        strips, colors = self._tendons()
        if strips:
            out.append((f"{self.base}/tendons", rr.LineStrips3D(strips, radii=0.003, colors=colors)))
        return out

    def _tendons(self) -> tuple[list[FloatArray], list[tuple[int, int, int]]]:
        m, d = self.model, self.data
        points = d.wrap_xpos.reshape(-1, 3)
        objs = d.wrap_obj.reshape(-1)
        strips: list[FloatArray] = []
        colors: list[tuple[int, int, int]] = []
        for i in range(m.ntendon):
            adr, num = int(d.ten_wrapadr[i]), int(d.ten_wrapnum[i])
            if num < 2:
                continue
            color = self._tendon_color(i)
            current: list[FloatArray] = []
            for k in range(adr, adr + num):
                if objs[k] == -2:  # pulley: the path restarts
                    if len(current) >= 2:
                        strips.append(np.vstack(current))
                        colors.append(color)
                    current = []
                    continue
                current.append(points[k])
            if len(current) >= 2:
                strips.append(np.vstack(current))
                colors.append(color)
        return strips, colors

    def _tendon_color(self, tendon: int) -> tuple[int, int, int]:
        """Grey for tendons of no muscle (or before any frame); owned ones on ``TENSION_COLORMAP``."""
        owner = self.tendon_owner.get(tendon)
        if owner is None:
            return (120, 120, 120)
        lm = self.limbs.get(owner[0])
        if lm is None or lm.tension is None or owner[1] >= len(lm.tension):
            return (120, 120, 120)
        return tension_color(float(lm.tension[owner[1]]), lm.max_tension)


def _tendon_owners(model: Any, info: PlantInfo) -> dict[int, tuple[str, int]]:
    """Match tendons to (limb, muscle index) by name (see ``_find_tendon``)."""
    names = [model.tendon(i).name for i in range(model.ntendon)]
    owners: dict[int, tuple[str, int]] = {}
    for limb in info.limbs:
        for mi, muscle in enumerate(limb.muscle_names):
            number = limb.muscle_numbers[mi] if mi < len(limb.muscle_numbers) else mi + 1
            tid = _find_tendon(names, limb, muscle, number)
            if tid >= 0:
                owners[tid] = (limb.name, mi)
    return owners


def _find_tendon(names: list[str], limb: LimbInfo, muscle: str, number: int) -> int:
    """Index of a muscle's tendon: ``{limb prefix}m{NN}_{muscle}`` (the plant's MJCF), then
    ``{limb prefix}{muscle}``, then the bare name; -1 if none."""
    for p in _prefixes(limb.name):
        for candidate in (f"{p}m{number:02d}_{muscle}", f"{p}{muscle}"):
            if candidate in names:
                return names.index(candidate)
    return names.index(muscle) if muscle in names else -1
