"""Raw Zenoh round trip between two processes: the floor under every musclenet hop.

``python -m musclenet.nodes.lab.bench.rtt pong --listen tcp/127.0.0.1:P [--mode poll|callback]``
echoes every sample of ``bench/ping`` on ``bench/pong``; ``ping(...)`` (run by ``musclenet
bench``) sends ``n`` payloads of a given size and times each round trip.

Receive modes (both sides use the same one):

* ``poll``: ``FifoChannel`` + ``try_recv()`` spinning in the main thread. No thread hand-off,
  no wake-up: the floor for a Python process (it burns a core, so no node does this).
* ``callback``: a Zenoh callback puts the sample on a ``queue.Queue`` (as ``Inbox``) and the main
  thread blocks in ``get(timeout)``, what ``nodes/runtime.Inbox`` does (the nodes' side inputs).
* ``recv``: ``FifoChannel`` + blocking ``recv()`` in the main thread, what
  ``nodes/runtime.ChannelInbox`` does (the nodes' hot inputs: frames, lockstep commands).
"""
from __future__ import annotations

import argparse
import json
import queue
import sys
import time

import numpy as np
import zenoh
from zenoh.handlers import FifoChannel

from musclenet.protocol.session import NetworkOptions, open_session

PING, PONG = "musclenet/bench/ping", "musclenet/bench/pong"
MODES = ("poll", "callback", "recv")
SWITCH_INTERVAL_S = 0.0002  # as protocol/runtime/node.py


class _Rx:
    """One subscription read the way ``mode`` says; ``get()`` returns payload bytes."""

    def __init__(self, session: zenoh.Session, key: str, mode: str) -> None:
        self.mode = mode
        if mode == "callback":
            self.q: queue.Queue[bytes] = queue.Queue()
            self.sub = session.declare_subscriber(key, lambda s: self.q.put(s.payload.to_bytes()))
        else:
            self.sub = session.declare_subscriber(key, FifoChannel(1024))

    def get(self, timeout: float = 1.0) -> bytes | None:
        if self.mode == "callback":
            try:
                return self.q.get(timeout=timeout)
            except queue.Empty:
                return None
        if self.mode == "recv":
            return self.sub.recv().payload.to_bytes()
        deadline = time.monotonic() + timeout
        recv = self.sub.try_recv
        while True:
            s = recv()
            if s is not None:
                return s.payload.to_bytes()
            if time.monotonic() > deadline:
                return None


def _publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     priority=zenoh.Priority.REAL_TIME, express=True)


def pong(opts: NetworkOptions, mode: str, duration: float) -> int:
    """Echo ``PING`` on ``PONG`` until ``duration`` s pass or an empty payload arrives."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    with open_session(opts) as session:
        pub = _publisher(session, PONG)
        rx = _Rx(session, PING, mode)
        print("pong ready", flush=True)
        end = time.monotonic() + duration
        while time.monotonic() < end:
            data = rx.get(timeout=0.5) if mode != "recv" else rx.get()
            if data is None:
                continue
            if data == b"":
                break
            pub.put(data)
        rx.sub.undeclare()
        pub.undeclare()
    return 0


def ping(opts: NetworkOptions, size: int, n: int, mode: str, warmup: int = 200,
         timeout: float = 30.0, pace_s: float = 0.0) -> np.ndarray:
    """Round-trip times in µs of ``n`` pings of ``size`` bytes (after ``warmup`` unmeasured).

    ``pace_s`` > 0 sleeps that long before each ping, as a control loop does between ticks:
    both processes are then idle when a ping arrives, and every hop pays a wake-up.
    """
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    payload = bytes(size)
    rtts = np.empty(n)
    with open_session(opts) as session:
        pub = _publisher(session, PING)
        rx = _Rx(session, PONG, mode)
        deadline = time.monotonic() + timeout
        while not pub.matching_status.matching:  # the pong side is subscribed
            if time.monotonic() > deadline:
                raise TimeoutError("no pong subscriber")
            time.sleep(0.01)
        # the first answer also proves the pong's publisher reached us
        while True:
            pub.put(payload)
            if rx.get(timeout=0.2) is not None:
                break
            if time.monotonic() > deadline:
                raise TimeoutError("no pong answer")
        for i in range(warmup + n):
            if pace_s > 0:
                time.sleep(pace_s)
            t0 = time.perf_counter_ns()
            pub.put(payload)
            if rx.get(timeout=2.0) is None:
                raise TimeoutError(f"pong {i} lost")
            if i >= warmup:
                rtts[i - warmup] = (time.perf_counter_ns() - t0) / 1e3
        pub.put(b"")  # tell the pong to stop
        time.sleep(0.05)
        rx.sub.undeclare()
        pub.undeclare()
    return rtts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m musclenet.nodes.lab.bench.rtt")
    ap.add_argument("role", choices=("pong", "ping"))
    ap.add_argument("--mode", choices=MODES, default="poll")
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--size", type=int, default=400)
    ap.add_argument("-n", type=int, default=5000)
    a = ap.parse_args(argv)
    opts = NetworkOptions(listen=tuple(a.listen), connect=tuple(a.connect))
    if a.role == "pong":
        return pong(opts, a.mode, a.duration)
    r = ping(opts, a.size, a.n, a.mode)
    print(json.dumps({q: round(float(np.percentile(r, p)), 1)
                      for q, p in (("p50", 50), ("p99", 99), ("p999", 99.9))}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
