"""``musclenet experiment NAME|all --out DIR``: rerun the paper's experiments in simulation.

Each condition runs the nodes of ``deploy/local.toml`` (plant in lockstep, both limbs,
posture, recorder, scenario) with a generated scenario — composed in this process by
default, or with ``--runner network`` as its processes, bit-identical — then metrics
(``metrics.py``) are computed from the run's trace. Writes into DIR: per condition
``<exp>/<cond>/`` (recording.rrd, trace.npz, scenario.json, launch.log, outcome.json),
``<exp>.png`` figures, ``results.md`` (ours next to the paper's, and a line per claim of the
paper, ``exp_claims.py``) and ``results.json``.

With ``--seeds`` (more than one) or ``--limb both`` every condition runs per (seed, arm)
(``exp_runs.py``: planning, parallel runs, retries, resume): per run
``s<seed>/<arm>/<exp>/<cond>/``, per (seed, arm) ``s<seed>/<arm>/results.{json,md}``, and
``summary.{json,md}`` over all of them (``exp_aggregate.py``).
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import json
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any, Protocol

from musclenet.nodes.lab.experiment import metrics as exp_metrics
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, Condition, Experiment
from musclenet.nodes.lab.experiment.overrides import check_overrides, experiment_params, parse_sets
from musclenet.nodes.lab.runner_choice import RUNNER_CHOICES, add_runner_argument, default_workers
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.demo import default_deploy_dir
from musclenet.nodes.launch.supervisor import Supervisor
from musclenet.nodes.limb.arc_options import limb_flags
from musclenet.nodes.scenario.trace import load
from musclenet.protocol.messages import PlantInfo, ReflexParams

WAIT_FOR = "left_arm,right_arm,posture,recorder,scenario"
#: how a run is made: its nodes in this process (default; fast), or as the launch file's processes
RUNNERS = RUNNER_CHOICES


class Stoppable(Protocol):
    """A run under way (a launch Supervisor or a composed run) that another thread can stop."""

    def stop(self, reason: str) -> None: ...


class _Stops:
    """What ``run_limbs`` hands its ``started``: the run's ``Stoppable``, remembering whether
    (and why) it was stopped. A stopped launch or composition still ends with exit code 0 (a
    clean stop), and its trace ends where it was stopped: measured, it would be a short run's
    metrics, saved as the run's outcome and reused by ``--resume``."""

    def __init__(self, started: Callable[[Stoppable], None] | None) -> None:
        self._started = started
        self.run: Stoppable | None = None
        self.reason = ""

    def hand(self, run: Stoppable) -> None:
        self.run = run
        if self._started is not None:
            self._started(self)

    def stop(self, reason: str) -> None:
        self.reason = self.reason or reason
        if self.run is not None:
            self.run.stop(reason)

#: s a run's processes get to stop once the scenario has ended (at least; the launch file's
#: grace period if longer). The launch file's 5 s is too short on a loaded machine: with a
#: load average of ~20 on 2 cores the recorder, closing a 25 s recording, missed it in 4 of
#: 30 runs whose traces were complete, and the launch then counts as failed.
STOP_GRACE_S = 20.0


def limb_args(cond: Condition, limb: str) -> tuple[str, ...]:
    args: list[str] = ["--limb", limb]
    if cond.reflex is None:
        return (*args, "--no-reflex")
    return (*args, *limb_flags(cond.reflex))


def plant_options(params: dict[str, float], posture: dict[str, list[float]],
                  physical: list[str]) -> list[str]:
    """``--set`` options shared by the plant and the posture node's model of it."""
    opts = list(physical)
    for limb, angles in posture.items():
        opts.append(f"posture_{limb}=" + ",".join(repr(float(a)) for a in angles))
    return opts


def condition_config(base: LaunchConfig, exp: Experiment, cond: Condition, params: dict[str, float],
                     built: dict[str, Any], run_dir: Path, seed: int, physical: list[str]) -> LaunchConfig:
    sets = plant_options(params, built["posture"], physical)
    rates = ["--control-hz", repr(params["control_hz"]), "--physics-hz", repr(params["physics_hz"])]
    # told the scenario's duration, the plant ends at exactly its last tick (then idles until the
    # scenario has the whole window and the launch ends): every run has the same ticks
    plant = ["--clock", "lockstep", "--wait-for", WAIT_FOR, "--seed", str(seed), *rates,
             "--duration", repr(float(built["duration"])), "--then", "idle"]
    for s in sets:
        plant += ["--set", s]
    posture: list[str] = []
    for s in sets:
        posture += ["--model-set", s]
    posture += ["--model-set", f"control_hz={params['control_hz']!r}",
                "--model-set", f"physics_hz={params['physics_hz']!r}"]
    config = base.replace_process("plant", args=tuple(plant))
    config = config.replace_process("left_limb", args=limb_args(cond, "left_arm"))
    config = config.replace_process("right_limb", args=limb_args(cond, "right_arm"))
    config = config.replace_process("posture", args=tuple(posture))
    config = config.replace_process("recorder", args=("--out", str(run_dir / "recording.rrd")))
    return config.replace_process("scenario", args=(str(run_dir / "scenario.json"), "--out", str(run_dir)))


