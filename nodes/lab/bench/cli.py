"""``musclenet bench --out FILE.json``: the reflex loop measured against the physical limit.

One command, one run, on this machine:

* ``zenoh_rtt_us``: raw Zenoh ping-pong between two processes with a sensor frame's payload
  size (``nodes/lab/bench/rtt.py``): ``poll`` (busy ``try_recv``, the floor) is the headline,
  ``callback`` (callback -> queue -> blocked main thread: the nodes' side inputs) and ``recv``
  (blocking ``FifoChannel.recv``: their hot inputs) are listed beside it, and ``recv_paced``:
  ``recv`` with a 2 ms sleep before each ping, the floor of a loop that idles between ticks.
* ``reflex_latency_us`` / ``command_latency_us``: realtime plant (``SyntheticDriver``: a one-
  tick tension jump on one muscle per limb every ``jump_every`` ticks), both limb processes
  and the recorder. The plant's ``--latency-log`` gives, per command it took, the frame's
  publish stamp (echoed as ``frame_stamp_ns``) and the time its main loop took the command;
  a command whose ``n_active`` rose carries a new reflex.
* ``lockstep_rtf``: MuJoCo plant + 2 limbs + posture + recorder in lockstep, simulated s per
  wall s of the plant's tick loop; ``plant_alone_rtf``: the MuJoCo driver alone;
  ``composed_rtf``: the same nodes composed in this process (``composed.py``), from the same run.
* ``recorder``: per stream, messages published vs received by the recorder, and its CPU share.
* ``scaling``: synthetic plant + N limbs (recorder off), lockstep tick rate and realtime
  reflex latency, for 2/4/8/16 limbs of 10 muscles and 2 limbs of 10/20/40 muscles.
* ``meta``: machine, versions, rates, settings.

``--quick`` runs a tiny version (seconds, not minutes) with the same JSON shape (tests).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import numpy as np

from musclenet.nodes.lab.bench.net import NetSpec, run_network
from musclenet.nodes.lab.bench.rtt import ping
from musclenet.plant.drivers.synthetic import limb_names
from musclenet.protocol.codec import encode
from musclenet.protocol.messages import SensorFrame
from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.session import NetworkOptions

PCTS = (("p50", 50.0), ("p99", 99.0), ("p999", 99.9))
DT_LOOSE = 0.004  # s: 2 ticks at 500 Hz, so a muscle is free again well before its next jump
PACE_S = 0.002  # s: the control period; the paced ping-pong waits this long before each ping


def pcts(values_us: np.ndarray) -> dict:
    v = np.asarray(values_us, dtype=np.float64)
    out = {q: (round(float(np.percentile(v, p)), 1) if v.size else float("nan")) for q, p in PCTS}
    out["n"] = int(v.size)
    return out


def frame_size(n_muscles: int = 10, n_joints: int = 5) -> int:
    """Bytes of one encoded SensorFrame of the Musashi arm (10 muscles, 5 joints)."""
    z = np.zeros(n_muscles)
    return len(encode(SensorFrame(limb="right_arm", seq=123456, t=246.912, stamp_ns=time.time_ns(),
                                  tension=z, length=z, joint_angle=np.zeros(n_joints), ref_length=z,
                                  base_seq=123450)))


# -- raw Zenoh ---------------------------------------------------------------------------
def zenoh_rtt(size: int, n: int, mode: str, pace_s: float = 0.0) -> dict:
    port = free_port()
    pong = subprocess.Popen([sys.executable, "-m", "musclenet.nodes.lab.bench.rtt", "pong", "--mode", mode,
                             "--listen", f"tcp/127.0.0.1:{port}", "--duration", "120"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert pong.stdout is not None
        pong.stdout.readline()  # "pong ready"
        rtts = ping(NetworkOptions(listen=("tcp/127.0.0.1:0",), connect=(f"tcp/127.0.0.1:{port}",)),
                    size, n, mode, pace_s=pace_s)
    finally:
        try:
            pong.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pong.kill()
            pong.wait()
    return pcts(rtts)


# -- latency log analysis ----------------------------------------------------------------
def latencies(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(reflex, ordinary) latencies in µs from a plant ``--latency-log`` file."""
    d = np.load(path)
    lat = (d["take_ns"] - d["frame_stamp_ns"]) / 1e3
    reflex = np.zeros(lat.shape, dtype=bool)
    for limb in np.unique(d["limb"]):
        idx = np.flatnonzero(d["limb"] == limb)
        n_active = d["n_active"][idx]
        prev = np.concatenate(([0], n_active[:-1]))
        reflex[idx] = n_active > prev
    return lat[reflex], lat[~reflex]


