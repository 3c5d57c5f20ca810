"""``musclenet conformance``: check a running plant from the outside, over Zenoh.

Whatever implements the plant (``musclenet plant`` with any driver, or a program in another
language speaking docs/protocol.md) is treated as a black box: this node only queries,
subscribes and publishes what the protocol defines. The checks and what each verifies are
``checks.NETWORK_CHECKS``; the verdicts themselves are pure functions in
``plant/conformance/checks.py``.

Active checks move one muscle of one limb (``--limb``) by a few millimetres (``--step``)
within its limits and put it back; on a real robot, keep that limb free to move. Run the
plant alone: a limb process commanding the same limb would fight the probe.

In lockstep the probe registers as a controller (liveliness token
``{root}/{robot}/alive/conformance/conformance`` plus an ``info`` queryable answering
``command:<limb>`` every tick) and undeclares both for the watchdog check.

``check_plant_process`` starts ``musclenet plant --driver ...`` on loopback, runs the checks
against it and stops it: the pytest form for a Python driver.
"""
from __future__ import annotations

import argparse

from musclenet.plant.conformance import checks as cc
from musclenet.plant.conformance.harness import run_checks
from musclenet.plant.conformance.probe import DEFAULT_WATCHDOG_S, ProbeArgumentError, ProbeConfig
from musclenet.protocol import keys
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.session import add_network_arguments, network_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "checks:\n" + "\n".join(f"  {k:<17} {v}" for k, v in cc.NETWORK_CHECKS.items())
    d = ProbeConfig()
    parser.add_argument("--limb", default=None,
                        help="limb for the active checks (default: the plant's first)")
    parser.add_argument("--skip", action="append", default=[], choices=list(cc.NETWORK_CHECKS),
                        metavar="CHECK", help="skip a check (repeatable); see the list below")
    parser.add_argument("--wait", type=float, default=d.wait_s,
                        help=f"seconds to wait for the plant's info (default {d.wait_s:g})")
    parser.add_argument("--window", type=float, default=d.window_s,
                        help=f"seconds of frames for the rate/shape/seq checks (default {d.window_s:g})")
    parser.add_argument("--rate-tolerance", type=float, default=d.rate_tolerance,
                        help="allowed frame-rate error, fraction of control_hz "
                             f"(default {d.rate_tolerance:g})")
    parser.add_argument("--step", type=float, default=d.step_m,
                        help=f"m to shorten one muscle in the command checks (default {d.step_m:g})")
    parser.add_argument("--settle", type=float, default=d.settle_s,
                        help=f"sim seconds for the robot to respond (default {d.settle_s:g})")
    parser.add_argument("--watchdog", type=float, default=None,
                        help="the plant's --watchdog in s (default: what its PlantInfo.watchdog_s says, "
                             f"{DEFAULT_WATCHDOG_S:g} s if it does not tell)")
    parser.add_argument("--margin", type=float, default=d.margin_s,
                        help=f"extra s allowed for watchdog_hold (default {d.margin_s:g})")
    parser.add_argument("--pause", type=float, default=d.pause_s,
                        help=f"lockstep: s to withhold an answer; keep below the plant's --deadline "
                             f"(default {d.pause_s:g})")
    add_network_arguments(parser)


def run(args: argparse.Namespace) -> int:
    cfg = ProbeConfig(limb=args.limb, skip=frozenset(args.skip), wait_s=args.wait, window_s=args.window,
                      rate_tolerance=args.rate_tolerance, step_m=args.step, settle_s=args.settle,
                      watchdog_s=args.watchdog, margin_s=args.margin, pause_s=args.pause)
    if args.limb is not None:
        try:
            keys.validate_name(args.limb, "limb")
        except ProtocolError as exc:
            print(f"musclenet conformance: {exc}", flush=True)
            return 2
    opts = network_options(args)
    print(f"[conformance] checking the plant of {opts.root}/{opts.robot}", flush=True)
    try:
        results = run_checks(opts, cfg)
    except ProbeArgumentError as exc:
        print(f"musclenet conformance: {exc}", flush=True)
        return 2
    print(cc.format_table(results), flush=True)
    return 1 if any(r.status == "FAIL" for r in results) else 0

