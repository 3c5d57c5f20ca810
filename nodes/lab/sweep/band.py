"""The protected band of impact force, from a protective map with an ``impact_force`` axis.

Over the grid's forces (per value of the other axis, if any): ``F_none``, the weakest impact
that reaches the limit without the reflex; ``F_trig``, the weakest that fires the reflex;
the band, the forces where the joint reaches the limit without the reflex but not with it;
and ``F_max``, the strongest force of the band's first contiguous stretch (above it the
reflex no longer saves the joint). Protection exists only where ``F_trig < F_none`` allows
it. "Reaches", "fires" and "saves" are majority votes over the point's (seed, arm) runs
(share of runs > 0.5), from the map's metric means ``none.limit_reached``,
``reflex.fired`` and ``reflex.limit_reached``. Resolution: the grid's force step.
"""
from __future__ import annotations

from typing import Any

FORCE = "impact_force"


def _first(forces: list[float], flags: list[bool]) -> float | None:
    return next((f for f, ok in zip(forces, flags, strict=True) if ok), None)


def band_row(forces: list[float], metrics: list[dict[str, float] | None]) -> dict[str, Any]:
    """The band over one line of forces (ascending order is not assumed); a point not run
    counts as no evidence either way."""
    pairs = sorted(zip(forces, metrics, strict=True), key=lambda p: p[0])
    fs = [f for f, _ in pairs]

    def share(m: dict[str, float] | None, key: str) -> float | None:
        return None if m is None or key not in m else m[key]

    reach = [(v := share(m, "none.limit_reached")) is not None and v > 0.5 for _, m in pairs]
    fired = [(v := share(m, "reflex.fired")) is not None and v > 0.5 for _, m in pairs]
    saved = [(v := share(m, "reflex.limit_reached")) is not None and v < 0.5 for _, m in pairs]
    protected = [r and s for r, s in zip(reach, saved, strict=True)]
    band = [f for f, p in zip(fs, protected, strict=True) if p]
    f_max = None
    if band:
        start = fs.index(band[0])
        f_max = band[0]
        for f, p in zip(fs[start:], protected[start:], strict=True):
            if not p:
                break
            f_max = f
    return {"F_none": _first(fs, reach), "F_trig": _first(fs, fired), "F_max": f_max,
            "protected": band}


def protective_band(doc: dict[str, Any]) -> list[dict[str, Any]] | None:
    """Per value of the other axis (or once), ``band_row``; None when the map has no
    ``impact_force`` axis or its experiment is not the protective one."""
    keys = [a["key"] for a in doc["axes"]]
    if doc["experiment"] != "protective" or FORCE not in keys:
        return None
    i = keys.index(FORCE)
    other = doc["axes"][1 - i] if len(keys) == 2 else None
    lines: dict[Any, list[tuple[float, dict[str, float] | None]]] = {}
    for row in doc["points"]:
        at = row["point"][other["key"]] if other else None
        lines.setdefault(at, []).append((row["point"][FORCE], row["metrics"]))
    out = []
    for at, line in lines.items():
        entry = band_row([f for f, _ in line], [m for _, m in line])
        out.append({**({other["key"]: at} if other else {}), **entry})
    return out


#: What a protective grid point shows, by majority vote (``outcome``), in the band figure's order.
OUTCOMES = ("not run", "limit not reached", "reached, reflex silent", "reached, reflex fired too late",
            "protected", "reached only with the reflex")


def outcome(metrics: dict[str, float] | None) -> int:
    """The index in ``OUTCOMES`` of one protective point, from the same majority votes as
    ``band_row`` (no run or a missing metric: "not run")."""
    keys = ("none.limit_reached", "reflex.limit_reached")
    if metrics is None or any(k not in metrics for k in keys):
        return 0
    reach, reflex_reach = (metrics[k] > 0.5 for k in keys)
    fired = metrics.get("reflex.fired", 0.0) > 0.5
    if not reach:
        return 5 if reflex_reach else 1
    if not reflex_reach:
        return 4
    return 3 if fired else 2
