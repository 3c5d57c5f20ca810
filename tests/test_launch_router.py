"""`musclenet router`: a client session puts and receives through it; SIGTERM exits 0."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import time

import zenoh
from launch_helpers import PY, kill_all, wait_gone

from musclenet.protocol.runtime.children import free_port


def client_config(endpoint: str) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


def test_router_routes_and_stops_on_sigterm() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([PY, "-m", "musclenet.nodes.cli", "router", "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert router.stdout is not None
        line = router.stdout.readline()
        assert line.startswith(f"router listening on {endpoint}"), line
        zenoh.init_log_from_env_or("error")
        with zenoh.open(client_config(endpoint)) as a, zenoh.open(client_config(endpoint)) as b:
            sub = b.declare_subscriber("musclenet/test/router/ping", zenoh.handlers.FifoChannel(16))
            got = None
            deadline = time.monotonic() + 5
            while got is None and time.monotonic() < deadline:
                a.put("musclenet/test/router/ping", b"hello")  # until the route is in place
                time.sleep(0.05)
                got = sub.try_recv()
            assert got is not None and got.payload.to_bytes() == b"hello"
        t0 = time.monotonic()
        router.send_signal(signal.SIGTERM)
        out, _ = router.communicate(timeout=5)
        elapsed = time.monotonic() - t0
        assert router.returncode == 0, out
        assert elapsed < 2.0, f"router took {elapsed:.2f} s to stop"
        assert "router stopped (SIGTERM)" in out
    finally:
        router.kill()
        kill_all([router.pid])
        assert wait_gone([router.pid], 2.0) == []


def test_router_reports_a_busy_port() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([PY, "-m", "musclenet.nodes.cli", "router", "--listen",
                            f"tcp/127.0.0.1:{port}"], capture_output=True, text=True, timeout=20)
    assert r.returncode == 1 and "cannot open a router" in r.stderr
