"""Unit and sign plausibility of sensor readings, judged against the limb's description.

The mistakes a driver for real hardware most likely makes: lengths in mm instead of m, a load
cell whose sign is inverted (negative tension) or reported in the wrong unit, joint angles in
degrees or outside the declared limits. Used by the ``plausible_values`` checks of
``checks`` (driver and network). Tolerances are in the ``*_slack`` functions.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from musclenet.protocol.messages import LimbInfo


def length_slack(limb: LimbInfo) -> np.ndarray:
    """How far (m) a measured length may lie outside ``[length_min, length_max]`` and still be
    plausible: 10 % of the range + 5 mm (a motor encoder tracks its reference; the reference
    stays within the range)."""
    return 0.1 * (np.asarray(limb.length_max) - np.asarray(limb.length_min)) + 0.005


def tension_slack(limb: LimbInfo) -> float:
    """How far (N) a tension may lie below 0 or above ``max_tension``: load-cell noise and offset,
    max(2 N, 1 % of ``max_tension``)."""
    return max(2.0, 0.01 * limb.max_tension)


def angle_slack(limb: LimbInfo) -> np.ndarray:
    """How far (rad) a joint angle may lie outside its limits: sensor noise and a simulated
    joint's limit penetration, max(0.05 rad, 5 % of the range)."""
    span = np.asarray(limb.joint_upper) - np.asarray(limb.joint_lower)
    return np.maximum(0.05, 0.05 * span)


def _unit_hint(value: float, lo: float, hi: float, units: tuple[tuple[str, float], ...]) -> str:
    """`` (is it in mm?)`` when ``value / factor`` of one of ``units`` falls in ``[lo, hi]``."""
    for name, factor in units:
        if lo <= value / factor <= hi:
            return f" (is it in {name}? {value:g} / {factor:g} = {value / factor:.4g} would fit)"
    return ""


def plausibility_issues(limb: LimbInfo, tension: np.ndarray, length: np.ndarray,
                        joint_angle: np.ndarray, where: str = "") -> list[str]:
    """Unit and sign mistakes in one limb's readings, judged against its description.

    Lengths must be metres near ``[length_min, length_max]`` (``length_slack``), tensions
    within ``[0, max_tension]`` N (``tension_slack``: a wire only pulls), joint angles radians
    within ``[joint_lower, joint_upper]`` (``angle_slack``). One issue per kind of mistake, naming
    the first offending muscle or joint, with a hint when another unit would fit.
    """
    issues: list[str] = []
    at = f"{where}: " if where else ""
    lo, hi = np.asarray(limb.length_min), np.asarray(limb.length_max)
    slack = length_slack(limb)
    out = np.flatnonzero((length < lo - slack) | (length > hi + slack))
    if out.size:
        i = int(out[0])
        hint = _unit_hint(float(length[i]), lo[i] - slack[i], hi[i] + slack[i], (("mm", 1e3), ("cm", 1e2)))
        issues.append(f"{at}length of {limb.muscle_names[i]} = {length[i]:.6g} m, outside the declared "
                      f"[{lo[i]:.4g}, {hi[i]:.4g}] m ± {slack[i]:.4g} m{hint}; lengths are in metres")
    tol = tension_slack(limb)
    neg = np.flatnonzero(tension < -tol)
    if neg.size:
        i = int(neg[0])
        issues.append(f"{at}tension of {limb.muscle_names[i]} = {tension[i]:.4g} N is negative (tolerance "
                      f"{tol:g} N): a wire only pulls; is the load cell's sign inverted or its offset "
                      "not removed?")
    over = np.flatnonzero(tension > limb.max_tension + tol)
    if over.size:
        i = int(over[0])
        hint = _unit_hint(float(tension[i]), -tol, limb.max_tension + tol, (("mN", 1e3), ("cN", 1e2)))
        issues.append(f"{at}tension of {limb.muscle_names[i]} = {tension[i]:.4g} N exceeds the declared "
                      f"max_tension {limb.max_tension:g} N{hint}; tensions are in newtons")
    qlo, qhi = np.asarray(limb.joint_lower), np.asarray(limb.joint_upper)
    qs = angle_slack(limb)
    bad = np.flatnonzero((joint_angle < qlo - qs) | (joint_angle > qhi + qs))
    if bad.size:
        j = int(bad[0])
        degrees = (("degrees", 180 / math.pi),)
        hint = _unit_hint(float(joint_angle[j]), qlo[j] - qs[j], qhi[j] + qs[j], degrees)
        issues.append(f"{at}joint angle of {limb.joint_names[j]} = {joint_angle[j]:.4g} rad, outside the "
                      f"joint limits [{qlo[j]:.4g}, {qhi[j]:.4g}] rad ± {qs[j]:.3g}{hint}; angles are in "
                      "radians, signed as the description's limits")
    return issues


def readings_issues(readings: Iterable[tuple[LimbInfo, object]]) -> tuple[list[str], int, list[str]]:
    """``plausibility_issues`` over many (limb, reading) pairs (``LimbState``s or ``SensorFrame``s).

    Returns (issues, number of readings, limb names seen); each mistake is listed once, with
    how many readings showed it.
    """
    first: dict[str, str] = {}
    counts: dict[str, int] = {}
    n = 0
    limbs: set[str] = set()
    for limb, s in readings:
        n += 1
        limbs.add(limb.name)
        for issue in plausibility_issues(limb, np.asarray(s.tension), np.asarray(s.length),  # type: ignore[attr-defined]
                                         np.asarray(s.joint_angle), limb.name):  # type: ignore[attr-defined]
            what = issue.split(" = ", 1)[0]
            first.setdefault(what, issue)
            counts[what] = counts.get(what, 0) + 1
    return [f"{msg} [{counts[k]} of {n} readings]" for k, msg in first.items()], n, sorted(limbs)
