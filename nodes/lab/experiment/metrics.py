"""Experiment metrics from a run's trace (pure functions of arrays).

Joint angles come from the simulated potentiometers (noisy, as on Musashi), so every angle
metric first smooths E-p with a centred 10 ms moving mean; the tolerances below are stated
once here and in docs/experiments.md.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from musclenet.protocol.messages import LimbInfo

SMOOTH_S = 0.010  # s, moving-mean window for potentiometer angles
LIMIT_TOL = 0.005  # rad: "reached the 0.0 rad limit" means smoothed E-p >= -0.005 rad
CONV_THRESHOLD = -1.55  # rad, the paper's f^thre for t_conv
WINDOW = 0.3  # s, averaging window for "before" / "after" angles and final tension


def smooth(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Centred moving mean over SMOOTH_S (edges use the samples available)."""
    if len(t) < 2:
        return x.copy()
    n = max(1, int(round(SMOOTH_S / float(np.median(np.diff(t))))))
    kernel = np.ones(n) / n
    num = np.convolve(x, kernel, mode="same")
    den = np.convolve(np.ones_like(x), kernel, mode="same")
    return num / den


def elbow_index(info: LimbInfo) -> int:
    for i, name in enumerate(info.joint_names):
        if name.endswith("E_p"):
            return i
    raise KeyError(f"{info.name} has no E_p joint: {info.joint_names}")


def muscle_index(info: LimbInfo, number: int) -> int:
    return list(info.muscle_numbers).index(number)


