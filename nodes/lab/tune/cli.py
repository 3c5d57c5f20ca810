"""``musclenet tune``: search reflex parameters for an experiment metric (Optuna TPE).

Every trial runs the real nodes in lockstep (``experiment.runs.execute``: plant, both limbs,
posture, recorder, scenario; composed in this process, or with ``--runner network`` as
processes, bit-identical) once per experiment the objective and constraints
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

Reproducible for a seed: the random start-up trials are enqueued slots whose parameters are
a pure function of (seed, slot) (``nodes/lab/study.py``), and a TPE trial's sampler is
re-seeded with (seed, number of trials counted so far), TPE's only other input being the
stored history, so an interrupted and resumed study asks for exactly what an uninterrupted
one would. A trial interrupted mid-run is marked failed on resume and not counted; it is run
again. With ``--workers N`` the trials are asked N at a time and run at once: the start-up
trials are the same as with one worker, the TPE trials are not (``Tuner``'s docstring).
``--storage URL`` keeps the study in an Optuna RDB storage that workers on several hosts
share (docs/experiments_arcs.md, "Many workers, many hosts").
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.experiment.overrides import check_overrides, number, parse_sets, split_assignment
from musclenet.nodes.lab.runner_choice import (
    add_runner_argument,
    default_workers,
    run_on_lasting_workers,
)
from musclenet.nodes.lab.tune.space import ARC_SWITCHES, Constraint, Target, parse_space
from musclenet.nodes.lab.tune.tuner import TuneConfig, Tuner, default_runner
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import ReflexParams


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
    add_runner_argument(parser)
    parser.add_argument("--workers", type=int, default=default_workers(),
                        help="trials run at once, each its own run (default: the number of cores, "
                             f"{default_workers()} here)")
    parser.add_argument("--storage", default=None, metavar="URL",
                        help="an Optuna RDB storage shared by workers on several hosts, e.g. "
                             "sqlite:///tune.db or postgresql://user@host/db (default: the journal file "
                             "study.journal in --out)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="a progress bar with ETA (default: when stderr is a terminal; plain lines "
                             "otherwise)")
    parser.add_argument("--retries", type=int, default=1,
                        help="run a trial's experiment again this many times if its launch fails (default 1)")


def _fixed(items: list[str]) -> dict[str, float | bool]:
    out: dict[str, float | bool] = {}
    for item in items:
        name, value = split_assignment(item, "--fix", "name=value")
        v = value.strip().lower()
        out[name] = (v == "true") if v in ("true", "false") else number(v, "--fix", name)
    return out


def config_from_args(args: argparse.Namespace) -> TuneConfig:
    objective = Target.parse(args.objective)
    constraints = [Constraint.parse(c) for c in args.constraint]
    arcs = [a.strip() for a in args.arcs.split(",") if a.strip()]
    space = parse_space(args.space, arcs)
    fixed: dict[str, float | bool] = {ARC_SWITCHES[a]: True for a in arcs if a in ARC_SWITCHES}
    fixed.update(_fixed(args.fix))
    for name in fixed:
        space.pop(name, None)
    if not space:
        raise ValueError("nothing to search: the space is empty")
    ReflexParams(limb="x", **fixed)  # type: ignore[arg-type]  # refuse bad fixed values now
    if args.trials < 1 or args.startup < 0 or args.retries < 0:
        raise ValueError("--trials must be >= 1, --startup >= 0 and --retries >= 0")
    cfg = TuneConfig(objective=objective, direction="maximize" if args.maximize else "minimize",
                     constraints=constraints, space=space, fixed=fixed, trials=args.trials, seed=args.seed,
                     startup=args.startup, out=args.out, overrides=parse_sets(args.set), limb=args.limb,
                     keep_recordings=args.keep_recordings, retries=args.retries,
                     workers=args.workers, storage=args.storage)
    if cfg.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {cfg.workers}")
    check_overrides(cfg.overrides, list(cfg.experiments))
    return cfg


def run(args: argparse.Namespace) -> int:
    """The study, its batches of trials on one set of worker processes (``lasting_workers``)."""
    return run_on_lasting_workers(args, "tune", _run)


def _run(args: argparse.Namespace, run_one: Any, pool: Any) -> int:
    try:
        cfg = config_from_args(args)
        batch = default_runner(cfg, args.plant_set, args.launch, run_one=run_one, pool=pool)
        tuner = Tuner(cfg, batch=batch, progress_bar=args.progress)
    except (ValueError, TypeError, ProtocolError, OSError) as exc:
        print(f"musclenet tune: {exc}", file=sys.stderr)
        return 2
    print(f"musclenet tune: {cfg.objective} ({cfg.direction}), "
          f"constraints {[str(c) for c in cfg.constraints] or 'none'}, {cfg.trials} trials, seed {cfg.seed}; "
          f"searching {', '.join(cfg.space)}; fixed {cfg.fixed or 'nothing'}; {cfg.workers} at a time; "
          f"study in {tuner.where}", flush=True)
    try:
        return tuner.run()
    except KeyboardInterrupt:
        print("\nmusclenet tune: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
