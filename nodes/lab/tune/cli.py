"""``musclenet tune``: search reflex parameters for an experiment metric (Optuna TPE).

Every trial runs the real process network in lockstep (``experiment.run_condition``: plant,
both limbs, posture, recorder, scenario) once per experiment the objective and constraints
name, with the trial's ``ReflexParams`` fields as limb flags. So a trial is deterministic:
the same parameters give the same metrics, bit for bit.

Example::

    musclenet tune --objective postural.drift --constraint "postural.max_tension<=120" \\
        --trials 30 --set impacts=3 --out runs/tune/drift

Writes into ``--out``: ``study.journal`` (Optuna JournalStorage: rerunning the same command
resumes, finishing the remaining trials), ``trials.json``, ``best.toml`` (a ``[reflex]``
table: ``musclenet limb --limb left_arm --params best.toml``), ``report.md``, ``sweep.png``
(the objective over each parameter) and ``tradeoffs.png`` (each parameter against the runs'
tension/drift/convergence metrics: the paper's Δl-vs-tension and Δt_loose-vs-response
trade-offs), and ``runs/<exp>/trial_NNNN/`` (trace, events, logs; recordings deleted unless
``--keep-recordings``).

Reproducible for a seed: the sampler is re-seeded before every trial with (seed, number of
trials counted so far), and TPE's only other input is the stored history, so an interrupted
and resumed study asks for exactly what an uninterrupted one would. A trial interrupted
mid-run is marked failed on resume and not counted; it is run again.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.experiment.defs import (
    COMMON_DEFAULTS,
    EXPERIMENTS,
    PAPER_LIMB,
    Condition,
    Experiment,
)
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import ReflexParams

STUDY_NAME = "musclenet-tune"
JOURNAL = "study.journal"

#: Default search ranges (low, high, log scale) of the stretch reflex: around the paper's
#: C'=15 N, Δl=10 mm, Δt_loose=0.5-5 s.
STRETCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "c_prime": (8.0, 30.0, False),
    "dl_stretch": (0.002, 0.030, False),
    "dt_loose": (0.1, 5.0, True),
}
#: Ranges added by ``--arcs`` (the switch is set on as a fixed value).
ARC_SPACES: dict[str, dict[str, tuple[float, float, bool]]] = {
    "golgi": {"golgi_threshold": (80.0, 300.0, False), "golgi_gain": (0.0, 5e-4, False),
              "golgi_recovery": (0.05, 1.0, True)},
    "reciprocal": {"recip_relax": (0.0, 0.010, False), "recip_time": (0.1, 1.0, True)},
    "delays": {"stretch_delay": (0.0, 0.05, False), "golgi_delay": (0.0, 0.05, False),
               "recip_delay": (0.0, 0.05, False)},
}
_SWITCH = {"golgi": "golgi", "reciprocal": "reciprocal"}


@dataclass(frozen=True)
class Target:
    """``experiment.metric``, e.g. ``postural.drift``."""

    exp: str
    metric: str

    @classmethod
    def parse(cls, text: str) -> Target:
        exp, dot, metric = text.strip().partition(".")
        if not dot or not metric:
            raise ValueError(f"expected experiment.metric (e.g. postural.drift), got {text!r}")
        if exp not in EXPERIMENTS:
            raise ValueError(f"unknown experiment {exp!r} in {text!r}; known: {sorted(EXPERIMENTS)}")
        return cls(exp, metric)

    def __str__(self) -> str:
        return f"{self.exp}.{self.metric}"


@dataclass(frozen=True)
class Constraint:
    """``experiment.metric <= bound`` (or ``>=``); ``violation`` <= 0 means satisfied."""

    target: Target
    op: str
    bound: float

    @classmethod
    def parse(cls, text: str) -> Constraint:
        m = re.fullmatch(r"\s*([^<>=\s]+)\s*(<=|>=)\s*(\S+)\s*", text)
        if m is None:
            raise ValueError(f"expected experiment.metric<=value or >=value, got {text!r}")
        try:
            bound = float(m.group(3))
        except ValueError:
            raise ValueError(f"constraint {text!r}: {m.group(3)!r} is not a number") from None
        return cls(Target.parse(m.group(1)), m.group(2), bound)

    def violation(self, value: float) -> float:
        if not math.isfinite(value):
            return math.inf
        return value - self.bound if self.op == "<=" else self.bound - value

    def __str__(self) -> str:
        return f"{self.target}{self.op}{self.bound:g}"


@dataclass(frozen=True)
class Param:
    """One searched ReflexParams field."""

    name: str
    low: float
    high: float
    log: bool = False


@dataclass
class TuneConfig:
    objective: Target
    direction: str = "minimize"
    constraints: list[Constraint] = field(default_factory=list)
    space: dict[str, Param] = field(default_factory=dict)
    fixed: dict[str, float | bool] = field(default_factory=dict)
    trials: int = 20
    seed: int = 0
    startup: int = 8  # random trials before TPE models the history
    out: Path = Path("runs/tune")
    overrides: dict[str, float] = field(default_factory=dict)  # experiment --set
    limb: str | None = None
    keep_recordings: bool = False
    retries: int = 1  # a run whose launch failed (e.g. a process slow to stop) is run again

    @property
    def experiments(self) -> list[str]:
        names = [self.objective.exp] + [c.target.exp for c in self.constraints]
        return list(dict.fromkeys(names))

    def signature(self) -> dict[str, Any]:
        """What must match for a study to be resumed (not the trial count)."""
        return {"objective": str(self.objective), "direction": self.direction,
                "constraints": [str(c) for c in self.constraints],
                "space": {p.name: [p.low, p.high, p.log] for p in self.space.values()},
                "fixed": self.fixed, "seed": self.seed, "startup": self.startup,
                "overrides": self.overrides, "limb": self.limb}


#: (experiment, condition, experiment parameters) -> metrics; experiment.run_condition by default.
Runner = Callable[[Experiment, Condition, dict[str, float]], dict[str, Any]]


def parse_space(items: list[str], arcs: list[str]) -> dict[str, Param]:
    """The search space: the stretch defaults, ``--arcs`` additions, then ``--space`` entries.

    ``--space name=low:high[:log]`` sets or adds a range; ``--space name=off`` removes one.
    """
    ranges: dict[str, tuple[float, float, bool]] = dict(STRETCH_SPACE)
    for arc in arcs:
        if arc not in ARC_SPACES:
            raise ValueError(f"--arcs: unknown arc {arc!r}; known: {sorted(ARC_SPACES)}")
        ranges.update(ARC_SPACES[arc])
    for item in items:
        name, sep, spec = item.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"--space expects name=low:high[:log] or name=off, got {item!r}")
        if spec.strip() == "off":
            ranges.pop(name, None)
            continue
        parts = spec.split(":")
        if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
            raise ValueError(f"--space {name}: expected low:high or low:high:log, got {spec!r}")
        try:
            low, high = float(parts[0]), float(parts[1])
        except ValueError:
            raise ValueError(f"--space {name}: {spec!r} has a non-number") from None
        ranges[name] = (low, high, len(parts) == 3)
    space = {name: Param(name, lo, hi, log) for name, (lo, hi, log) in ranges.items()}
    for p in space.values():
        check_range(p)
    return space


def check_range(p: Param) -> None:
    """Refuse a range that ReflexParams would refuse at either end, or an empty one."""
    if p.name not in {f.name for f in ReflexParams.__dataclass_fields__.values()} or p.name in (
            "limb", "trigger", "inhibition", "apply_seq", "enabled", "retrigger", "golgi", "reciprocal",
            "golgi_inhibits_stretch"):
        raise ValueError(f"--space: {p.name!r} is not a numeric reflex parameter")
    if not p.low < p.high:
        raise ValueError(f"--space {p.name}: low {p.low:g} must be < high {p.high:g}")
    if p.log and p.low <= 0:
        raise ValueError(f"--space {p.name}: a log range needs low > 0, got {p.low:g}")
    for value in (p.low, p.high):
        try:
            ReflexParams(limb="x", **{p.name: value})
        except ProtocolError as exc:
            raise ValueError(f"--space {p.name}: {exc}") from None


def flatten(metrics: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Numeric metrics as ``exp.metric`` -> float; per-muscle counts become ``*_total``."""
    out: dict[str, float] = {}
    for exp, values in metrics.items():
        for key, value in values.items():
            if isinstance(value, bool | int | float):
                out[f"{exp}.{key}"] = float(value)
            elif isinstance(value, dict):
                counts = [v for v in value.values() if isinstance(v, int | float)]
                out[f"{exp}.{key}_total"] = float(sum(counts))
    return out


