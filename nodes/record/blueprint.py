"""The recorder's default Rerun layout: the paper's figure panels per limb, 3D view, event log.

Per limb (one tab each), top to bottom as in the paper's protective/postural figures:
E-p joint angle; #9 and #10 measured length and final reference minus the base reference, in
mm; Δf of #9, #10 (and the largest of the other muscles) against the threshold C′ with reflex
markers; tension f of the same. Beside the tabs: the 3D view of both arms above the log of
reflexes, disturbances and node events. The blueprint and selection panels start collapsed
and the time panel small, so the plots get the screen.
"""
from __future__ import annotations

from dataclasses import dataclass

import rerun.blueprint as rrb

from musclenet.nodes.record.arm_view import TENSION_COLORMAP_TEXT
from musclenet.nodes.record.entity_names import figure_joints, figure_muscles
from musclenet.nodes.record.figure_series import FIGURE
from musclenet.protocol.messages import LimbInfo, PlantInfo

DEFAULT_LIMBS = ("left_arm", "right_arm")
#: The 3D view's eye (m, world frame): in front of the robot (+x), to its right, a little above
#: the shoulders, looking at the chest between the elbows; both arms and the head fill the view.
EYE_POSITION = (0.85, -0.75, 1.45)
EYE_TARGET = (0.12, 0.0, 1.15)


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
    """The four figure panels of one limb (series: ``figure_series.py``)."""
    base = f"{robot}/{p.limb}"
    fig = f"{base}/{FIGURE}"
    numbers = "/".join(f"#{m.lstrip('m')}" for m in p.muscles)
    legend = rrb.PlotLegend(corner=rrb.components.Corner2D.LeftBottom)
    return rrb.Vertical(
        rrb.TimeSeriesView(name=f"{p.limb}: elbow E-p angle θ (rad)", origin=base, plot_legend=legend,
                           contents=[f"{base}/sensors/joint_angle/{p.elbow}" if p.elbow
                                     else f"{base}/sensors/joint_angle"]),
        rrb.TimeSeriesView(name=f"{p.limb}: {numbers} length l and reference l_ref, minus the base "
                                "l_base (mm)", origin=base, plot_legend=legend,
                           contents=[f"{fig}/length_mm", f"{fig}/ref_mm"]),
        rrb.TimeSeriesView(name=f"{p.limb}: tension change per tick Δf vs the threshold C′ (N)",
                           origin=base, plot_legend=legend,
                           contents=[f"{fig}/delta_f", f"{base}/params/c_prime", f"{base}/reflex/marker"]),
        rrb.TimeSeriesView(name=f"{p.limb}: tension f (N)", origin=base, plot_legend=legend,
                           contents=[f"{fig}/tension"]),
        name=p.limb,
    )


def arms_view(robot: str, info: PlantInfo | None) -> rrb.Spatial3DView:
    """The 3D view, framed on both arms from the front-left, its tendon colour scale in its name."""
    f_max = max((lb.max_tension for lb in info.limbs), default=0.0) if info is not None else 0.0
    scale = f"{TENSION_COLORMAP_TEXT} = {f_max:g} N" if f_max else TENSION_COLORMAP_TEXT
    return rrb.Spatial3DView(
        name=f"arms — tendon colour = tension: {scale}", origin=f"{robot}/arms",
        eye_controls=rrb.EyeControls3D(position=EYE_POSITION, look_target=EYE_TARGET, eye_up=(0, 0, 1)))


def default_blueprint(robot: str, info: PlantInfo | None = None) -> rrb.Blueprint:
    """The whole layout for ``robot``; call again with PlantInfo once it is known."""
    limbs = [limb_column(robot, p) for p in panels_for(info)]
    side = rrb.Vertical(
        arms_view(robot, info),
        rrb.TextLogView(name="events (WARN/ERROR: something went wrong)", origin="/", contents=["/**"]),
        row_shares=[3, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Tabs(*limbs), side, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="sim_time", state="collapsed", play_state="following"),
    )