def realtime_run(limbs: int, muscles: int, seconds: float, jump_every: int, recorder: bool,
                 workdir: Path) -> dict:
    spec = NetSpec(driver="synthetic", clock="realtime", duration_s=seconds, limbs=limb_names(limbs),
                   sets=(f"limbs={limbs}", f"muscles={muscles}", f"jump_every={jump_every}"),
                   recorder=recorder, latency_log=True, limb_args=("--dt-loose", str(DT_LOOSE)))
    res = run_network(spec, workdir)
    reflex, ordinary = latencies(res["latency_file"])
    ticks = res["plant"]["ticks"]
    res["reflex_latency_us"] = pcts(reflex)
    res["command_latency_us"] = pcts(ordinary)
    res["reflexes_expected"] = limbs * ((ticks - 1) // jump_every)
    res["reflexes_triggered"] = int(sum(lb.get("triggers", 0) for lb in res["limbs"].values()))
    res["frames_skipped"] = int(sum(lb.get("skipped", 0) for lb in res["limbs"].values()))
    return res


def lockstep_run(spec: NetSpec, workdir: Path) -> dict:
    res = run_network(spec, workdir)
    p = res["plant"]
    res["rtf"] = round(p["sim_time_s"] / p["loop_wall_s"], 3) if p.get("loop_wall_s") else float("nan")
    res["ticks_per_s"] = round(p["ticks"] / p["loop_wall_s"], 1) if p.get("loop_wall_s") else float("nan")
    return res


def recorder_report(res: dict, n_limbs_posture: tuple[str, ...] = ()) -> dict:
    """Published vs received per stream whose publish count is known exactly."""
    stats = res.get("recorder_stats", {}).get("streams", {})
    ticks = res["plant"]["ticks"]
    root = "musclenet/musashi"
    streams = {}
    for limb, summ in res["limbs"].items():
        streams[f"{root}/{limb}/sensors"] = ticks
        streams[f"{root}/{limb}/command"] = summ.get("commands", 0)
        streams[f"{root}/{limb}/reflex"] = summ.get("triggers", 0)
    for limb in n_limbs_posture:
        streams[f"{root}/{limb}/base"] = len(range(0, ticks, 10))
    out = {k: {"published": int(n), "received": int(stats.get(k, {}).get("received", 0))}
           for k, n in streams.items()}
    drops = sum(max(0, v["published"] - v["received"]) for v in out.values())
    totals = res.get("recorder_stats", {}).get("totals", {})
    return {"streams": out, "drops": int(drops), "received_all": int(totals.get("received", 0)),
            "seq_missing": int(totals.get("seq_missing", 0)), "malformed": int(totals.get("malformed", 0)),
            "cpu_share": res["cpu_share"].get("recorder", float("nan"))}


def meta(settings: dict) -> dict:
    model = ""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), "")
    except OSError:
        pass
    vers = {}
    for pkg in ("musclenet", "eclipse-zenoh", "mujoco", "rerun-sdk", "numpy", "msgpack"):
        try:
            vers[pkg] = version(pkg)
        except Exception:  # noqa: BLE001 - a missing package is just not listed
            vers[pkg] = None
    return {"host": socket.gethostname(), "cores": os.cpu_count(), "cpu_model": model,
            "load_avg_at_end": list(os.getloadavg()), "python": platform.python_version(),
            "platform": platform.platform(), "versions": vers, "control_hz": 500.0, "physics_hz": 1000.0,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **settings}