def default_runner(cfg: TuneConfig, plant_set: list[str], launch: Path | None) -> Runner:
    """A runner over the real network (``experiment.run_condition``), runs in ``out/runs``."""
    from musclenet.nodes.lab.experiment.cli import run_condition
    from musclenet.nodes.launch.config import LaunchConfig
    from musclenet.nodes.launch.demo import default_deploy_dir

    base = LaunchConfig.from_file(launch or default_deploy_dir() / "local.toml")

    def run(exp: Experiment, cond: Condition, params: dict[str, float]) -> dict[str, Any]:
        limb = cfg.limb or PAPER_LIMB[exp.name]
        metrics = run_condition(exp, cond, params, limb, cfg.out / "runs", cfg.seed, base, plant_set)
        if not cfg.keep_recordings:
            (cfg.out / "runs" / exp.name / cond.name / "recording.rrd").unlink(missing_ok=True)
        return metrics

    return run


def experiment_params(cfg: TuneConfig, exp: Experiment) -> dict[str, float]:
    known = {k: v for k, v in cfg.overrides.items() if k in exp.defaults or k in COMMON_DEFAULTS}
    return exp.params(known)


class Tuner:
    """One study: ask the sampler, run the trial's experiments, tell the result, report."""

    def __init__(self, cfg: TuneConfig, runner: Runner, log: Callable[[str], None] = print) -> None:
        import optuna

        self.optuna = optuna
        self.cfg = cfg
        self.runner = runner
        self.log = log
        cfg.out.mkdir(parents=True, exist_ok=True)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        storage = JournalStorage(JournalFileBackend(str(cfg.out / JOURNAL)))
        self.study = optuna.create_study(study_name=STUDY_NAME, storage=storage, direction=cfg.direction,
                                         load_if_exists=True, sampler=self._sampler(0))
        stored = self.study.user_attrs.get("config")
        if stored is None:
            self.study.set_user_attr("config", json.loads(json.dumps(cfg.signature())))
        elif stored != json.loads(json.dumps(cfg.signature())):
            raise ValueError(f"{cfg.out / JOURNAL} holds a different study ({stored}); "
                             f"use another --out or the same options")

    def _sampler(self, counted: int) -> Any:
        """TPE seeded by (seed, trials counted so far); constraints come from the trials."""
        return self.optuna.samplers.TPESampler(seed=self.cfg.seed * 100_003 + counted,
                                               n_startup_trials=self.cfg.startup, multivariate=True)

    def counted(self) -> list[Any]:
        """Finished trials that count: complete, or failed by their own run (not interrupted)."""
        TS = self.optuna.trial.TrialState
        return [t for t in self.study.get_trials(deepcopy=False)
                if t.state == TS.COMPLETE or (t.state == TS.FAIL and "error" in t.user_attrs)]

    def run(self) -> int:
        TS = self.optuna.trial.TrialState
        for t in self.study.get_trials(deepcopy=False, states=(TS.RUNNING,)):
            self.study.tell(t.number, state=TS.FAIL)  # interrupted: run again, not counted
        done = len(self.counted())
        if done:
            self.log(f"resuming {self.cfg.out / JOURNAL}: {done} of {self.cfg.trials} trials done")
        started = time.monotonic()
        first = done
        while done < self.cfg.trials:
            self.study.sampler = self._sampler(done)
            self._one(done)
            done += 1
            elapsed = time.monotonic() - started
            eta = elapsed / (done - first) * (self.cfg.trials - done)
            self.log(f"{progress(done, self.cfg.trials)} {self._best_text()}  "
                     f"({elapsed:.0f} s, ~{eta:.0f} s left)")
            self.write_outputs(plots=False)  # a partial study is readable at any time
        self.write_outputs()
        best = self.best()
        if best is None:
            self.log("no trial succeeded; see trials.json")
            return 1
        self.log(f"best: trial {best.number}, {self.cfg.objective} = {best.value:.6g}; "
                 f"{self.cfg.out / 'best.toml'}, {self.cfg.out / 'report.md'}")
        return 0

    def _distributions(self) -> dict[str, Any]:
        FD = self.optuna.distributions.FloatDistribution
        return {p.name: FD(p.low, p.high, log=p.log) for p in self.cfg.space.values()}

    def _one(self, index: int) -> None:
        cfg = self.cfg
        trial = self.study.ask(self._distributions())
        values: dict[str, float | bool] = {**cfg.fixed, **trial.params}
        name = f"trial_{trial.number:04d}"
        self.log(f"{progress(index, cfg.trials)} {name}: " + ", ".join(
            f"{k}={v:.4g}" for k, v in trial.params.items()) + " ...")
        metrics: dict[str, dict[str, Any]] = {}
        try:
            ReflexParams(limb="x", **values)  # type: ignore[arg-type]
            for exp_name in cfg.experiments:
                exp = EXPERIMENTS[exp_name]
                cond = Condition(name, f"tune {name}", dict(values))
                metrics[exp_name] = self._attempt(exp, cond, name)
        except (RuntimeError, ProtocolError, ValueError, KeyError, FileNotFoundError) as exc:
            trial.set_user_attr("error", str(exc))
            self.study.tell(trial, state=self.optuna.trial.TrialState.FAIL)
            self.log(f"  {name} failed: {exc}")
            return
        flat = flatten(metrics)
        trial.set_user_attr("metrics", flat)
        value = flat.get(str(cfg.objective), math.nan)
        violations = [c.violation(flat.get(str(c.target), math.nan)) for c in cfg.constraints]
        trial.set_user_attr("constraints", violations)
        for c, v in zip(cfg.constraints, violations, strict=True):
            trial.set_constraint(str(c), v)  # TPE samples toward feasible trials
        if str(cfg.objective) not in flat:
            trial.set_user_attr("error", f"no metric {cfg.objective}; the run gave {sorted(flat)}")
            self.study.tell(trial, state=self.optuna.trial.TrialState.FAIL)
        elif not math.isfinite(value):
            trial.set_user_attr("error", f"{cfg.objective} is {value}")
            self.study.tell(trial, state=self.optuna.trial.TrialState.FAIL)
        else:
            self.study.tell(trial, value)

    def _attempt(self, exp: Experiment, cond: Condition, name: str) -> dict[str, Any]:
        """Run one experiment for a trial, again (up to ``retries`` times) if its launch fails."""
        for attempt in range(self.cfg.retries + 1):
            try:
                return self.runner(exp, cond, experiment_params(self.cfg, exp))
            except RuntimeError as exc:
                if attempt == self.cfg.retries:
                    raise
                self.log(f"  {name}/{exp.name}: {exc}; running it again")
        raise AssertionError("unreachable")  # pragma: no cover

    # -- results ------------------------------------------------------------------------------
    def feasible(self, trial: Any) -> bool:
        return all(v <= 0 for v in trial.user_attrs.get("constraints", []))

    def best(self) -> Any | None:
        """The best feasible complete trial (or, if none is feasible, the least violating)."""
        TS = self.optuna.trial.TrialState
        done = [t for t in self.study.get_trials(deepcopy=False) if t.state == TS.COMPLETE]
        if not done:
            return None
        sign = 1.0 if self.cfg.direction == "minimize" else -1.0
        feasible = [t for t in done if self.feasible(t)]
        if feasible:
            return min(feasible, key=lambda t: (sign * t.value, t.number))
        return min(done, key=lambda t: (sum(max(0.0, v) for v in t.user_attrs["constraints"]), t.number))

    def _best_text(self) -> str:
        best = self.best()
        if best is None:
            return "best: none yet"
        tag = "" if self.feasible(best) else " (infeasible)"
        return f"best {self.cfg.objective}={best.value:.5g} (trial {best.number}){tag}"

    def rows(self) -> list[dict[str, Any]]:
        return [{"number": t.number, "state": t.state.name, "params": t.params, "value": t.value,
                 "feasible": self.feasible(t) if t.state.name == "COMPLETE" else None,
                 "constraints": t.user_attrs.get("constraints", []),
                 "metrics": t.user_attrs.get("metrics", {}),
                 "error": t.user_attrs.get("error")}
                for t in self.study.get_trials(deepcopy=False) if t.state.name != "RUNNING"]

    def write_outputs(self, plots: bool = True) -> None:
        """trials.json, best.toml, report.md, and (``plots``) sweep.png and tradeoffs.png."""
        from musclenet.nodes.lab.tune.report import write_best_toml, write_plots, write_report

        rows = self.rows()
        out = self.cfg.out
        (out / "trials.json").write_text(json.dumps({"config": self.cfg.signature(), "trials": rows},
                                                    indent=1, default=str))
        best = self.best()
        if best is not None:
            write_best_toml(out / "best.toml", self.cfg, best, {**self.cfg.fixed, **best.params},
                            self.feasible(best), len(self.counted()))
        if plots:
            write_plots(out, self.cfg, rows, None if best is None else best.number)
        write_report(out / "report.md", self.cfg, rows, None if best is None else best.number)


