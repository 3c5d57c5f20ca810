"""Throughput of `musclenet record`: publish a plant-like mix, see what it keeps without loss.

    uv run python tests/recorder_bench.py --ticks 5000 --hz 500      # paced: real-time load
    uv run python tests/recorder_bench.py --ticks 20000 --hz 0       # flood: as fast as possible

Per tick it publishes, for each of two limbs, one SensorFrame, one MuscleCommand and one
BaseReference (payloads pre-encoded so the publisher is not the bottleneck; congestion control
BLOCK), then SIGTERMs the recorder and reads its recorder_stats.json: messages received,
logged, seq gaps, and samples/s between the first and the last sample it took.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import recorder_fixtures as fx
import zenoh

from musclenet.protocol import codec
from musclenet.protocol.session import NetworkOptions, open_session

ROOT, ROBOT = "musclenet", "musashi"
LIMBS = ("left_arm", "right_arm")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--hz", type=float, default=500.0, help="tick rate (0: unpaced flood)")
    ap.add_argument("--no-3d", action="store_true")
    a = ap.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = Path(tempfile.mkdtemp(prefix="recbench-")) / "recording.rrd"
    session = open_session(NetworkOptions(connect=(f"tcp/127.0.0.1:{port}",)))
    info = codec.encode(fx.plant_info(LIMBS))
    q = session.declare_queryable(f"{ROOT}/{ROBOT}/plant/info", lambda q: q.reply(q.key_expr, info))
    cmd = [sys.executable, "-m", "musclenet.nodes.cli", "record", "--out", str(out),
           "--listen", f"tcp/127.0.0.1:{port}"] + (["--no-3d"] if a.no_3d else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, RERUN_ANALYTICS="0"))
    try:
        pubs = {(limb, st): session.declare_publisher(f"{ROOT}/{ROBOT}/{limb}/{st}",
                                                      congestion_control=zenoh.CongestionControl.BLOCK)
                for limb in LIMBS for st in ("sensors", "command", "base")}
        deadline = time.monotonic() + 30
        while not all(p.matching_status.matching for p in pubs.values()):
            if time.monotonic() > deadline:
                raise SystemExit("recorder did not subscribe")
            time.sleep(0.05)
        time.sleep(0.5)  # let it fetch PlantInfo
        payloads = [[(pubs[(limb, "sensors")], codec.encode(fx.frame(limb, k))),
                     (pubs[(limb, "command")], codec.encode(fx.command(limb, k))),
                     (pubs[(limb, "base")], codec.encode(fx.base(limb, k)))]
                    for k in range(a.ticks) for limb in LIMBS]
        t0 = time.monotonic()
        for i, batch in enumerate(payloads):
            for pub, data in batch:
                pub.put(data)
            if a.hz > 0 and i % len(LIMBS) == len(LIMBS) - 1:
                wait = t0 + (i // len(LIMBS) + 1) / a.hz - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
        pub_s = time.monotonic() - t0
        n = sum(len(b) for b in payloads)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        q.undeclare()
        session.close()
    stats = json.loads(out.with_name("recorder_stats.json").read_text())
    keys = [f"{ROOT}/{ROBOT}/{limb}/{st}" for limb in LIMBS for st in ("sensors", "command", "base")]
    received = sum(stats["streams"].get(k, {}).get("received", 0) for k in keys)
    logged = sum(stats["streams"].get(k, {}).get("logged", 0) for k in keys)
    gaps = sum(stats["streams"].get(k, {}).get("seq_missing", 0) for k in keys)
    print(json.dumps({"published": n, "publish_s": round(pub_s, 3), "publish_msg_per_s": round(n / pub_s),
                      "received": received, "logged": logged, "seq_missing": gaps,
                      "recorder_msg_per_s": stats["samples_per_s_first_to_last"],
                      "rc": proc.returncode, "rrd_bytes": out.stat().st_size}, indent=2))
    return 0 if received == n == logged and gaps == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
