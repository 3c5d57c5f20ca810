"""`musclenet router`: a Zenoh router in a Python session (no zenohd is installable here).

It listens on the given endpoints (else the config file's ``listen/endpoints``, else
tcp/127.0.0.1:7447), optionally connects to other routers, and runs until SIGINT or SIGTERM,
then closes the session and exits 0. A ``--zenoh-config`` file (TLS, ACL, auth) is applied
first; the flags override it.
"""
from __future__ import annotations

import argparse
import sys

import zenoh

from musclenet.protocol.runtime.node import NodeRuntime
from musclenet.protocol.session import DEFAULT_LISTEN as _DEFAULTS
from musclenet.protocol.session import add_network_arguments, listen_endpoints, network_options

DEFAULT_LISTEN = _DEFAULTS["router"][0]  # used when neither --listen nor the config file say


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The shared network flags, with mode fixed to router (the launcher passes --mode)."""
    add_network_arguments(parser)
    parser.set_defaults(mode="router")


def run(args: argparse.Namespace) -> int:
    """Route until SIGINT/SIGTERM; exit 0 after closing the session, 1 if it cannot open.

    It runs on the same shell as every node (``NodeRuntime``: session, stop signals) but
    announces no liveliness token and answers no ``info``: a router is infrastructure, not a
    node of the robot, and the plant must not register it.
    """
    if args.mode != "router":
        print(f"musclenet router: error: --mode must be router, not {args.mode!r}",
              file=sys.stderr)
        return 2
    opts = network_options(args)
    rt = NodeRuntime(opts, "router", "router")
    try:
        listen = ", ".join(listen_endpoints(opts))
        rt.__enter__()  # opens the session (a context manager below would open a second)
    except (zenoh.ZError, FileNotFoundError, ValueError) as e:
        print(f"musclenet router: error: cannot open a router on "
              f"{', '.join(args.listen) or 'its configured endpoints'}: {e}", file=sys.stderr)
        return 1
    try:
        assert rt.session is not None
        connect = f", connecting to {', '.join(args.connect)}" if args.connect else ""
        print(f"router listening on {listen}{connect} (zid {rt.session.zid()})", flush=True)
        while not rt.stop.wait(0.5):
            pass
    finally:
        rt.close()
    print(f"router stopped ({rt.stop.signal_name or 'done'})", flush=True)
    return 0
