"""``--runner composed|network``: which machinery runs each experiment run, for the lab's
commands (experiment runs, tune trials, sweep points), and ``--workers``' default.

``composed`` (the default, issue 16): a run's nodes in one process and one thread on the
in-process bus, bit-identical to ``network``, the process network of ``deploy/local.toml``
(docs/architecture.md).
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import Any

RUNNER_CHOICES = ("composed", "network")
DEFAULT_RUNNER = "composed"


def add_runner_argument(parser: argparse.ArgumentParser) -> None:
    """``--runner composed|network`` (experiment, tune and the sweep share it)."""
    parser.add_argument("--runner", choices=RUNNER_CHOICES, default=DEFAULT_RUNNER,
                        help="composed (default): each run's nodes in one process, bit-identical to "
                             "the network and about half its CPU per tick; network: the launch "
                             "file's processes (docs/architecture.md)")


def resolve(name: str) -> Any:
    """The per-run runner to hand ``execute(runner=...)``."""
    if name not in RUNNER_CHOICES:
        raise ValueError(f"--runner: unknown runner {name!r}; known: {', '.join(RUNNER_CHOICES)}")
    from musclenet.nodes.lab.experiment.runs import real_runner  # runs imports this module's users

    return real_runner(name)


def default_workers() -> int:
    """The number of cores this process may use (the default of ``--workers``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_on_lasting_workers(args: argparse.Namespace, command: str,
                           body: Callable[[argparse.Namespace, Any, Any], int]) -> int:
    """``body(args, run_one, pool)`` with ``--runner`` resolved and one set of worker processes
    for all of its batches (``runs.lasting_workers``): tune's trials and the sweep's points.
    An unknown runner is exit code 2 with the reason, under ``musclenet COMMAND``."""
    from musclenet.nodes.lab.experiment.runs import lasting_workers

    try:
        run_one = resolve(args.runner)
    except ValueError as exc:
        print(f"musclenet {command}: {exc}", file=sys.stderr)
        return 2
    with lasting_workers(args.workers, run_one) as pool:
        return body(args, run_one, pool)
