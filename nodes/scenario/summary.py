"""A run's one-screen summary, computed from its trace (pure functions, no I/O but ``format``)."""
from __future__ import annotations

from typing import Any

import numpy as np

from musclenet.protocol.messages import PlantInfo


def summarize(by_limb: dict[str, dict[str, np.ndarray]], events: dict, plant: PlantInfo | None,
              t_first_disturbance: float | None, t_stop: float | None = None) -> dict[str, Any]:
    """Reflexes per muscle, peak Δf per muscle, and joint drift per limb.

    Only frames with t < ``t_stop`` count (so the numbers do not depend on how many extra
    frames arrived before the run was stopped). Drift is the joint angle over the last 50 ms
    minus the angle over the 50 ms before the first disturbance (potentiometers are noisy).
    """
    out: dict[str, Any] = {}
    for limb, arr in sorted(by_limb.items()):
        if arr.get("t") is None or arr["t"].size == 0:
            continue
        if t_stop is not None:
            keep = arr["t"] < t_stop - 1e-9
            arr = {k: (v[keep] if k in ("t", "seq", "tension", "joint_angle") else v) for k, v in arr.items()}
            if arr["t"].size == 0:
                continue
        info = plant.limb(limb) if plant is not None else None
        numbers = list(info.muscle_numbers) if info else list(range(1, arr["tension"].shape[1] + 1))
        names = list(info.muscle_names) if info else [f"m{n}" for n in numbers]
        joints = list(info.joint_names) if info else [f"q{i}" for i in range(arr["joint_angle"].shape[1])]
        t, tension, q = arr["t"], arr["tension"], arr["joint_angle"]
        consecutive = np.diff(arr["seq"]) == 1
        df = np.diff(tension, axis=0)[consecutive] if len(t) > 1 else np.zeros((0, len(numbers)))
        counts = {n: 0 for n in numbers}
        for r in events.get("reflexes", []):
            if r["limb"] == limb and r["muscle"] in counts and (t_stop is None or r["t"] < t_stop - 1e-9):
                counts[r["muscle"]] += 1
        t0 = t_first_disturbance if t_first_disturbance is not None else t[0]
        before = (t < t0) & (t >= t0 - 0.05)
        q_before = q[before].mean(axis=0) if before.any() else q[0]
        q_end = q[t >= t[-1] - 0.05].mean(axis=0)
        out[limb] = {
            "sim_time_s": float(t[-1]),
            "frames": int(len(t)),
            "reflexes": {f"#{n} {nm}": counts[n] for n, nm in zip(numbers, names, strict=True)},
            "reflexes_total": int(sum(counts.values())),
            "peak_delta_f_N": {f"#{n}": float(df[:, i].max()) if df.size else 0.0
                               for i, n in enumerate(numbers)},
            "max_tension_N": float(tension.max()),
            "drift_rad": {j: float(q_end[i] - q_before[i]) for i, j in enumerate(joints)},
        }
    return out


def format_summary(summary: dict[str, Any], c_prime: float = 15.0) -> str:
    """A compact text table of ``summarize``'s result."""
    lines = []
    for limb, s in summary.items():
        lines.append(f"{limb}: {s['frames']} frames = {s['sim_time_s']:.2f} s of sim time (the scenario's "
                     "window), "
                     f"{s['reflexes_total']} reflex(es), max tension {s['max_tension_N']:.1f} N")
        fired = {k: v for k, v in s["reflexes"].items() if v}
        lines.append("  reflexes per muscle: " + (", ".join(f"{k}: {v}" for k, v in fired.items())
                                                   or "none"))
        peaks = sorted(s["peak_delta_f_N"].items(), key=lambda kv: -kv[1])[:4]
        lines.append(f"  peak Δf (C' = {c_prime:g} N): " +
                     ", ".join(f"{k} {v:.1f} N" for k, v in peaks))
        lines.append("  joint drift after the first disturbance: " +
                     ", ".join(f"{j} {v:+.4f} rad" for j, v in s["drift_rad"].items()))
    return "\n".join(lines)
