"""``musclenet sweep EXP --grid KEY=LO:HI:N [--grid KEY=…] --seeds … --out DIR``: where each
of the paper's claims holds, over one or two swept parameters.

Every grid point runs the experiment's conditions over the seeds and arms (the machinery of
``musclenet experiment --seeds``) and evaluates the paper's claims on each (seed, arm) run.
Writes into DIR: ``map.json`` (the axes with their defaults, per grid point the fraction of
(seed, arm) runs where each claim holds and each metric's mean), ``claim_<id>.png`` per
claim (a heatmap over two axes, a line over one, the default marked), ``points/pNNNN/``
(the runs and each point's ``summary.json``) and ``sweep.journal`` (the study: rerunning
the same command resumes it). With ``--storage URL`` workers on several hosts share the
study (docs/robustness.md).

Example::

    musclenet sweep protective --grid impact_duration=0.005:0.03:4 --grid elastic_k=400:1600:4 \\
        --seeds 0-3 --limb both --out runs/map/protective
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
from musclenet.nodes.lab.runner_choice import (
    add_runner_argument,
    default_workers,
    run_on_lasting_workers,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=list(EXPERIMENTS), help="the experiment mapped")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=LO:HI:N",
                        help="a swept axis (once or twice): an experiment parameter (--set key), a plant "
                             "option (--plant-set key), a reflex parameter (every reflex condition) or "
                             "COND.FIELD (one condition); values LO:HI:N, LO:HI:N:log or A,B,C")
    parser.add_argument("--seeds", default="0", metavar="LIST", help="plant seeds, e.g. 0-9 (default 0)")
    parser.add_argument("--limb", choices=["left_arm", "right_arm", "both"], default=None,
                        help="the arm tested, or both (default: the paper's)")
    parser.add_argument("--out", type=Path, default=Path("runs/sweep"), help="output directory")
    parser.add_argument("--workers", type=int, default=default_workers(),
                        help=f"runs at once (default: the number of cores, {default_workers()} here)")
    parser.add_argument("--storage", default=None, metavar="URL",
                        help="an Optuna RDB storage shared by workers on several hosts, e.g. "
                             "sqlite:///map.db (default: the journal file sweep.journal in --out)")
    add_runner_argument(parser)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="experiment parameter held fixed, e.g. impacts=2")
    parser.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                        help="physical option held fixed, e.g. k_stiff=20000")
    parser.add_argument("--conditions", default="", help="comma-separated subset of conditions (default all)")
    parser.add_argument("--retries", type=int, default=1,
                        help="times a failed run is tried again (default 1)")
    parser.add_argument("--keep-recordings", action="store_true", help="keep each run's recording.rrd")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="a progress bar with ETA (default: when stderr is a terminal)")
    parser.add_argument("--launch", type=Path, default=None, help="launch file (default deploy/local.toml)")


def config_from_args(args: argparse.Namespace) -> Any:
    from musclenet.nodes.lab.experiment.cli import parse_sets
    from musclenet.nodes.lab.experiment.runs import parse_seeds
    from musclenet.nodes.lab.sweep.grid import parse_grid
    from musclenet.nodes.lab.sweep.sweeper import SweepConfig
    from musclenet.plant.registry import parse_sets as parse_plant_sets

    exp = EXPERIMENTS[args.name]
    sets = parse_sets(args.set)
    exp.params(sets)  # unknown --set keys are refused here
    parse_plant_sets(args.plant_set)
    conditions = {c for c in args.conditions.split(",") if c}
    unknown = conditions - {c.name for c in exp.conditions}
    if unknown:
        raise ValueError(f"--conditions: {sorted(unknown)} not among {[c.name for c in exp.conditions]}")
    if args.workers < 1 or args.retries < 0:
        raise ValueError(f"--workers must be at least 1 and --retries at least 0, got {args.workers} and "
                         f"{args.retries}")
    return SweepConfig(exp=exp, axes=parse_grid(args.grid, exp, sets, args.plant_set),
                       seeds=parse_seeds(args.seeds), limb=args.limb, out=args.out, sets=sets,
                       plant_set=list(args.plant_set), conditions=conditions, workers=args.workers,
                       retries=args.retries, storage=args.storage, keep_recordings=args.keep_recordings)


def executor(cfg: Any, launch: Path | None, run_one: Any, pool: Any = None) -> Any:
    """``execute`` bound to the sweep's settings: (specs, each spec's plant options, report) ->
    finished runs. A sweep over a plant option runs points with different ones together, so
    each run is handed its own (``execute``'s ``physicals``: data, so a composed run can be
    sent to a worker process). ``run_one``: execute's per-run runner
    (``runner_choice.resolve``; None: execute's default). ``pool``: worker processes for every
    batch (``runs.lasting_workers``; None: each batch starts its own)."""
    from musclenet.nodes.lab.experiment import runs as exp_runs
    from musclenet.nodes.launch.config import LaunchConfig
    from musclenet.nodes.launch.demo import default_deploy_dir

    base = LaunchConfig.from_file(launch or default_deploy_dir() / "local.toml")
    extra: dict[str, Any] = {} if run_one is None else {"runner": run_one}
    if pool is not None:
        extra["pool"] = pool

    def run(specs: list[Any], physicals: list[list[str]], report: Any) -> list[Any]:
        return exp_runs.execute(specs, base, [], cfg.workers, report=report, progress_bar=False,
                                retries=cfg.retries, physicals=physicals, **extra)

    return run


def run(args: argparse.Namespace) -> int:
    """The sweep, its batches of points on one set of worker processes (``lasting_workers``)."""
    return run_on_lasting_workers(args, "sweep", _run)


def _run(args: argparse.Namespace, run_one: Any, pool: Any) -> int:
    from musclenet.nodes.lab.experiment.cli import _sigterm_interrupts
    from musclenet.nodes.lab.sweep.sweeper import Sweep
    from musclenet.protocol.errors import ProtocolError

    try:
        cfg = config_from_args(args)
        sweep = Sweep(cfg, executor(cfg, args.launch, run_one, pool), progress_bar=args.progress)
    except (ValueError, OSError, ProtocolError) as exc:
        print(f"musclenet sweep: {exc}", file=sys.stderr)
        return 2
    axes = " × ".join(f"{a.key} ({len(a.values)})" for a in cfg.axes)
    print(f"musclenet sweep {cfg.exp.name}: {axes} = {len(sweep.points)} points, seeds {args.seeds}, "
          f"{args.limb or 'the paper’s arm'}, {cfg.workers} runs at a time; study in {sweep.where}",
          flush=True)
    try:
        with _sigterm_interrupts():
            return sweep.run()
    except KeyboardInterrupt:
        print("musclenet sweep: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