def first_event_time(exp: Experiment, built: dict[str, Any], params: dict[str, float]) -> float:
    """When the measured part starts: first impact/drop, or the start of the lift."""
    if exp.name == "lift":
        return params["settle"]
    times = [d["t"] for d in built["scenario"].get("disturbance", []) if d["kind"] in ("impact", "drop")]
    return min(times)


def run_condition(exp: Experiment, cond: Condition, params: dict[str, float], limb: str, out: Path,
                  seed: int, base: LaunchConfig, physical: list[str],
                  runner: str = "composed") -> dict[str, Any]:
    """Run one condition into ``out/<exp>/<cond>/`` and return the tested limb's metrics."""
    run_dir = (out / exp.name / cond.name).resolve()
    return run_limbs(exp, cond, params, (limb,), run_dir, seed, base, physical, runner=runner)[limb].metrics


@dataclass(frozen=True)
class LimbOutcome:
    """What one run measured on one limb: its metrics and its stretch-reflex triggers."""

    metrics: dict[str, Any]
    triggers: dict[str, Any]  # exp_metrics.triggers(...)


def shared_run(exp: Experiment, params: dict[str, float]) -> bool:
    """True when the run is the same whichever arm is tested (the lift moves both arms), so
    one run serves both arms' metrics."""
    return exp.build(params, "left_arm") == exp.build(params, "right_arm")


def run_limbs(exp: Experiment, cond: Condition, params: dict[str, float], limbs: tuple[str, ...],
              run_dir: Path, seed: int, base: LaunchConfig, physical: list[str], port: int = 0,
              started: Callable[[Stoppable], None] | None = None,
              runner: str = "composed") -> dict[str, LimbOutcome]:
    """Run one condition into ``run_dir`` and measure each of ``limbs`` (more than one only when
    ``shared_run``: the scenario is built for ``limbs[0]``). ``runner``: ``composed`` (the
    nodes in this process, ``nodes/launch/compose.py``) or ``network`` (the processes of the
    launch file; ``port``: its hub port, 0: a free one). ``started`` is handed the Supervisor
    or Composition before it runs (to stop it from another thread). Both give the same trace.
    """
    if runner not in RUNNERS:
        raise ValueError(f"runner must be one of {RUNNERS}, got {runner!r}")
    run_dir = run_dir.resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    built = exp.build(params, limbs[0])
    (run_dir / "scenario.json").write_text(json.dumps(built["scenario"], indent=1))
    config = condition_config(base, exp, cond, params, built, run_dir, seed, physical)
    stops = _Stops(started)
    with (run_dir / "launch.log").open("w") as log:
        if runner == "composed":
            from musclenet.nodes.launch.compose import run_composed

            result: Any = run_composed(config, log, stops.hand)
            # in the main thread (musclenet calibrate) the composition takes SIGINT/SIGTERM to
            # stop its nodes, a clean stop with exit code 0: to the caller it is the Ctrl-C it was
            signalled = getattr(stops.run, "reason", "")
            if signalled and not stops.reason and result.exit_code == 0:
                raise KeyboardInterrupt(signalled)
        else:
            supervisor = Supervisor(config, port=port, out=log, handle_signals=False,
                                    grace_period=max(config.grace_period, STOP_GRACE_S))
            stops.hand(supervisor)
            result = supervisor.run()
    if stops.reason:
        raise RuntimeError(f"{exp.name}/{cond.name}: stopped ({stops.reason}) before its end; not measured")
    if result.exit_code != 0:
        raise RuntimeError(f"{exp.name}/{cond.name}: the launch failed ({result.reason}); "
                           f"see {run_dir / 'launch.log'}")
    return measure(exp, cond, params, limbs, run_dir, physical)


