"""``musclenet calibrate``: fit the simulated robot on the paper's no-reflex numbers.

Example::

    nice -n 5 uv run musclenet calibrate --trials 150 --workers 2 --out runs/calib

Writes into ``--out``: ``study.journal`` (rerunning the same command resumes), ``trials.json``
(every trial's values, metrics and residuals), ``fitted.toml`` (the best trial's ``[plant]``
and ``[experiment]`` values, residuals as comments), ``report.md`` (residual table, trials,
the command that runs the reflex conditions at the fitted values as predictions) and
``runs/<exp>/trial_NNNN/`` (traces and logs; recordings deleted unless ``--keep-recordings``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from musclenet.nodes.lab.calibrate.calibrator import CalibrationConfig, Calibrator, default_runner
from musclenet.nodes.lab.calibrate.preset import PLANT_FIELDS, default_preset_path, load_preset
from musclenet.nodes.lab.runner_choice import add_runner_argument, default_workers


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", type=Path, default=None,
                        help="targets and search space (default deploy/calibration.toml)")
    parser.add_argument("--trials", type=int, default=24, help="total trials of the study (default 24)")
    parser.add_argument("--out", type=Path, default=Path("runs/calib"),
                        help="study directory; rerunning with the same options resumes it")
    parser.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                        help="a plant option held fixed for every trial (e.g. a physics option the "
                             "preset lacks)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="an experiment parameter held fixed for every trial")
    parser.add_argument("--launch", type=Path, default=None, help="launch file (default deploy/local.toml)")
    parser.add_argument("--keep-recordings", action="store_true", help="keep each run's recording.rrd")
    parser.add_argument("--retries", type=int, default=1,
                        help="run an experiment again this many times if its launch fails (default 1)")
    add_runner_argument(parser)
    parser.add_argument("--workers", type=int, default=default_workers(),
                        help="trials run at once, each experiment its own run (default: the number of "
                             f"cores, {default_workers()} here)")


def config_from_args(args: argparse.Namespace) -> CalibrationConfig:
    from musclenet.nodes.lab.experiment.overrides import check_overrides, parse_sets

    preset = load_preset(args.preset or default_preset_path())
    if args.trials < 1:
        raise ValueError("--trials must be >= 1")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    searched = {p.name for p in preset.searched}
    for item in args.plant_set:
        key, sep, _ = item.partition("=")
        if not sep:
            raise ValueError(f"--plant-set expects key=value, got {item!r}")
        if key in searched:
            raise ValueError(f"--plant-set {key}: the preset searches it (set fit = false there to hold it)")
        if key not in PLANT_FIELDS:
            raise ValueError(f"--plant-set {key}: not a plant option; known: {sorted(PLANT_FIELDS)}")
    overrides = parse_sets(args.set)
    check_overrides(overrides, preset.experiments)
    exp_params = [p for p in preset.searched if p.where == "experiment"]
    clash = sorted(k for k in overrides for p in exp_params if _same_parameter(k, p.name))
    if clash:
        raise ValueError(f"--set {clash}: the preset searches them")
    return CalibrationConfig(preset=preset, trials=args.trials, out=args.out, plant_set=list(args.plant_set),
                             overrides=overrides, retries=max(0, args.retries), workers=args.workers)


def _same_parameter(a: str, b: str) -> bool:
    """Whether two experiment keys (``KEY`` or ``EXPERIMENT.KEY``) can set the same parameter
    of one experiment: the same key, unscoped or scoped to the same experiment on either side."""
    from musclenet.nodes.lab.experiment.defs import split_scope

    (sa, ka), (sb, kb) = split_scope(a), split_scope(b)
    return ka == kb and (sa is None or sb is None or sa == sb)


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
        cal = Calibrator(cfg, batch=default_runner(cfg, args.launch, args.keep_recordings, args.runner))
    except (ValueError, TypeError, OSError) as exc:
        print(f"musclenet calibrate: {exc}", file=sys.stderr)
        return 2
    p = cfg.preset
    print(f"musclenet calibrate: {len(p.targets)} no-reflex targets on {', '.join(p.experiments)}; "
          f"{cfg.trials} trials, seed {p.seed}, {cfg.workers} at a time; "
          f"searching {', '.join(x.name for x in p.searched)}",
          flush=True)
    from musclenet.nodes.lab.experiment.cli import _sigterm_interrupts

    try:
        with _sigterm_interrupts():  # a background study ignores SIGINT; SIGTERM stops it cleanly
            return cal.run()
    except KeyboardInterrupt:
        print("\nmusclenet calibrate: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
