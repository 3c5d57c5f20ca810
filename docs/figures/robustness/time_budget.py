"""The protective test's time budget, read from a sweep's kept traces (docs/robustness.md).

Per (point, seed, arm) and per impact of a ``musclenet sweep protective`` output folder:
``t_limit`` (ms after the impact starts, the none run's smoothed E-p first >= -0.005 rad: the
forearm's travel to the limit), ``w_peak`` (the none run's largest E-p speed before then,
rad/s), ``t_trig`` and ``df`` (the reflex run's first stretch-reflex event of the impact and its
Δf), ``add10``/``add20`` (the tension the contraction has added to the triggering muscle 10 and
20 ms after the trigger: reflex run minus none run, N; the two runs share the seed, so they are
identical up to the trigger) and ``t_limit_reflex`` (ms after the impact starts at which the
reflex run reaches the limit, "-" if it does not). Times use the sensor frames' sim time. Usage:

    uv run python docs/figures/robustness/time_budget.py runs/maps/band [KEY=VALUE ...]

KEY=VALUE keeps only the points whose grid value matches (e.g. impact_duration=0.005).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from musclenet.nodes.lab.experiment.metrics import LIMIT_TOL, smooth

E_P = 3  # E-p's index among an arm's five joint angles
WINDOW = 0.3  # s after an impact's start searched for the limit and the trigger
ADDED_AT = (0.010, 0.020)  # s after the trigger at which the contraction's added tension is read


def _load(run: Path, arm: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict, list[float]]:
    z = np.load(run / "trace.npz")
    t = z[f"{arm}/t"]
    q = smooth(z[f"{arm}/joint_angle"][:, E_P], t)
    events = json.loads((run / "events.json").read_text())
    scenario = json.loads((run / "scenario.json").read_text())
    impacts = [d["t"] for d in scenario["disturbance"] if d["kind"] == "impact"]
    return t, q, z[f"{arm}/tension"], events, impacts


def budget(none: Path, reflex: Path, arm: str) -> list[dict[str, float | bool | None]]:
    """One row per impact: the none run's travel to the limit, the reflex run's trigger."""
    t0, q0, f0, _, impacts = _load(none, arm)
    t1, q1, f1, ev1, _ = _load(reflex, arm)
    rows = []
    for ti in impacts:
        sel = (t0 >= ti) & (t0 < ti + WINDOW)
        hit = np.flatnonzero(q0[sel] >= -LIMIT_TOL)
        t_limit = float(t0[sel][hit[0]] - ti) if hit.size else None
        upto = sel & (t0 <= ti + (t_limit if t_limit is not None else WINDOW))
        w_peak = float(np.max(np.gradient(q0, t0)[upto])) if upto.any() else None
        trig = [r for r in ev1.get("reflexes", []) if r["limb"] == arm
                and r.get("kind", "stretch") == "stretch" and ti <= r["t"] < ti + WINDOW]
        row: dict[str, float | bool | None] = {"t_limit": t_limit, "w_peak": w_peak, "t_trig": None,
                                               "df": None, "add10": None, "add20": None}
        if trig:
            r = trig[0]
            m = int(r["muscle"]) - 1
            row.update(t_trig=float(r["t"] - ti), df=float(r["delta_f"]))
            for name, dt in zip(("add10", "add20"), ADDED_AT, strict=True):
                k = min(int(np.searchsorted(t1, r["t"] + dt)), len(t1) - 1, len(t0) - 1)
                row[name] = float(f1[k, m] - f0[k, m])
        sel1 = (t1 >= ti) & (t1 < ti + WINDOW)
        hit1 = np.flatnonzero(q1[sel1] >= -LIMIT_TOL)
        row["t_limit_reflex"] = float(t1[sel1][hit1[0]] - ti) if hit1.size else None
        rows.append(row)
    return rows


def main(argv: list[str]) -> None:
    out = Path(argv[0])
    want = dict(a.split("=", 1) for a in argv[1:])
    doc = json.loads((out / "map.json").read_text())
    print("point | seed arm | impact | t_limit ms | w_peak rad/s | t_trig ms | df N | add10 N | add20 N "
          "| t_limit_reflex ms")
    for p in doc["points"]:
        if p["metrics"] is None or any(abs(float(p["point"][k]) - float(v)) > 1e-12 for k, v in want.items()):
            continue  # not run (an interrupted point's folder may hold part of its runs), or filtered out
        label = " ".join(f"{k}={v:g}" for k, v in p["point"].items())
        for none in sorted((out / "points" / f"p{p['index']:04d}").glob("s*/*/protective/none")):
            arm = none.parent.parent.name
            for i, r in enumerate(budget(none, none.parent / "reflex", arm)):
                def ms(x: float | bool | None) -> str:
                    return "-" if x is None else f"{1000 * float(x):.0f}"

                def num(x: float | bool | None) -> str:
                    return "-" if x is None else f"{float(x):.1f}"
                print(f"{label} | {none.parent.parent.parent.name} {arm} | {i + 1} | {ms(r['t_limit'])} | "
                      f"{num(r['w_peak'])} | {ms(r['t_trig'])} | {num(r['df'])} | {num(r['add10'])} | "
                      f"{num(r['add20'])} | {ms(r['t_limit_reflex'])}")


if __name__ == "__main__":
    main(sys.argv[1:])