def _mean_between(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    sel = (t >= t0) & (t < t1)
    return float(x[sel].mean()) if sel.any() else float("nan")


def reflex_counts(events: dict, limb: str, info: LimbInfo, kind: str = "stretch") -> dict[str, int]:
    """Events of one arc ``kind`` per muscle number (only muscles with any)."""
    counts = {str(n): 0 for n in info.muscle_numbers}
    for r in events.get("reflexes", []):
        if r["limb"] == limb and r.get("kind", "stretch") == kind:
            counts[str(r["muscle"])] = counts.get(str(r["muscle"]), 0) + 1
    return {k: v for k, v in counts.items() if v} or {}


def triggers(arr: dict[str, np.ndarray], events: dict, t_first: float, t_end: float,
             c_prime: float | None) -> dict[str, Any]:
    """The stretch reflex's triggers on the limb against its threshold C′.

    ``delta_f``: Δf (N per sample) of every stretch-reflex event of the limb, as the reflex
    reported it; ``peak_delta_f``: the largest tension rise per sample of any muscle of the limb
    in the measured window [t_first, t_end), from the trace (also in runs without the reflex:
    how close the disturbance came to C′); ``c_prime``: the condition's C′ (None: no reflex).
    """
    limb = arr["limb"]
    t = arr["t"]
    sel = (t >= t_first) & (t < t_end)
    f = arr["tension"][sel]
    peak = float(np.diff(f, axis=0).max()) if len(f) > 1 else float("nan")
    fired = [float(r["delta_f"]) for r in events.get("reflexes", [])
             if r["limb"] == limb and r.get("kind", "stretch") == "stretch"]
    return {"c_prime": c_prime, "delta_f": fired, "peak_delta_f": peak}


def protective(arr: dict[str, np.ndarray], events: dict, info: LimbInfo, t_first: float,
               t_end: float) -> dict[str, Any]:
    t, q = arr["t"], smooth(arr["joint_angle"][:, elbow_index(info)], arr["t"])
    after = (t >= t_first) & (t < t_end)
    max_ep = float(q[after].max())
    return {"max_elbow_pitch": max_ep, "limit_reached": bool(max_ep >= -LIMIT_TOL),
            "reflexes": reflex_counts(events, arr["limb"], info),
            "elbow_before": _mean_between(t, q, t_first - WINDOW, t_first),
            "elbow_after": _mean_between(t, q, t_end - WINDOW, t_end)}


def postural(arr: dict[str, np.ndarray], events: dict, info: LimbInfo, t_first: float,
             t_end: float) -> dict[str, Any]:
    t, q = arr["t"], smooth(arr["joint_angle"][:, elbow_index(info)], arr["t"])
    before = _mean_between(t, q, t_first - WINDOW, t_first)
    after = _mean_between(t, q, t_end - WINDOW, t_end)
    sel = (t >= t_first) & (t < t_end)
    return {"drift": abs(after - before), "elbow_before": before, "elbow_after": after,
            "max_tension": float(arr["tension"][sel].max()),
            "reflexes": reflex_counts(events, arr["limb"], info)}


def feedback(arr: dict[str, np.ndarray], events: dict, info: LimbInfo, t_first: float,
             t_end: float) -> dict[str, Any]:
    t, q = arr["t"], smooth(arr["joint_angle"][:, elbow_index(info)], arr["t"])
    sel = (t >= t_first) & (t < t_end)
    ts, qs = t[sel], q[sel]
    above = np.flatnonzero(qs >= CONV_THRESHOLD)
    if above.size == 0:
        t_conv = 0.0
    elif above[-1] == len(qs) - 1:
        t_conv = float("nan")  # never settled below the threshold within the run
    else:
        t_conv = float(ts[above[-1] + 1] - t_first)
    flexors = sum(arr["tension"][:, muscle_index(info, n)] for n in (9, 10))
    held = (_mean_between(t, flexors, t_end - WINDOW, t_end)
            - _mean_between(t, flexors, t_first - WINDOW, t_first))
    return {"peak_elbow_pitch": float(qs.max()), "t_conv": t_conv,
            "elbow_before": _mean_between(t, q, t_first - WINDOW, t_first),
            # the elbow flexors' (#9 + #10) tension at the end minus before the drop (N): the
            # bag's load they still carry; near 0 when the bag has fallen off the forearm
            "load_held": held,
            "reflexes": reflex_counts(events, arr["limb"], info)}


def lift(arr: dict[str, np.ndarray], events: dict, info: LimbInfo, t_first: float,
         t_end: float, muscle_number: int = 9) -> dict[str, Any]:
    t, q = arr["t"], smooth(arr["joint_angle"][:, elbow_index(info)], arr["t"])
    f = arr["tension"][:, muscle_index(info, muscle_number)]
    sel = (t >= t_first) & (t < t_end)
    return {"muscle": muscle_number, "max_tension": float(f[sel].max()),
            "final_tension": _mean_between(t, f, t_end - WINDOW, t_end),
            "angle_before": _mean_between(t, q, t_first - WINDOW, t_first),
            "angle_after": _mean_between(t, q, t_end - WINDOW, t_end),
            "reflexes": reflex_counts(events, arr["limb"], info)}


def antagonist_pairs(info: LimbInfo) -> list[tuple[int, int]]:
    """Unordered antagonist pairs (muscle indices) of the limb, from ``LimbInfo.antagonists``."""
    return sorted({(min(i, j), max(i, j)) for i, row in enumerate(info.antagonists) for j in row if i != j})


def cocontraction(tension: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Internal (co-contraction) tension per tick: the sum over antagonist pairs of min(f_i, f_j)."""
    if not pairs:
        return np.zeros(len(tension))
    i, j = np.array(pairs).T
    return np.minimum(tension[:, i], tension[:, j]).sum(axis=1)


def arcs(arr: dict[str, np.ndarray], events: dict, info: LimbInfo, t_first: float,
         t_end: float) -> dict[str, Any]:
    """The protective impacts seen by the further arcs: joint safety, muscle load, co-contraction."""
    t, q = arr["t"], smooth(arr["joint_angle"][:, elbow_index(info)], arr["t"])
    sel = (t >= t_first) & (t < t_end)
    f = arr["tension"][sel]
    peak = np.unravel_index(int(np.argmax(f)), f.shape)
    co = cocontraction(f, antagonist_pairs(info))
    before = cocontraction(arr["tension"][(t >= t_first - WINDOW) & (t < t_first)], antagonist_pairs(info))
    max_ep = float(q[sel].max())
    return {"max_elbow_pitch": max_ep, "limit_reached": bool(max_ep >= -LIMIT_TOL),
            "peak_tension": float(f[peak]), "peak_muscle": int(info.muscle_numbers[peak[1]]),
            "cocontraction_mean": float(co.mean()), "cocontraction_peak": float(co.max()),
            "cocontraction_before": float(before.mean()) if len(before) else float("nan"),
            "reflexes": reflex_counts(events, arr["limb"], info),
            "golgi": reflex_counts(events, arr["limb"], info, "golgi"),
            "reciprocal": reflex_counts(events, arr["limb"], info, "reciprocal")}


METRICS = {"protective": protective, "postural": postural, "feedback": feedback, "lift": lift, "arcs": arcs}