def progress(done: int, total: int, width: int = 20) -> str:
    """A plain-text progress bar, e.g. ``[######..............] 3/10``."""
    filled = int(round(width * done / total)) if total else width
    return f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total}"


# -- command line -------------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--objective", required=True,
                        help="experiment.metric to optimise, e.g. postural.drift or feedback.t_conv")
    parser.add_argument("--maximize", action="store_true", help="maximise the objective (default: minimise)")
    parser.add_argument("--constraint", action="append", default=[], metavar="EXP.METRIC<=VALUE",
                        help='e.g. "postural.max_tension<=120" (repeatable; also >=)')
    parser.add_argument("--trials", type=int, default=20, help="total trials of the study (default 20)")
    parser.add_argument("--startup", type=int, default=8,
                        help="random trials before TPE (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="sampler and plant seed (default 0)")
    parser.add_argument("--out", type=Path, default=Path("runs/tune"),
                        help="study directory; rerunning with the same options resumes it")
    parser.add_argument("--arcs", default="",
                        help="also search these arcs' parameters (and switch them on): "
                             "golgi,reciprocal,delays")
    parser.add_argument("--space", action="append", default=[], metavar="NAME=LOW:HIGH[:log]|NAME=off",
                        help="set, add or remove a searched range, e.g. dt_loose=0.2:3:log, c_prime=off")
    parser.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                        help="a ReflexParams field held fixed, e.g. c_prime=15 or golgi=true")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="experiment parameter override (as musclenet experiment --set), e.g. impacts=2")
    parser.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                        help="physical option of the simulated robot (plant --set)")
    parser.add_argument("--limb", choices=["left_arm", "right_arm"], default=None,
                        help="the arm tested (default: the experiment's)")
    parser.add_argument("--launch", type=Path, default=None, help="launch file (default deploy/local.toml)")
    parser.add_argument("--keep-recordings", action="store_true", help="keep each trial's recording.rrd")
    parser.add_argument("--retries", type=int, default=1,
                        help="run a trial's experiment again this many times if its launch fails (default 1)")


