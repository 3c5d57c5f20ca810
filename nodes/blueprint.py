"""The recorder's default Rerun layout: the paper's figure panels per limb, 3D view, event log.

Per limb (one tab each), top to bottom as in the paper's protective/postural figures:
E-p joint angle; #9 and #10 measured length vs reference (final and base); Δf of every
muscle against the threshold C′ with reflex markers; tension f of every muscle. Beside the
tabs: the 3D view of both arms above the log of reflexes, disturbances and node events.
"""
from __future__ import annotations

from dataclasses import dataclass

import rerun.blueprint as rrb

from musclenet.nodes.rerun_log import joint_part, muscle_part
from musclenet.protocol.messages import LimbInfo, PlantInfo

#: The figures' muscles (biceps #9, brachialis #10) and joint (elbow pitch).
FIGURE_MUSCLES = (9, 10)
FIGURE_JOINT = "E_p"
DEFAULT_LIMBS = ("left_arm", "right_arm")


@dataclass(frozen=True)
class LimbPanels:
    """The entity names one limb's panels use (from PlantInfo when known)."""

    limb: str
    elbow: str  # joint sub-entity of E-p
    muscles: tuple[str, ...]  # muscle sub-entities of #9, #10


def limb_panels(name: str, info: LimbInfo | None) -> LimbPanels:
    """Find E-p and muscles #9/#10 of a limb; without PlantInfo guess the usual names."""
    if info is None:
        return LimbPanels(name, FIGURE_JOINT, tuple(f"m{n}" for n in FIGURE_MUSCLES))
    elbow = FIGURE_JOINT
    for i, j in enumerate(info.joint_names):
        if j.replace("-", "_").lower().endswith(FIGURE_JOINT.lower()):
            elbow = joint_part(info, i)
            break
    muscles = tuple(muscle_part(info, info.muscle_numbers.index(n))
                    for n in FIGURE_MUSCLES if n in info.muscle_numbers)
    if not muscles:  # another numbering (e.g. the right arm as #11-#20): same positions
        muscles = tuple(muscle_part(info, n - 1) for n in FIGURE_MUSCLES if n - 1 < info.n_muscles)
    return LimbPanels(name, elbow, muscles)


def panels_for(info: PlantInfo | None) -> list[LimbPanels]:
    """Panels of every limb in ``info`` (or of the default left and right arm)."""
    if info is None:
        return [limb_panels(name, None) for name in DEFAULT_LIMBS]
    return [limb_panels(limb.name, limb) for limb in info.limbs]


def limb_column(robot: str, p: LimbPanels) -> rrb.Vertical:
    """The four figure panels of one limb."""
    base = f"{robot}/{p.limb}"
    lengths = [f"{base}/{stream}/{m}" for m in p.muscles
               for stream in ("sensors/length", "command/ref_length", "base/ref_length")]
    numbers = "/".join(f"#{m.lstrip('m')}" for m in p.muscles)
    return rrb.Vertical(
        rrb.TimeSeriesView(name=f"{p.limb}: E-p angle (rad)", origin=base,
                           contents=[f"{base}/sensors/joint_angle/{p.elbow}"]),
        rrb.TimeSeriesView(name=f"{p.limb}: {numbers} length l vs l_ref (m)", origin=base, contents=lengths),
        rrb.TimeSeriesView(name=f"{p.limb}: Δf vs C′ (N)", origin=base,
                           contents=[f"{base}/sensors/delta_f", f"{base}/params/c_prime",
                                     f"{base}/reflex/marker"]),
        rrb.TimeSeriesView(name=f"{p.limb}: tension f (N)", origin=base,
                           contents=[f"{base}/sensors/tension"]),
        name=p.limb,
    )


def default_blueprint(robot: str, info: PlantInfo | None = None) -> rrb.Blueprint:
    """The whole layout for ``robot``; call again with PlantInfo once it is known."""
    limbs = [limb_column(robot, p) for p in panels_for(info)]
    side = rrb.Vertical(
        rrb.Spatial3DView(name="arms", origin=f"{robot}/arms"),
        rrb.TextLogView(name="events", origin="/", contents=["/**"]),
        row_shares=[3, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Tabs(*limbs), side, column_shares=[3, 2]),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=False,
    )
