"""Entity-path segments and series labels of muscles and joints, and which of them the paper's
figures show (#9 biceps, #10 brachialis, the elbow's E-p)."""
from __future__ import annotations

import re

from musclenet.protocol.messages import LimbInfo

#: The muscles (biceps #9, brachialis #10) and joint (elbow pitch) of the paper's figures.
FIGURE_MUSCLES = (9, 10)
FIGURE_JOINT = "E_p"
_UNSAFE = re.compile(r"[^A-Za-z0-9_\-]+")


def entity_part(name: str) -> str:
    """``name`` made safe as one entity-path segment (letters, digits, '_' and '-')."""
    return _UNSAFE.sub("_", name).strip("_") or "_"


def muscle_part(limb: LimbInfo | None, index: int) -> str:
    """The sub-entity of muscle ``index``: ``m{number}`` (PlantInfo) or ``m{index + 1}``."""
    if limb is not None and index < len(limb.muscle_numbers):
        return f"m{limb.muscle_numbers[index]}"
    return f"m{index + 1}"


def muscle_label(limb: LimbInfo | None, index: int) -> str:
    """The series name of muscle ``index``, e.g. ``#9 biceps``."""
    if limb is not None and index < limb.n_muscles:
        return f"#{limb.muscle_numbers[index]} {limb.muscle_names[index]}"
    return f"#{index + 1}"


def joint_part(limb: LimbInfo | None, index: int) -> str:
    """The sub-entity of joint ``index``: its (sanitized) name, or ``j{index}``."""
    if limb is not None and index < limb.n_joints:
        return entity_part(limb.joint_names[index])
    return f"j{index}"


def figure_muscles(limb: LimbInfo | None, n: int) -> dict[int, str]:
    """Column index -> sub-entity of the figure muscles #9/#10 in a limb of ``n`` muscles."""
    if limb is not None and any(num in limb.muscle_numbers for num in FIGURE_MUSCLES):
        idx = [limb.muscle_numbers.index(num) for num in FIGURE_MUSCLES if num in limb.muscle_numbers]
    else:  # unknown limb or another numbering (a right arm as #11-#20): same positions
        idx = [num - 1 for num in FIGURE_MUSCLES]
    return {i: muscle_part(limb, i) for i in idx if i < n}


def figure_joints(limb: LimbInfo | None, n: int) -> dict[int, str]:
    """Column index -> sub-entity of the E-p joint (name ending in E_p/E-p; index 3 if unknown)."""
    if limb is not None:
        for i, j in enumerate(limb.joint_names):
            if j.replace("-", "_").lower().endswith(FIGURE_JOINT.lower()) and i < n:
                return {i: joint_part(limb, i)}
        return {}
    return {3: FIGURE_JOINT} if n > 3 else {}
