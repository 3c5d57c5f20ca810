"""Experiment reports: the markdown table (ours next to the paper's) and the PNG figures."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from musclenet.nodes.lab.experiment.claims import verdict
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, PAPER_LIMB, Experiment
from musclenet.nodes.lab.experiment.metrics import elbow_index, muscle_index, smooth
from musclenet.nodes.scenario.trace import load

TABLE_METRICS = {
    "protective": ("max_elbow_pitch", "limit_reached", "reflexes"),
    "postural": ("drift", "max_tension", "reflexes"),
    "feedback": ("peak_elbow_pitch", "t_conv", "reflexes"),
    "lift": ("max_tension", "final_tension", "angle_before", "angle_after", "reflexes"),
    "arcs": ("max_elbow_pitch", "peak_tension", "cocontraction_mean", "cocontraction_peak", "reflexes",
             "golgi", "reciprocal"),
}

#: Metrics that are counts (no paper column): per-muscle event counts.
COUNT_METRICS = ("reflexes", "golgi", "reciprocal")


def _cell(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"#{k}: {n}" for k, n in v.items()) or "none"
    return str(v)


def write_table(results: dict[str, Any], path: Path) -> None:
    lines = ["# Experiments: simulation vs. the paper (Musashi)", ""]
    for name, exp in EXPERIMENTS.items():
        if name not in results:
            continue
        metrics = TABLE_METRICS[name]

        def paired(m: str, exp: Experiment = exp) -> bool:  # a paper column next to ours?
            return bool(exp.paper) and m not in COUNT_METRICS

        lines += [f"## {name}: {exp.title}", "",
                  "| condition | " + " | ".join(f"{m} (ours)" + (" | paper" if paired(m) else "")
                                               for m in metrics) + " |",
                  "|---|" + "|".join("---|---" if paired(m) else "---" for m in metrics) + "|"]
        for cond in exp.conditions:
            ours = results[name].get(cond.name)
            if ours is None:
                continue
            paper = exp.paper.get(cond.name, {})
            cells = []
            for m in metrics:
                cells.append(_cell(ours.get(m)))
                if paired(m):
                    cells.append(_cell(paper.get(m)))
            lines.append(f"| {cond.name} ({cond.label}) | " + " | ".join(cells) + " |")
        lines.append("")
    lines += claim_lines(results.get("claims", {}))
    path.write_text("\n".join(lines))


def claim_lines(claims: dict[str, Any]) -> list[str]:
    """One line per evaluated claim (``exp_claims.evaluate``): verdict, comparison, our values,
    the margin, the paper's words."""
    if not claims:
        return []
    lines = ["## The paper's claims", ""]
    for cid, ev in claims.items():
        values = ", ".join(f"{c}: {_cell(v)}" for c, v in ev["values"].items())
        margin = "" if ev["margin"] is None else f", margin {ev['margin']:.3g}"
        why = f" ({ev['reason']})" if ev["reason"] else ""
        lines.append(f"- **{verdict(ev['holds'])}** `{cid}`: {ev['comparison']} — ours {values}{margin}"
                     f"{why}. Paper: “{ev['wording']}”")
    lines.append("")
    return lines


def write_figures(results: dict[str, Any], out: Path, limb_override: str | None) -> None:
    """One PNG per experiment: E-p, #9/#10 measured vs reference, Δf vs C', tension."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from musclenet.plant.musashi.mujoco_driver import MujocoDriver

    desc = MujocoDriver().describe()
    for name, exp in EXPERIMENTS.items():
        if name not in results:
            continue
        limb = limb_override or PAPER_LIMB[name]
        info = desc.limb(limb)
        conds = [c for c in exp.conditions if c.name in results[name]]
        fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
        for cond in conds:
            run_dir = out / name / cond.name
            if not (run_dir / "trace.npz").is_file():
                continue
            by_limb, _ = load(run_dir)
            arr = by_limb[limb]
            t = arr["t"]
            q = smooth(arr["joint_angle"][:, elbow_index(info)], t)
            axes[0].plot(t, q, label=f"{cond.name}: {cond.label}")
            i9, i10 = muscle_index(info, 9), muscle_index(info, 10)
            if cond is conds[-1]:
                for idx, num in ((i9, 9), (i10, 10)):
                    axes[1].plot(t, arr["length"][:, idx] * 1e3, label=f"#{num} measured ({cond.name})")
                    axes[1].plot(t, arr["applied"][:, idx] * 1e3, "--",
                                 label=f"#{num} reference ({cond.name})")
            df = np.diff(arr["tension"], axis=0)
            axes[2].plot(t[1:], df[:, i9], label=f"#9 Δf ({cond.name})")
            axes[2].plot(t[1:], df[:, i10], label=f"#10 Δf ({cond.name})", alpha=0.7)
            axes[3].plot(t, arr["tension"][:, i9], label=f"#9 ({cond.name})")
            axes[3].plot(t, arr["tension"][:, i10], label=f"#10 ({cond.name})", alpha=0.7)
        axes[2].axhline(15.0, color="k", ls=":", label="C' = 15 N")
        axes[0].set_ylabel("E-p (rad)")
        axes[1].set_ylabel("muscle length (mm)")
        axes[2].set_ylabel("Δf per sample (N)")
        axes[3].set_ylabel("tension (N)")
        axes[3].set_xlabel("sim time (s)")
        for ax in axes:
            ax.legend(fontsize=7, loc="best")
            ax.grid(alpha=0.3)
        fig.suptitle(f"{exp.title} ({limb})")
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=90)
        plt.close(fig)
