"""`musclenet record` as a subprocess: publish known traffic, SIGTERM, check file and counters."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import recorder_fixtures as fx
import zenoh
from rerun.chunk import RrdReader
from zenoh.handlers import FifoChannel

from musclenet.protocol import codec
from musclenet.protocol.messages import NodeStatus
from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.session import NetworkOptions, open_session

ROOT, ROBOT = "musclenet", "musashi"
N_TICKS = 300
LIMBS = ("left_arm", "right_arm")


def rerun_binary() -> str:
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


@pytest.fixture
def peer() -> Iterator[tuple[zenoh.Session, int]]:
    """A port for the recorder to listen on, and a test session that connects to it."""
    port = free_port()
    session = open_session(NetworkOptions(connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        yield session, port
    finally:
        session.close()


def wait_for(pred, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_record_subprocess(tmp_path: Path, peer: tuple[zenoh.Session, int]) -> None:
    session, port = peer
    info_bytes = codec.encode(fx.plant_info(LIMBS))
    queryable = session.declare_queryable(f"{ROOT}/{ROBOT}/plant/info",
                                          lambda q: q.reply(q.key_expr, info_bytes))
    status = session.declare_subscriber(f"{ROOT}/{ROBOT}/recorder/status", FifoChannel(1000))
    out = tmp_path / "rec" / "recording.rrd"
    env = dict(os.environ, RERUN_ANALYTICS="0")
    proc = subprocess.Popen(
        [sys.executable, "-m", "musclenet.nodes.cli", "record", "--out", str(out),
         "--listen", f"tcp/127.0.0.1:{port}", "--info-wait", "10",
         "--fifo", "256"],  # smaller than the burst: backpressure must lose nothing
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        pubs = {
            (limb, stream): session.declare_publisher(f"{ROOT}/{ROBOT}/{limb}/{stream}",
                                                      congestion_control=zenoh.CongestionControl.BLOCK)
            for limb in LIMBS for stream in ("sensors", "command", "reflex", "base")
        }
        junk = session.declare_publisher(f"{ROOT}/{ROBOT}/plant/disturbance",
                                         congestion_control=zenoh.CongestionControl.BLOCK)
        wait_for(lambda: all(p.matching_status.matching for p in pubs.values()) and
                 junk.matching_status.matching, 30.0, "the recorder to subscribe")
        published: dict[str, int] = {}
        garbage: dict[str, int] = {}

        def put(limb: str, stream: str, payload: bytes, bad: bool = False) -> None:
            key = f"{ROOT}/{ROBOT}/{limb}/{stream}"
            pubs[(limb, stream)].put(payload)
            published[key] = published.get(key, 0) + 1
            if bad:
                garbage[key] = garbage.get(key, 0) + 1

        for seq in range(N_TICKS):
            for limb in LIMBS:
                put(limb, "sensors", codec.encode(fx.frame(limb, seq)))
                put(limb, "command", codec.encode(fx.command(limb, seq)))
                if seq % 10 == 0:
                    put(limb, "base", codec.encode(fx.base(limb, seq)))
                if seq % 50 == 25:
                    put(limb, "reflex", codec.encode(fx.reflex(limb, seq)))
            if seq % 60 == 30:
                put("left_arm", "sensors", fx.GARBAGE[seq % len(fx.GARBAGE)], bad=True)
        for g in fx.GARBAGE:
            junk.put(g)
        published[f"{ROOT}/{ROBOT}/plant/disturbance"] = len(fx.GARBAGE)
        garbage[f"{ROOT}/{ROBOT}/plant/disturbance"] = len(fx.GARBAGE)

        def recorder_received() -> float:
            best = 0.0
            while (s := status.try_recv()) is not None:
                best = max(best, codec.decode_as(s.payload.to_bytes(), NodeStatus).counters["received"])
            return best

        total = sum(published.values())
        seen = [0.0]
        wait_for(lambda: seen.append(max(seen[-1], recorder_received())) or seen[-1] >= total, 20.0,
                 "the recorder's status to count everything")
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        queryable.undeclare()
    print(stdout, stderr)
    assert proc.returncode == 0, stderr
    assert "stopped (SIGTERM)" in stdout
    assert "malformed" in stderr  # the rate-limited report

    verify = subprocess.run([rerun_binary(), "rrd", "verify", str(out)], capture_output=True, text=True,
                            timeout=60, env=env)
    assert verify.returncode == 0, verify.stdout + verify.stderr

    stats = json.loads((out.parent / "recorder_stats.json").read_text())
    for key, n in published.items():
        s = stats["streams"][key]
        assert s["received"] == n, (key, s)
        assert s["malformed"] == garbage.get(key, 0), (key, s)
        assert s["logged"] == n - garbage.get(key, 0), (key, s)
        assert s["seq_gaps"] == 0 and s["seq_missing"] == 0, (key, s)
    assert stats["plant_info"] is True

    entities: set[str] = set()
    for chunk in RrdReader(str(out)).stream().to_chunks():
        entities.add(str(chunk.entity_path))
    base = f"/{ROBOT}/left_arm"
    expected = [f"{base}/sensors/tension", f"{base}/sensors/delta_f", f"{base}/sensors/length/m9",
                f"{base}/sensors/joint_angle/E_p", f"{base}/command/ref_length/m10",
                f"{base}/base/ref_length/m9", f"{base}/params/c_prime", f"{base}/reflex",
                f"{base}/reflex/marker", f"/{ROBOT}/right_arm/sensors/tension", f"/{ROBOT}/plant/info",
                f"/{ROBOT}/alive/recorder/recorder", f"{base}/figure/length_mm", f"{base}/figure/ref_mm",
                f"{base}/figure/delta_f", f"{base}/figure/tension"]
    missing = [e for e in expected if e not in entities]
    assert not missing, (missing, sorted(entities))
    if stats["view_3d"]:  # the plant's MJCF is present and has the limbs' joints
        assert f"/{ROBOT}/arms/bodies/left_ulna" in entities and f"/{ROBOT}/arms/tendons" in entities
        assert f"/{ROBOT}/arms/bodies/left_ulna/left_forearm_geom" in entities
