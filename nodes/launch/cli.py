"""`musclenet launch FILE`: run the processes of a TOML launch file (see deploy/README.md).

Exit codes: 0 when the launch ended well, 1 when a required process failed or a process had
to be killed, 2 when the launch file is invalid.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from musclenet.nodes.launch.config import LaunchConfig, LaunchConfigError
from musclenet.nodes.launch.supervisor import Supervisor


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of `musclenet launch`."""
    parser.add_argument("file", type=Path, help="launch file (TOML), e.g. deploy/local.toml")
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="stop everything after this long, in wall seconds (overrides "
                             "[launch].duration; with --compose too)")
    parser.add_argument("--port", type=int, default=None, metavar="N",
                        help="hub port (overrides [network].hub_port; 0 = pick a free one; "
                             "refused with --compose)")
    parser.add_argument("--grace", type=float, default=None, metavar="SECONDS",
                        help="how long stopping processes get after SIGINT before SIGKILL "
                             "(overrides [launch].grace_period, default 5; refused with --compose)")
    parser.add_argument("--compose", action="store_true",
                        help="run a lockstep launch file's nodes in this one process (plant, limb, "
                             "posture, scenario, record only; same results as the processes, "
                             "faster; docs/architecture.md)")
    parser.add_argument("--dry-run", action="store_true",
                        help="check the file and print each process's command line, start nothing "
                             "(with --compose: check that it can be composed)")
    parser.add_argument("--color", choices=("auto", "always", "never"), default="auto",
                        help="colour the process names (default: auto, when a terminal)")


def run(args: argparse.Namespace) -> int:
    """Validate the file, then supervise the launch until it ends."""
    try:
        config = LaunchConfig.from_file(args.file)
    except LaunchConfigError as e:
        print(f"musclenet launch: error: {e}", file=sys.stderr)
        return 2
    for value, flag in ((args.duration, "--duration"), (args.grace, "--grace")):
        if value is not None and value < 0:
            print(f"musclenet launch: error: {flag} must be >= 0", file=sys.stderr)
            return 2
    if args.port is not None and not 0 <= args.port <= 65535:
        print("musclenet launch: error: --port must be 0..65535", file=sys.stderr)
        return 2
    if args.compose:
        from musclenet.nodes.launch.compose import main_compose

        unused = [f for f, value in (("--port", args.port), ("--grace", args.grace)) if value is not None]
        if unused:  # no network and no child processes: refused rather than silently ignored
            print(f"musclenet launch: error: {' and '.join(unused)} cannot be used with --compose (its "
                  "nodes share this one process: no hub port, nothing to stop with a grace period)",
                  file=sys.stderr)
            return 2
        return main_compose(config, duration=args.duration, dry_run=args.dry_run)
    color = {"auto": None, "always": True, "never": False}[args.color]
    supervisor = Supervisor(config, duration=args.duration, port=args.port,
                            grace_period=args.grace, color=color)
    if args.dry_run:
        for child in supervisor.children:
            print(f"{child.proc.name}: {shlex.join(child.argv)}")
        return 0
    return supervisor.run().exit_code
