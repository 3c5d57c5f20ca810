"""``--grid KEY=LO:HI:N``: the swept axes of a robustness map, and what a grid point changes.

KEY names one of (looked up in this order):

- an experiment parameter (``--set`` keys: the experiment's defaults and the common ones such
  as ``control_hz``, which sets the plant's and the posture node's rate);
- a physical option of the simulated robot (``--plant-set`` keys, ``MujocoConfig`` fields);
- a reflex parameter (a numeric ``ReflexParams`` field), applied to every condition that has
  the reflex on; ``COND.FIELD`` (e.g. ``3.dt_loose``) applies it to condition COND only —
  the experiments' conditions differ by their reflex parameters, so sweeping one condition's
  Δt_loose keeps the comparison the claim makes.

Values: ``LO:HI:N`` (N evenly spaced values, ends included), ``LO:HI:N:log`` (geometric
spacing), or an explicit list ``A,B,C``.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from musclenet.nodes.lab.experiment import overrides
from musclenet.nodes.lab.experiment.defs import COMMON_DEFAULTS, Condition, Experiment, split_scope
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.reflex_params import ReflexParams

#: Most values on one axis (a typo such as 0:1:1000 should not plan a thousand points).
MAX_VALUES = 50
#: A map is drawn over at most two axes.
MAX_AXES = 2

Kind = Literal["experiment", "plant", "reflex"]


def plant_keys() -> dict[str, float]:
    """The numeric physical options and their defaults (``seed`` is the run's, not a physical one)."""
    from musclenet.plant.musashi.config import MujocoConfig

    cfg = MujocoConfig()
    out: dict[str, float] = {}
    for name in MujocoConfig.__dataclass_fields__:
        value = getattr(cfg, name)
        if name == "seed" or isinstance(value, bool):
            continue
        if isinstance(value, int | float):
            out[name] = float(value)
        elif value is None and name.startswith("tendon_"):  # None: the MJCF's value
            out[name] = math.nan
    return out


def reflex_keys() -> dict[str, float]:
    """The numeric ReflexParams fields and their defaults."""
    defaults = ReflexParams(limb="x")
    return {name: float(getattr(defaults, name)) for name in ReflexParams.__dataclass_fields__
            if isinstance(getattr(defaults, name), float)}


@dataclass(frozen=True)
class Axis:
    """One swept key: what it is, its values, and the value the run uses when not swept."""

    key: str  # as given on the command line
    kind: Kind
    name: str  # the parameter's own name (the field, without a condition)
    values: tuple[float, ...]
    default: float | None  # None: no single default (the conditions differ, or the MJCF decides)
    condition: str | None = None  # reflex: only this condition

    def describe(self) -> dict[str, Any]:
        return {"key": self.key, "kind": self.kind, "name": self.name, "condition": self.condition,
                "values": list(self.values), "default": self.default}


def parse_values(key: str, spec: str) -> tuple[float, ...]:
    """``LO:HI:N[:log]`` or ``A,B,C`` -> the values (clear errors for anything else)."""
    def number(text: str) -> float:
        return overrides.number(text, "--grid", key)

    spec = spec.strip()
    if ":" not in spec:
        values = tuple(number(v) for v in spec.split(",") if v.strip())
        if not values:
            raise ValueError(f"--grid {key}: no values")
    else:
        parts = spec.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] != "log"):
            raise ValueError(f"--grid {key}: expected LO:HI:N, LO:HI:N:log or A,B,C, got {spec!r}")
        lo, hi = number(parts[0]), number(parts[1])
        try:
            n = int(parts[2])
        except ValueError:
            raise ValueError(f"--grid {key}: N must be a whole number, got {parts[2]!r}") from None
        if n < 1:
            raise ValueError(f"--grid {key}: N must be at least 1, got {n}")
        if n > 1 and lo == hi:
            raise ValueError(f"--grid {key}: LO and HI are equal ({lo:g}) but N is {n}")
        if len(parts) == 4:
            if lo <= 0 or hi <= 0:
                raise ValueError(f"--grid {key}: a log axis needs LO and HI > 0")
            values = tuple(float(v) for v in np.geomspace(lo, hi, n))
        else:
            values = tuple(float(v) for v in np.linspace(lo, hi, n))
    if len(values) > MAX_VALUES:
        raise ValueError(f"--grid {key}: {len(values)} values, more than {MAX_VALUES}")
    if len(set(values)) != len(values):
        raise ValueError(f"--grid {key}: a value repeats")
    return values