def measure(exp: Experiment, cond: Condition, params: dict[str, float], limbs: tuple[str, ...],
            run_dir: Path, physical: list[str]) -> dict[str, LimbOutcome]:
    """The metrics and triggers of each of ``limbs`` from a finished run's trace in ``run_dir``."""
    built = exp.build(params, limbs[0])
    by_limb, events = load(run_dir)
    info = _plant_info(tuple(physical))
    t_first = first_event_time(exp, built, params)
    default_c = ReflexParams(limb="").c_prime
    c_prime = None if cond.reflex is None else float(cond.reflex.get("c_prime", default_c))
    outcomes: dict[str, LimbOutcome] = {}
    for limb in limbs:
        arr = dict(by_limb[limb])
        arr["limb"] = limb  # type: ignore[assignment]
        metrics = exp_metrics.METRICS[exp.name](arr, events, info.limb(limb), t_first, built["duration"])
        metrics["ticks"] = int(len(arr["t"]))
        triggers = exp_metrics.triggers(arr, events, t_first, built["duration"], c_prime)
        outcomes[limb] = LimbOutcome(metrics, triggers)
    return outcomes


@functools.lru_cache(maxsize=8)
def _plant_info(physical: tuple[str, ...]) -> PlantInfo:
    """The description the plant served (same driver options, built locally)."""
    from musclenet.plant.musashi.mujoco_driver import MujocoDriver
    from musclenet.plant.registry import parse_sets as parse_driver_sets

    desc = MujocoDriver.from_options(parse_driver_sets(list(physical))).describe()
    return PlantInfo(robot=desc.robot, limbs=desc.limbs, control_hz=desc.control_hz,
                     physics_hz=desc.physics_hz)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=[*EXPERIMENTS, "all"], help="experiment to run, or all")
    parser.add_argument("--out", type=Path, default=Path("runs/experiments"), help="output directory")
    parser.add_argument("--limb", choices=["left_arm", "right_arm", "both"], default=None,
                        help="the arm tested, or both (default: the paper's: left for impacts, "
                             "right for lift)")
    parser.add_argument("--seed", type=int, default=0, help="plant seed (default 0)")
    parser.add_argument("--seeds", default=None, metavar="LIST",
                        help="plant seeds, e.g. 0-9 or 0,3,5-7 (instead of --seed); with more than one "
                             "seed or --limb both: per-run folders and a summary over the runs")
    parser.add_argument("--workers", type=int, default=default_workers(),
                        help="runs at once: composed ones each in a worker process, network ones each "
                             "its own process network on its own hub port (default: "
                             f"the number of cores, {default_workers()} here)")
    parser.add_argument("--retries", type=int, default=1,
                        help="times a failed run is tried again before it counts as failed (default 1)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the runs already measured in --out with the same parameters, seed, "
                             "arms and plant options (their outcome.json); run only the others")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario parameter override, e.g. impact_force=80 impacts=3 mass=5; "
                             "EXPERIMENT.KEY=VALUE sets one experiment's only, e.g. postural.impact_force=60")
    parser.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                        help="physical option of the simulated robot (plant --set), e.g. k_stiff=20000; "
                             "for sensitivity sweeps")
    parser.add_argument("--conditions", default="",
                        help="comma-separated subset of conditions to run (default: all)")
    parser.add_argument("--launch", type=Path, default=None, help="launch file (default deploy/local.toml)")
    add_runner_argument(parser)


