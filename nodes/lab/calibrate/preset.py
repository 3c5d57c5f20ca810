"""The calibration preset: targets (the paper's no-reflex numbers) and the searched options.

A preset is a TOML file (``deploy/calibration.toml``) with a ``[fit]`` table, ``[[target]]``
entries (``metric = "EXP.COND.METRIC"``, ``kind``, ``value``, ``scale``, ``weight``,
``source``) and ``[[param]]`` entries (``name``, ``where`` = plant | experiment, ``low``,
``high``, ``log``, ``default``, ``fit``, ``reason``). ``load_preset`` refuses a target on a
condition that runs the reflex: a calibration sees only the controls.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, parameter_keys
from musclenet.plant.musashi.config import MujocoConfig

KINDS = ("value", "at_least", "at_most")
WHERE = ("plant", "experiment")
#: Plant options a preset may search: the scalar MujocoConfig fields.
PLANT_FIELDS = frozenset(n for n, f in MujocoConfig.__dataclass_fields__.items()
                         if n not in ("initial_posture", "xml_path", "seed"))


@dataclass(frozen=True)
class CalTarget:
    """One paper number to match on a no-reflex condition."""

    exp: str
    cond: str
    metric: str
    kind: str  # "value": match; "at_least" / "at_most": a one-sided bound
    value: float
    scale: float  # the residual's unit (same unit as the metric)
    weight: float = 1.0
    source: str = ""

    @property
    def key(self) -> str:
        return f"{self.exp}.{self.cond}.{self.metric}"


@dataclass(frozen=True)
class CalParam:
    """One physical option or scenario parameter with its plausible range."""

    name: str
    where: str  # "plant" (--plant-set) or "experiment" (--set)
    low: float
    high: float
    log: bool
    default: float
    fit: bool
    reason: str = ""


@dataclass(frozen=True)
class Preset:
    targets: tuple[CalTarget, ...]
    params: tuple[CalParam, ...]
    seed: int = 0
    startup: int = 8
    cap: float = 10.0

    @property
    def searched(self) -> tuple[CalParam, ...]:
        return tuple(p for p in self.params if p.fit)

    @property
    def experiments(self) -> list[str]:
        """The experiments the targets need, each run once per trial (its no-reflex condition)."""
        return list(dict.fromkeys(t.exp for t in self.targets))

    def condition(self, exp: str) -> str:
        """The no-reflex condition of ``exp`` the targets name."""
        return next(t.cond for t in self.targets if t.exp == exp)

    def signature(self) -> dict[str, Any]:
        """What must match for a stored study to be resumed."""
        return {"targets": [[t.key, t.kind, t.value, t.scale, t.weight] for t in self.targets],
                "space": {p.name: [p.where, p.low, p.high, p.log] for p in self.searched},
                "held": {p.name: p.default for p in self.params if not p.fit},
                "seed": self.seed, "startup": self.startup, "cap": self.cap}


def _num(entry: dict[str, Any], key: str, where: str) -> float:
    value = entry.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: {key!r} must be a number, got {value!r}")
    return float(value)


def _target(entry: dict[str, Any], i: int) -> CalTarget:
    where = f"target {i + 1}"
    parts = str(entry.get("metric", "")).split(".")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"{where}: metric must be EXP.COND.METRIC, got {entry.get('metric')!r}")
    exp, cond, metric = parts
    if exp not in EXPERIMENTS:
        raise ValueError(f"{where}: unknown experiment {exp!r}; known: {sorted(EXPERIMENTS)}")
    conds = {c.name: c for c in EXPERIMENTS[exp].conditions}
    if cond not in conds:
        raise ValueError(f"{where}: {exp} has no condition {cond!r}; it has {sorted(conds)}")
    if conds[cond].reflex is not None:
        raise ValueError(f"{where}: {exp}.{cond} runs the reflex; a calibration targets only the "
                         f"no-reflex conditions (the reflex conditions are its predictions)")
    kind = entry.get("kind", "value")
    if kind not in KINDS:
        raise ValueError(f"{where}: kind must be one of {KINDS}, got {kind!r}")
    scale, weight = _num(entry, "scale", where), _num({"w": entry.get("weight", 1.0)}, "w", where)
    if scale <= 0 or weight < 0:
        raise ValueError(f"{where}: need scale > 0 and weight >= 0")
    return CalTarget(exp, cond, metric, kind, _num(entry, "value", where), scale, weight,
                     str(entry.get("source", "")))


def _param(entry: dict[str, Any], i: int) -> CalParam:
    name = str(entry.get("name", ""))
    where = f"param {i + 1} ({name or '?'})"
    kind = entry.get("where")
    if kind not in WHERE:
        raise ValueError(f"{where}: where must be one of {WHERE}, got {kind!r}")
    if kind == "plant" and name not in PLANT_FIELDS:
        raise ValueError(f"{where}: not a plant option; known: {sorted(PLANT_FIELDS)}")
    if kind == "experiment" and not any(e.takes(name) for e in EXPERIMENTS.values()):
        raise ValueError(f"{where}: not an experiment parameter (KEY, or EXPERIMENT.KEY for one "
                         f"experiment); known keys: {parameter_keys()}")
    low, high, default = _num(entry, "low", where), _num(entry, "high", where), _num(entry, "default", where)
    log = bool(entry.get("log", False))
    if not low < high:
        raise ValueError(f"{where}: low {low:g} must be < high {high:g}")
    if log and low <= 0:
        raise ValueError(f"{where}: a log range needs low > 0")
    fit = bool(entry.get("fit", True))
    # a held option is passed at its default, so it must be physical; a searched one's default
    # is today's value, which may lie outside the physical range (an option that is off today)
    if not fit and not low <= default <= high:
        raise ValueError(f"{where}: held default {default:g} lies outside [{low:g}, {high:g}]")
    return CalParam(name, kind, low, high, log, default, fit,
                    str(entry.get("reason", "")))


def parse_preset(doc: dict[str, Any]) -> Preset:
    """A Preset from the TOML document (ValueError names what is wrong)."""
    targets = tuple(_target(e, i) for i, e in enumerate(doc.get("target", [])))
    params = tuple(_param(e, i) for i, e in enumerate(doc.get("param", [])))
    if not targets:
        raise ValueError("a preset needs at least one [[target]]")
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise ValueError(f"a [[param]] is listed twice: {sorted(n for n in names if names.count(n) > 1)}")
    if not any(p.fit for p in params):
        raise ValueError("nothing to fit: every [[param]] has fit = false")
    keys = [t.key for t in targets]
    if len(set(keys)) != len(keys):
        raise ValueError("a [[target]] metric is listed twice")
    for exp in {t.exp for t in targets}:
        if len({t.cond for t in targets if t.exp == exp}) > 1:
            raise ValueError(f"the targets of {exp} name more than one condition")
    run = {t.exp for t in targets}
    unused = [p.name for p in params
              if p.where == "experiment" and not any(EXPERIMENTS[e].takes(p.name) for e in run)]
    if unused:
        raise ValueError(f"[[param]] {unused}: no experiment the targets run takes it ({sorted(run)})")
    fit = doc.get("fit", {})
    seed, startup, cap = fit.get("seed", 0), fit.get("startup", 8), float(fit.get("cap", 10.0))
    if not isinstance(seed, int) or not isinstance(startup, int) or startup < 0 or cap <= 0:
        raise ValueError("[fit]: seed and startup must be integers (startup >= 0), cap > 0")
    return Preset(targets, params, seed, startup, cap)


def load_preset(path: Path) -> Preset:
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    try:
        return parse_preset(doc)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def default_preset_path() -> Path:
    """``deploy/calibration.toml`` next to the other deploy files."""
    from musclenet.nodes.launch.demo import default_deploy_dir

    return default_deploy_dir() / "calibration.toml"