def _fixed(items: list[str]) -> dict[str, float | bool]:
    out: dict[str, float | bool] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--fix expects name=value, got {item!r}")
        v = value.strip().lower()
        out[name.strip()] = (v == "true") if v in ("true", "false") else float(v)
    return out


def config_from_args(args: argparse.Namespace) -> TuneConfig:
    from musclenet.nodes.lab.experiment.cli import parse_sets

    objective = Target.parse(args.objective)
    constraints = [Constraint.parse(c) for c in args.constraint]
    arcs = [a.strip() for a in args.arcs.split(",") if a.strip()]
    space = parse_space(args.space, arcs)
    fixed: dict[str, float | bool] = {_SWITCH[a]: True for a in arcs if a in _SWITCH}
    fixed.update(_fixed(args.fix))
    for name in fixed:
        space.pop(name, None)
    if not space:
        raise ValueError("nothing to search: the space is empty")
    ReflexParams(limb="x", **fixed)  # type: ignore[arg-type]  # refuse bad fixed values now
    if args.trials < 1 or args.startup < 0:
        raise ValueError("--trials must be >= 1 and --startup >= 0")
    cfg = TuneConfig(objective=objective, direction="maximize" if args.maximize else "minimize",
                     constraints=constraints, space=space, fixed=fixed, trials=args.trials, seed=args.seed,
                     startup=args.startup, out=args.out, overrides=parse_sets(args.set), limb=args.limb,
                     keep_recordings=args.keep_recordings, retries=max(0, args.retries))
    used = set(COMMON_DEFAULTS).union(*(EXPERIMENTS[e].defaults for e in cfg.experiments))
    unknown = set(cfg.overrides) - used
    if unknown:
        raise ValueError(f"--set: {sorted(unknown)} belong to none of {cfg.experiments}")
    return cfg


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
        tuner = Tuner(cfg, default_runner(cfg, args.plant_set, args.launch))
    except (ValueError, TypeError, ProtocolError, OSError) as exc:
        print(f"musclenet tune: {exc}", file=sys.stderr)
        return 2
    print(f"musclenet tune: {cfg.objective} ({cfg.direction}), "
          f"constraints {[str(c) for c in cfg.constraints] or 'none'}, {cfg.trials} trials, seed {cfg.seed}; "
          f"searching {', '.join(cfg.space)}; fixed {cfg.fixed or 'nothing'}", flush=True)
    try:
        return tuner.run()
    except KeyboardInterrupt:
        print("\nmusclenet tune: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