def run(args: argparse.Namespace) -> int:
    from musclenet.nodes.lab.experiment import runs as exp_runs

    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    try:
        overrides = parse_sets(args.set)
        if args.name == "all":
            check_overrides(overrides, names)
        else:
            EXPERIMENTS[args.name].params(overrides)
        seeds = exp_runs.parse_seeds(args.seeds) if args.seeds is not None else [args.seed]
        if args.workers < 1 or args.retries < 0:
            raise ValueError(f"--workers must be at least 1 and --retries at least 0, got "
                             f"{args.workers} and {args.retries}")
        base = LaunchConfig.from_file(args.launch or default_deploy_dir() / "local.toml")
    except (ValueError, OSError) as exc:
        print(f"musclenet experiment: {exc}", file=sys.stderr)
        return 2
    single = len(seeds) == 1 and args.limb != "both"
    out: Path = args.out
    specs = exp_runs.plan(names, {c for c in args.conditions.split(",") if c}, overrides, seeds, args.limb,
                          out, single)
    if not specs:
        print("musclenet experiment: no condition selected", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    if not single:
        print(f"{len(specs)} runs ({len(seeds)} seeds, {args.limb or 'the paper’s arm'}), "
              f"{args.workers} at a time", flush=True)
    try:
        with _sigterm_interrupts():
            done = exp_runs.execute(specs, base, args.plant_set, args.workers,
                                    runner=exp_runs.real_runner(args.runner),
                                    report=_print_run if single or not sys.stderr.isatty() else None,
                                    retries=args.retries, resume=args.resume)
    except KeyboardInterrupt:
        print("musclenet experiment: interrupted; the runs under way were stopped (measured runs keep "
              "their outcome.json: --resume continues)", file=sys.stderr)
        return 130
    failed = [d for d in done if d.error]
    for d in done:
        for err in d.failed_attempts[:len(d.failed_attempts) - (1 if d.error else 0)]:
            print(f"musclenet experiment: {d.spec.label}: an attempt failed and was retried: {err}",
                  file=sys.stderr)
    for d in failed:
        print(f"musclenet experiment: {d.spec.label} failed: {d.error}", file=sys.stderr)
    results, triggers = exp_runs.by_run(done)
    if single:  # one seed; the arm is --limb or each experiment's paper arm: one results.json
        merged: dict[str, Any] = {}
        merged_triggers: dict[str, Any] = {}
        for key in results:
            merged.update(results[key])
            merged_triggers.update(triggers.get(key, {}))
        write_run(merged, merged_triggers, out, _meta(args, overrides, seeds[0]), figures=True,
                  figures_limb=args.limb)
        print(f"done in {time.monotonic() - started:.0f} s: {out / 'results.md'}, {out / 'results.json'}")
        print((out / "results.md").read_text())
        return 1 if failed else 0
    from musclenet.nodes.lab.experiment.aggregate import json_default, summarize, write_summary

    for (seed, limb), res in sorted(results.items()):
        write_run(res, triggers.get((seed, limb), {}), out / f"s{seed}" / limb,
                  {**_meta(args, overrides, seed), "limb": limb}, figures=False)
    summary = summarize(results, triggers)
    summary["meta"] = {**_meta(args, overrides, None), "seeds": seeds,
                       "failed": [d.spec.label for d in failed],
                       "retried": [d.spec.label for d in done if d.failed_attempts and not d.error],
                       "reused": [d.spec.label for d in done if d.reused]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=json_default))
    write_summary(summary, out / "summary.md", command=" ".join(["musclenet", "experiment", *sys.argv[2:]]))
    print(f"done in {time.monotonic() - started:.0f} s ({len(failed)} of {len(done)} runs failed): "
          f"{out / 'summary.md'}, {out / 'summary.json'}")
    print((out / "summary.md").read_text())
    return 1 if failed else 0


def write_run(results: dict[str, Any], triggers: dict[str, Any], out: Path, meta: dict[str, Any],
              figures: bool, figures_limb: str | None = None) -> None:
    """One (seed, arm)'s ``results.json`` ({experiment: {condition: {metric}}} + ``claims``,
    ``triggers``, ``meta``), ``results.md`` and, with ``figures``, the PNGs (``figures_limb``:
    the arm shown, None for each experiment's paper arm)."""
    from musclenet.nodes.lab.experiment.aggregate import json_default
    from musclenet.nodes.lab.experiment.claims import evaluate
    from musclenet.nodes.lab.experiment.report import write_figures, write_table

    out.mkdir(parents=True, exist_ok=True)
    doc = {**results, "claims": evaluate(results), "triggers": triggers, "meta": meta}
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=json_default))
    write_table(doc, out / "results.md")
    if figures:
        write_figures(results, out, figures_limb)


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM stops the batch as Ctrl-C does (the runs under way are stopped, their processes
    ended). A batch started in the background by a shell ignores SIGINT, so this is how it is
    stopped cleanly; without it SIGTERM would end this process and orphan the runs' processes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _print_run(i: int, n: int, d: Any) -> None:
    """One plain line per finished run: its metrics, or that it failed."""
    head = f"[{i}/{n}] {d.spec.label} ({d.spec.cond.label}){' kept from a previous run' if d.reused else ''}"
    if d.error:
        print(f"{head}: failed after {d.wall_s:.0f} s", flush=True)
        return
    for limb, outcome in d.outcomes.items():
        shown = ", ".join(f"{k}={_fmt(v)}" for k, v in outcome.metrics.items()
                          if k not in ("reflexes", "ticks"))
        print(f"{head} {limb}, {d.wall_s:.0f} s: {shown}", flush=True)


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)



def _meta(args: argparse.Namespace, overrides: dict[str, float], seed: int | None) -> dict[str, Any]:
    return {"seed": seed, "limb": args.limb or "paper default", "overrides": overrides,
            "plant_set": list(args.plant_set),
            "parameters": {n: experiment_params(e, overrides) for n, e in EXPERIMENTS.items()},
            "versions": {p: version(p) for p in ("musclenet", "mujoco", "eclipse-zenoh", "rerun-sdk",
                                                  "numpy")},
            "python": platform.python_version(), "machine": platform.machine()}