# -- the whole bench ---------------------------------------------------------------------
def bench(quick: bool, workdir: Path, log=print) -> dict:
    q = quick
    cfg = {
        "rtt_n": 200 if q else 10000,
        "rtt_paced_n": 100 if q else 3000,
        "realtime_s": 1.0 if q else 12.0,
        "jump_every": 5,
        "lockstep_s": 0.2 if q else 4.0,
        "plant_alone_s": 0.5 if q else 10.0,
        "scaling_limbs": (2,) if q else (2, 4, 8, 16),
        "scaling_muscles": () if q else (10, 20, 40),
        "scaling_lockstep_s": 0.2 if q else 1.0,
        "scaling_realtime_s": 0.6 if q else 2.0,
        "scaling_jump_every": 10,
        "dt_loose_s": DT_LOOSE,
        "quick": q,
    }
    out: dict = {}
    t_start = time.monotonic()
    load_at_start = list(os.getloadavg())
    size = frame_size()
    log(f"bench: raw Zenoh RTT, {size}-byte payload ...")
    rtt_modes = {m: zenoh_rtt(size, cfg["rtt_n"], m) for m in ("poll", "callback", "recv")}
    paced = zenoh_rtt(size, cfg["rtt_paced_n"], "recv", pace_s=PACE_S)
    out["zenoh_rtt_us"] = {**rtt_modes["poll"], "mode": "poll", "payload_bytes": size,
                           "callback": rtt_modes["callback"], "recv": rtt_modes["recv"],
                           "recv_paced": {**paced, "pace_s": PACE_S}}

    log("bench: realtime reflex latency (synthetic plant, 2 limbs, recorder) ...")
    rt = realtime_run(2, 10, cfg["realtime_s"], cfg["jump_every"], True, workdir / "realtime")
    out["reflex_latency_us"] = {**rt["reflex_latency_us"], "expected": rt["reflexes_expected"],
                                "triggered": rt["reflexes_triggered"]}
    out["command_latency_us"] = rt["command_latency_us"]

    log("bench: lockstep, MuJoCo plant + 2 limbs + posture + recorder ...")
    ls = lockstep_run(NetSpec(driver="mujoco", clock="lockstep", duration_s=cfg["lockstep_s"],
                              posture=True, recorder=True), workdir / "lockstep")
    out["lockstep_rtf"] = ls["rtf"]
    out["lockstep"] = {"rtf": ls["rtf"], "ticks": ls["plant"]["ticks"],
                       "tick_period_us": ls["plant"].get("tick_period_us", {}),
                       "tick_phase_us": ls["plant"].get("tick_phase_us", {}),
                       "deadline_misses": ls["plant"]["deadline_misses"], "cpu_share": ls["cpu_share"]}
    log("bench: plant alone, then the lockstep network composed in this process ...")
    from musclenet.nodes.lab.bench.composed import composed_run  # MuJoCo import only here
    from musclenet.plant.musashi.bench import run_plant_alone
    alone = run_plant_alone(cfg["plant_alone_s"])
    out["plant_alone_rtf"] = round(alone["rtf"], 2)
    composed = composed_run(cfg["lockstep_s"], workdir / "composed")
    out["composed_rtf"] = composed["rtf"]
    out["composed"] = {**composed, "vs_plant_alone": round(composed["rtf"] / max(alone["rtf"], 1e-9), 3),
                       "plant_alone_rtf_cpu": round(alone["rtf_cpu"], 2)}

    out["recorder"] = {"lockstep": recorder_report(ls, ("left_arm", "right_arm")),
                       "realtime": recorder_report(rt)}
    out["recorder"]["drops"] = out["recorder"]["lockstep"]["drops"] + out["recorder"]["realtime"]["drops"]
    out["realtime"] = {"cpu_share": rt["cpu_share"], "frames_skipped": rt["frames_skipped"],
                       "deadline_ticks": rt["plant"]["ticks"],
                       "tick_period_us": rt["plant"].get("tick_period_us", {})}

    scaling = []
    configs = [(n, 10) for n in cfg["scaling_limbs"]] + [(2, m) for m in cfg["scaling_muscles"] if m != 10
                                                         or 2 not in cfg["scaling_limbs"]]
    for n, m in configs:
        log(f"bench: scaling {n} limbs x {m} muscles ...")
        sets = (f"limbs={n}", f"muscles={m}", f"jump_every={cfg['scaling_jump_every']}")
        lk = lockstep_run(NetSpec(driver="synthetic", clock="lockstep", duration_s=cfg["scaling_lockstep_s"],
                                  limbs=limb_names(n), sets=sets), workdir / f"scale-{n}x{m}-lockstep")
        rr_ = realtime_run(n, m, cfg["scaling_realtime_s"], cfg["scaling_jump_every"], False,
                           workdir / f"scale-{n}x{m}-realtime")
        scaling.append({"limbs": n, "muscles": m, "lockstep_ticks_per_s": lk["ticks_per_s"],
                        "lockstep_rtf": lk["rtf"],
                        "lockstep_tick_p50_us": lk["plant"].get("tick_period_us", {}).get("p50"),
                        "reflex_latency_p99_us": rr_["reflex_latency_us"]["p99"],
                        "reflex_latency_p50_us": rr_["reflex_latency_us"]["p50"],
                        "reflexes": rr_["reflex_latency_us"]["n"],
                        "command_latency_p99_us": rr_["command_latency_us"]["p99"],
                        "frames_skipped": rr_["frames_skipped"]})
    out["scaling"] = scaling
    cfg["bench_wall_s"] = round(time.monotonic() - t_start, 1)
    out["meta"] = {**meta(cfg), "load_avg_at_start": load_at_start}
    return out


