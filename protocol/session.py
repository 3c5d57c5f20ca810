"""Joining the Zenoh network: the options every musclenet node takes, and opening a session.

Every node accepts the same flags (``add_network_arguments``) so a launch file can treat
them alike. Defaults are safe for one machine: peer mode, multicast scouting off, and no
endpoints (the caller or the launch file names loopback ones).
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import zenoh

from musclenet.protocol.keys import DEFAULT_ROBOT, DEFAULT_ROOT, validate_name
from musclenet.protocol.session_auth import explain_open_failure, insert_credentials

MODES = ("peer", "client", "router")
#: Where a node listens when neither a flag nor its config file says: loopback only, so no
#: node opens a port on the network unless told to (Zenoh's own default is every interface).
DEFAULT_LISTEN = {"peer": ("tcp/127.0.0.1:0",), "client": (), "router": ("tcp/127.0.0.1:7447",)}


@dataclass(frozen=True)
class NetworkOptions:
    """Where a node joins the network and under which names its keys live."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: Path | None = None
    root: str = DEFAULT_ROOT
    robot: str = DEFAULT_ROBOT
    lease_ms: int | None = None
    #: a file with one line ``user:password`` (Zenoh user/password authentication)
    credentials_file: Path | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        validate_name(self.root, "root")
        validate_name(self.robot, "robot")


def add_network_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the network flags shared by every node."""
    g = parser.add_argument_group("network (shared by every musclenet node)")
    g.add_argument("--mode", choices=MODES, default="peer",
                   help="Zenoh mode (default: peer; 'client' needs a router)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                   help="Zenoh JSON5 config file; the flags above override its values")
    g.add_argument("--root", default=DEFAULT_ROOT,
                   help=f"first key segment (default: {DEFAULT_ROOT})")
    g.add_argument("--robot", default=DEFAULT_ROBOT,
                   help=f"robot name, second key segment (default: {DEFAULT_ROBOT})")
    g.add_argument("--lease-ms", type=int, default=None, metavar="MS",
                   help="Zenoh lease: a frozen or unreachable peer counts as gone after it "
                        "(default: the config file's, else Zenoh's 10000)")
    g.add_argument("--zenoh-credentials", type=Path, default=None, metavar="FILE",
                   help="log in with the user name and password in FILE (one line "
                        "'user:password', as in the router's dictionary file)")


def network_options(args: argparse.Namespace) -> NetworkOptions:
    """Build ``NetworkOptions`` from parsed ``add_network_arguments`` flags."""
    return NetworkOptions(mode=args.mode, listen=tuple(args.listen), connect=tuple(args.connect),
                          config_file=args.zenoh_config, root=args.root, robot=args.robot,
                          lease_ms=getattr(args, "lease_ms", None),
                          credentials_file=getattr(args, "zenoh_credentials", None))


#: Transmission queue (batches) of the REAL_TIME priority. With Zenoh's default (2) a realtime
#: DROP put lost frames whenever a link's tx thread was late by more than ``wait_before_drop``
#: (1 ms; common on a shared 2-core machine); 16 absorbs those hiccups (the figures are in
#: docs/performance.md). A frozen subscriber still fills them, after which each put to it
#: waits at most ``wait_before_drop`` and drops.
REAL_TIME_TX_QUEUE = 16
_ZENOH_DEFAULT_TX_QUEUE = 2


def make_config(opts: NetworkOptions) -> zenoh.Config:
    """A Zenoh config: the file if given, then mode/endpoints, multicast scouting off, and
    ``REAL_TIME_TX_QUEUE`` unless the file chose another size."""
    if opts.config_file is not None:
        if not opts.config_file.is_file():
            raise FileNotFoundError(f"Zenoh config file not found: {opts.config_file}")
        config = zenoh.Config.from_file(str(opts.config_file))
    else:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("mode", json.dumps(opts.mode))
    if opts.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    elif not isinstance(json.loads(config.get_json("listen/endpoints")), list):
        # neither the flags nor the file chose: loopback, not Zenoh's "every interface"
        config.insert_json5("listen/endpoints", json.dumps(list(DEFAULT_LISTEN[opts.mode])))
    if opts.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    queue_key = "transport/link/tx/queue/size/real_time"
    if json.loads(config.get_json(queue_key)) == _ZENOH_DEFAULT_TX_QUEUE:
        config.insert_json5(queue_key, str(REAL_TIME_TX_QUEUE))
    if opts.lease_ms is not None:
        config.insert_json5("transport/link/tx/lease", str(int(opts.lease_ms)))
    if opts.credentials_file is not None:
        insert_credentials(config, opts.credentials_file)
    return config


def listen_endpoints(opts: NetworkOptions) -> list[str]:
    """The endpoints a session opened with ``opts`` listens on (flags, file, or default)."""
    return list(json.loads(make_config(opts).get_json("listen/endpoints")))


def open_session(opts: NetworkOptions) -> zenoh.Session:
    """Open a session; callers must close it (``with`` or ``try/finally``), or exit hangs.
    Raises ``SessionOpenError`` (a ``zenoh.ZError``) saying as whom and what answered."""
    zenoh.init_log_from_env_or("error")
    config = make_config(opts)
    try:
        return zenoh.open(config)
    except zenoh.ZError as e:
        raise explain_open_failure(config, e) from e