def parse_axis(item: str, exp: Experiment) -> Axis:
    """One ``--grid KEY=VALUES`` for experiment ``exp``."""
    key, sep, spec = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"--grid expects KEY=LO:HI:N, got {item!r}")
    values = parse_values(key, spec)
    params = exp.params({})
    cond_name, dot, field = key.rpartition(".")
    if dot:
        conds = {c.name: c for c in exp.conditions}
        if cond_name not in conds and exp.takes(key):
            raise ValueError(f"--grid {key}: a sweep runs one experiment, so its axes take no "
                             f"experiment scope: --grid {field}=...")
        if cond_name not in conds:
            raise ValueError(f"--grid {key}: {exp.name} has no condition {cond_name!r}; "
                             f"known: {sorted(conds)}")
        cond = conds[cond_name]
        if cond.reflex is None:
            raise ValueError(f"--grid {key}: condition {cond_name!r} has the reflex off")
        if field not in reflex_keys():
            raise ValueError(f"--grid {key}: {field!r} is not a numeric reflex parameter")
        _check_reflex(key, field, values)
        return Axis(key, "reflex", field, values, float(cond.reflex.get(field, reflex_keys()[field])),
                    cond_name)
    if key in params:
        return Axis(key, "experiment", key, values, float(params[key]))
    plant = plant_keys()
    if key in plant:
        default = plant[key]
        return Axis(key, "plant", key, values, None if math.isnan(default) else default)
    if key in reflex_keys():
        _check_reflex(key, key, values)
        reflexed = [c for c in exp.conditions if c.reflex is not None]
        if not reflexed:
            raise ValueError(f"--grid {key}: no condition of {exp.name} has the reflex on")
        used = {float(c.reflex.get(key, reflex_keys()[key])) for c in reflexed}  # type: ignore[union-attr]
        return Axis(key, "reflex", key, values, used.pop() if len(used) == 1 else None)
    raise ValueError(f"--grid {key}: not a parameter of {exp.name} (known: {sorted(params)}), a plant "
                     f"option ({sorted(plant)}) or a reflex parameter ({sorted(reflex_keys())})")


def _check_reflex(key: str, field: str, values: tuple[float, ...]) -> None:
    for v in values:
        try:
            ReflexParams(limb="x", **{field: v})  # type: ignore[arg-type]
        except (ProtocolError, ValueError, TypeError) as exc:
            raise ValueError(f"--grid {key}: {exc}") from None


def parse_grid(items: list[str], exp: Experiment, sets: dict[str, float], plant_set: list[str]) -> list[Axis]:
    """Every ``--grid`` of a sweep; refuses none, more than two, a repeated key, or a key that
    ``--set``/``--plant-set`` also fixes."""
    if not items:
        raise ValueError("--grid: at least one axis is needed, e.g. --grid elastic_k=400:1600:4")
    if len(items) > MAX_AXES:
        raise ValueError(f"--grid: at most {MAX_AXES} axes (a map is drawn over two), got {len(items)}")
    axes = [parse_axis(item, exp) for item in items]
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise ValueError(f"--grid: {keys} names a key twice")
    fixed_plant = {s.partition("=")[0].strip() for s in plant_set}
    fixed = {split_scope(k)[1] for k in sets if exp.takes(k)}  # bare or scoped to exp
    for a in axes:
        if a.kind == "experiment" and a.key in fixed:
            raise ValueError(f"--grid {a.key}: also fixed by --set; drop one")
        if a.kind == "plant" and a.key in fixed_plant:
            raise ValueError(f"--grid {a.key}: also fixed by --plant-set; drop one")
    return axes


def points(axes: list[Axis]) -> list[dict[str, float]]:
    """Every grid point, the first axis varying slowest."""
    return [dict(zip([a.key for a in axes], combo, strict=True))
            for combo in itertools.product(*(a.values for a in axes))]


@dataclass(frozen=True)
class Applied:
    """What one grid point changes: experiment overrides, plant options, reflex fields."""

    overrides: dict[str, float]
    plant_set: list[str]
    reflex: dict[str | None, dict[str, float]]  # condition (None: every reflex condition) -> fields

    def condition(self, cond: Condition) -> Condition:
        """``cond`` with this point's reflex fields (unchanged when its reflex is off)."""
        if cond.reflex is None:
            return cond
        fields = {**self.reflex.get(None, {}), **self.reflex.get(cond.name, {})}
        if not fields:
            return cond
        return replace(cond, reflex={**cond.reflex, **fields})


def apply(axes: list[Axis], point: dict[str, float], sets: dict[str, float], plant_set: list[str]) -> Applied:
    """The run settings of grid ``point`` on top of the sweep's fixed ``--set``/``--plant-set``."""
    overrides = dict(sets)
    plant = list(plant_set)
    reflex: dict[str | None, dict[str, float]] = {}
    for a in axes:
        v = point[a.key]
        if a.kind == "experiment":
            overrides[a.key] = v
        elif a.kind == "plant":
            plant.append(f"{a.key}={v!r}")
        else:
            reflex.setdefault(a.condition, {})[a.name] = v
    return Applied(overrides, plant, reflex)


def known_keys(exp: Experiment) -> list[str]:
    """Every KEY a grid over ``exp`` may name (for help and errors)."""
    return sorted({*exp.defaults, *COMMON_DEFAULTS, *plant_keys(), *reflex_keys()})