def table(r: dict) -> str:
    def p(d: dict) -> str:
        return f"p50 {d['p50']:>8.1f}  p99 {d['p99']:>8.1f}  p99.9 {d['p999']:>8.1f}  (n={d.get('n', '-')})"

    rtt = r["zenoh_rtt_us"]
    lines = [
        f"{'zenoh RTT, poll (floor), µs':<36} {p(rtt)}",
        f"{'zenoh RTT, callback->queue, µs':<36} {p(rtt['callback'])}",
        f"{'zenoh RTT, blocking recv, µs':<36} {p(rtt['recv'])}",
        f"{'zenoh RTT, recv, paced at 2 ms, µs':<36} {p(rtt['recv_paced'])}",
        f"{'reflex latency (realtime), µs':<36} {p(r['reflex_latency_us'])}",
        f"{'command latency (realtime), µs':<36} {p(r['command_latency_us'])}",
        f"{'lockstep RTF (full network)':<36} {r['lockstep_rtf']:.2f}x  tick p50 "
        f"{r['lockstep']['tick_period_us'].get('p50', float('nan')):.0f} µs ("
        + ", ".join(f"{k} {v['p50']:.0f}" for k, v in r["lockstep"].get("tick_phase_us", {}).items())
        + ")",
        f"{'plant alone RTF':<36} {r['plant_alone_rtf']:.1f}x",
        f"{'composed RTF (one process)':<36} {r['composed_rtf']:.1f}x  ({r['composed']['vs_plant_alone']:.2f}"
        f" x plant alone; tick p50 {r['composed']['tick_period_us'].get('p50', float('nan')):.0f} µs; "
        f"recording written after: {r['composed']['record_s']:.2f} s, "
        f"{r['composed']['rtf_with_recording']:.1f}x with it)",
        f"{'recorder drops (lockstep+realtime)':<36} {r['recorder']['drops']}  CPU share lockstep "
        f"{r['recorder']['lockstep']['cpu_share']:.2f}, "
        f"realtime {r['recorder']['realtime']['cpu_share']:.2f}",
        "",
        f"{'limbs':>5} {'muscles':>7} {'lockstep ticks/s':>16} {'RTF':>6} {'reflex p50 µs':>13} "
        f"{'reflex p99 µs':>13} {'skipped':>7}",
    ]
    for s in r["scaling"]:
        lines.append(f"{s['limbs']:>5} {s['muscles']:>7} {s['lockstep_ticks_per_s']:>16.0f} "
                     f"{s['lockstep_rtf']:>6.2f} {s['reflex_latency_p50_us']:>13.1f} "
                     f"{s['reflex_latency_p99_us']:>13.1f} {s['frames_skipped']:>7}")
    m = r["meta"]
    lines.append(f"\n{m['cores']} cores, {m['cpu_model']}, load {m['load_avg_at_start'][0]:.1f} at start, "
                 f"{m['load_avg_at_end'][0]:.1f} at the end (1-min averages); "
                 f"bench took {m['bench_wall_s']} s")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None,
                        help="JSON results (default bench.json, or soak.json with --soak)")
    parser.add_argument("--quick", action="store_true", help="a tiny run with the same JSON shape (tests)")
    parser.add_argument("--composed", type=int, default=None, metavar="N",
                        help="instead: only plant_alone_rtf and composed_rtf, N pairs alternating "
                             "(~15 s each; --out defaults to composed.json)")
    parser.add_argument("--workdir", type=Path, default=None,
                        help="where the runs' logs/recordings go (default: a temporary directory)")
    parser.add_argument("--soak", type=float, default=None, metavar="SECONDS",
                        help="instead: run the realtime network this long with CPU burners beside "
                             "it and report ticks vs wall time, stalls, watchdog holds, memory and "
                             "the stop (nodes/lab/bench/soak.py); --out defaults to soak.json")
    parser.add_argument("--burners", type=int, default=os.cpu_count() or 2,
                        help="with --soak: processes that each spin a core (default: one per core)")


