"""`musclenet router`: a Zenoh router in a Python session (no zenohd is installable here).

It listens on the given endpoints (else the config file's ``listen/endpoints``, else
tcp/127.0.0.1:7447), optionally connects to other routers, and runs until SIGINT or SIGTERM,
then closes the session and exits 0. A ``--zenoh-config`` file (TLS, ACL, auth) is applied first; the flags
override it.
"""
from __future__ import annotations

import argparse
import sys
import threading

import zenoh

from musclenet.protocol.runtime.stop_signals import on_stop_signal
from musclenet.protocol.session import DEFAULT_LISTEN as _DEFAULTS
from musclenet.protocol.session import (
    add_network_arguments,
    listen_endpoints,
    network_options,
    open_session,
)

DEFAULT_LISTEN = _DEFAULTS["router"][0]  # used when neither --listen nor the config file say


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The shared network flags, with mode fixed to router (the launcher passes --mode)."""
    add_network_arguments(parser)
    parser.set_defaults(mode="router")


def run(args: argparse.Namespace) -> int:
    """Route until SIGINT/SIGTERM; exit 0 after closing the session, 1 if it cannot open."""
    if args.mode != "router":
        print(f"musclenet router: error: --mode must be router, not {args.mode!r}",
              file=sys.stderr)
        return 2
    stop = threading.Event()
    received: list[str] = []

    def on_signal(name: str) -> None:
        received.append(name)
        stop.set()

    on_stop_signal(on_signal)
    opts = network_options(args)
    try:
        listen = ", ".join(listen_endpoints(opts))
        session = open_session(opts)
    except (zenoh.ZError, FileNotFoundError, ValueError) as e:
        print(f"musclenet router: error: cannot open a router on "
              f"{', '.join(args.listen) or 'its configured endpoints'}: {e}", file=sys.stderr)
        return 1
    try:
        connect = f", connecting to {', '.join(args.connect)}" if args.connect else ""
        print(f"router listening on {listen}{connect} "
              f"(zid {session.zid()})", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    print(f"router stopped ({received[0] if received else 'done'})", flush=True)
    return 0
