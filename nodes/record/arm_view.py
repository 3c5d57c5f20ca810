"""The recorder's 3D view: MuJoCo forward kinematics of the plant model from frame angles.

The recorder never steps physics: it writes each limb's SensorFrame ``joint_angle`` into
``qpos``, runs ``mj_fwdPosition`` at most ``rate_hz`` times per simulated second, and logs

    {robot}/arms/links     LineStrips3D, parent body -> body for every body not on the world
    {robot}/arms/joints    Points3D at the limbs' joint anchors
    {robot}/arms/tendons   LineStrips3D, each tendon's wrap path, colored by its tension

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

from musclenet.protocol.messages import LimbInfo, PlantInfo, SensorFrame

FloatArray = npt.NDArray[np.float64]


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
    """Forward kinematics of the model; ``update`` returns the 3D logs due at a frame."""

    model: Any
    data: Any
    robot: str
    limbs: dict[str, _LimbMap]
    tendon_owner: dict[int, tuple[str, int]]  # tendon id -> (limb, muscle index)
    rate_hz: float = 30.0
    warnings: list[str] = field(default_factory=list)
    _next_t: float = -1.0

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
        view = cls(model, data, robot, limbs, _tendon_owners(model, info), rate_hz, warnings)
        return view, warnings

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

    def draw(self) -> list[tuple[str, Any]]:
        """Run forward kinematics on the current ``qpos`` and return the 3D archetypes."""
        import mujoco

        m, d = self.model, self.data
        mujoco.mj_fwdPosition(m, d)
        base = f"{self.robot}/arms"
        links = [np.vstack([d.xpos[m.body_parentid[b]], d.xpos[b]]) for b in range(1, m.nbody)
                 if m.body_parentid[b] != 0]
        anchors = np.vstack([d.xanchor[j] for lm in self.limbs.values() for j in lm.joint_ids])
        out: list[tuple[str, Any]] = [
            (f"{base}/links", rr.LineStrips3D(links, radii=0.012, colors=[(150, 150, 160)])),
            (f"{base}/joints", rr.Points3D(anchors, radii=0.02, colors=[(60, 60, 70)])),
        ]
        strips, colors = self._tendons()
        if strips:
            out.append((f"{base}/tendons", rr.LineStrips3D(strips, radii=0.004, colors=colors)))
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
        """Gray for unowned tendons; owned ones go from yellow (slack) to red (max tension)."""
        owner = self.tendon_owner.get(tendon)
        if owner is None:
            return (120, 120, 120)
        lm = self.limbs.get(owner[0])
        if lm is None or lm.tension is None or owner[1] >= len(lm.tension):
            return (200, 180, 60)
        x = float(np.clip(lm.tension[owner[1]] / lm.max_tension, 0.0, 1.0))
        return (230, int(200 * (1 - x)), 40)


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