def run(args: argparse.Namespace) -> int:
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="musclenet-bench-"))
    if args.soak is not None:
        return run_soak(args, workdir)
    if args.composed is not None:
        from musclenet.nodes.lab.bench.composed import composed_bench, composed_table

        if args.composed < 1:
            print("musclenet bench: error: --composed must be at least 1", file=sys.stderr)
            return 2
        q = args.quick
        result = composed_bench(workdir, args.composed, 0.2 if q else 4.0, 0.5 if q else 4.0)
        _write(result, args.out or Path("composed.json"), composed_table, workdir)
        return 0
    result = bench(args.quick, workdir, log=lambda s: print(s, flush=True))
    _write(result, args.out or Path("bench.json"), table, workdir)
    return 0


def _write(result: dict, out: Path, as_table: Callable[[dict], str], workdir: Path) -> None:
    """``result`` as JSON into ``out`` (its folder made), then printed as a table, and where it is."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(as_table(result))
    print(f"\nwritten {out} (runs in {workdir})")


def run_soak(args: argparse.Namespace, workdir: Path) -> int:
    """``--soak``: exit 0 when the network kept time and stopped cleanly, 1 otherwise."""
    from musclenet.nodes.lab.bench.soak import soak, soak_table

    result = soak(args.soak, args.burners, workdir, log=lambda s: print(s, flush=True))
    _write(result, args.out or Path("soak.json"), soak_table, workdir)
    kept_time = result["tick_ratio"] >= 0.95 and not result["stalls"]
    return 0 if kept_time and result["clean_stop"] else 1
