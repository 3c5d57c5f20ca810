"""The recorder's default Rerun layout: the paper's figure panels per limb, 3D view, event log.

Per limb (one tab each), top to bottom as in the paper's protective/postural figures:
E-p joint angle; #9 and #10 measured length vs reference (final and base); Δf of every
muscle against the threshold C′ with reflex markers; tension f of every muscle. Beside the
tabs: the 3D view of both arms above the log of reflexes, disturbances and node events.
"""
from __future__ import annotations

from dataclasses import dataclass

import rerun.blueprint as rrb

from musclenet.nodes.record.rerun_log import figure_joints, figure_muscles
from musclenet.protocol.messages import LimbInfo, PlantInfo

DEFAULT_LIMBS = ("left_arm", "right_arm")


@dataclass(frozen=True)
class LimbPanels:
    """The entity names one limb's panels use (from PlantInfo when known)."""

    limb: str
    elbow: str  # joint sub-entity of E-p
    muscles: tuple[str, ...]  # muscle sub-entities of #9, #10


def limb_panels(name: str, info: LimbInfo | None) -> LimbPanels:
    """The sub-entities the logger extracts for E-p and muscles #9/#10 (rerun_log.figure_*)."""
    n_muscles = info.n_muscles if info is not None else 10
    n_joints = info.n_joints if info is not None else 5
    joints = list(figure_joints(info, n_joints).values())
    return LimbPanels(name, joints[0] if joints else "", tuple(figure_muscles(info, n_muscles).values()))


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
                           contents=[f"{base}/sensors/joint_angle/{p.elbow}" if p.elbow
                                     else f"{base}/sensors/joint_angle"]),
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
