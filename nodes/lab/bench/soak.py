"""``musclenet bench --soak SECONDS``: the realtime network under CPU load, for a long time.

What a user runs on a busy machine: the MuJoCo plant in ``realtime`` (the hub), both limbs,
the posture node and the recorder, an impact on alternate forearms every ``impact_every_s``
(sent to the plant up front, stamped in sim time), and ``burners`` processes that each spin
a core at normal priority beside them. After ``seconds`` of ticking, every node gets SIGINT,
as Ctrl-C would, and must exit 0 within the grace period.

Reported (JSON and a table): ticks against the wall time the plant spent ticking (a plant
that froze or fell behind for good has fewer), tick overruns, loop stalls, watchdog holds
and lost controllers (from the plant's events), the impacts applied, each process's
resident memory at the start and the end, CPU shares, and whether the stop was clean. The
freeze of issue 14 (a realtime plant parked for good in a timed queue wait) shows here as
ticks far below the wall time, a stall, and an unclean stop.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from musclenet.nodes.lab.bench.net import _spawn, _summary, cpu_seconds
from musclenet.protocol import keys
from musclenet.protocol.codec import encode
from musclenet.protocol.messages import DisturbanceRequest
from musclenet.protocol.runtime.children import free_port
from musclenet.protocol.runtime.priority import let_finish
from musclenet.protocol.session import NetworkOptions, open_session

LIMBS = ("left_arm", "right_arm")
CONTROL_HZ = 500.0
STOP_GRACE_S = 10.0
#: plant event kinds counted in the report (from its output: "[plant] warn: KIND: ...")
COUNTED_EVENTS = ("watchdog_hold", "controller_lost", "tick_overrun", "loop_stalled",
                  "run_continues", "node_down")


def rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` in MiB (0 if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    except (OSError, ValueError, IndexError):
        pass
    return 0.0


def _burner() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _send_impacts(hub: str, seconds: float, every_s: float) -> int:
    """Every impact of the run, sent at once (as a scenario does); returns how many."""
    reqs = [DisturbanceRequest(kind="impact", limb=LIMBS[k % 2], t_apply=round((k + 1) * every_s, 6),
                               id=f"soak-{k}") for k in range(int(seconds / every_s))]
    with open_session(NetworkOptions(listen=("tcp/127.0.0.1:0",), connect=(hub,))) as s:
        key = keys.key("musclenet", "musashi", keys.PLANT, keys.DISTURBANCE)
        pub = s.declare_publisher(key)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        for r in reqs:
            pub.put(encode(r))
        time.sleep(0.2)  # let them leave before the session closes
    return len(reqs)


def _count_events(lines: list[str]) -> dict[str, int]:
    """Plant events by kind in ``lines`` (those before the stop: a stop's own are not counted)."""
    counts = dict.fromkeys(COUNTED_EVENTS, 0)
    for line in lines:
        for kind in COUNTED_EVENTS:
            if f": {kind}: " in line:
                counts[kind] += 1
    return counts


def soak(seconds: float, burners: int, workdir: Path, impact_every_s: float = 1.7,
         recorder: bool = True, log=print, stop_grace_s: float = STOP_GRACE_S) -> dict:
    """Run the soak (see the module docstring); returns the report. Each process's output
    goes to ``workdir/NAME.log``; a process still running ``stop_grace_s`` after the SIGINT is
    killed (and the stop is not clean)."""
    workdir.mkdir(parents=True, exist_ok=True)
    hub = f"tcp/127.0.0.1:{free_port()}"
    peer = ["--listen", "tcp/127.0.0.1:0", "--connect", hub]
    names = [*LIMBS, "posture"] + (["recorder"] if recorder else [])
    plant = _spawn("plant", ["plant", "--listen", hub, "--clock", "realtime", "--wait-for", ",".join(names),
                             "--wait-timeout", "120"], wait_for="[plant] running")
    others = [_spawn(limb, ["limb", "--limb", limb, *peer]) for limb in LIMBS]
    others.append(_spawn("posture", ["posture", *peer]))
    if recorder:
        others.append(_spawn("recorder", ["record", "--out", str(workdir / "recording.rrd"), *peer]))
    procs = [plant, *others]
    load = [_burner() for _ in range(burners)]
    try:
        impacts = _send_impacts(hub, seconds, impact_every_s)
        if not plant.seen.wait(120):
            raise RuntimeError("the plant did not start ticking:\n" + "\n".join(plant.lines[-30:]))
        wall0 = time.monotonic()
        mem0 = {p.name: rss_mb(p.popen.pid) for p in procs}
        cpu0 = {p.name: cpu_seconds(p.popen.pid) for p in procs}
        log(f"soak: ticking; {seconds:g} s with {burners} CPU burner(s), {impacts} impacts")
        next_note = 60.0
        while (elapsed := time.monotonic() - wall0) < seconds:
            if plant.popen.poll() is not None:
                break
            if elapsed >= next_note:
                log(f"soak: {elapsed:.0f} / {seconds:g} s")
                next_note += 60.0
            time.sleep(min(1.0, seconds - elapsed))
        wall = time.monotonic() - wall0
        mem1 = {p.name: rss_mb(p.popen.pid) for p in procs}
        cpu1 = {p.name: cpu_seconds(p.popen.pid) for p in procs}
        t_stop = time.monotonic()
        lines_before_stop = len(plant.lines)
        for p in procs:
            if p.popen.poll() is None:
                let_finish(p.popen.pid)  # the recorder must get the CPU to stop
                p.popen.send_signal(signal.SIGINT)
        killed = []
        for p in procs:
            try:
                p.popen.wait(timeout=max(0.1, t_stop + stop_grace_s - time.monotonic()))
            except subprocess.TimeoutExpired:
                killed.append(p.name)
                p.popen.kill()
                p.popen.wait()
        stop_s = time.monotonic() - t_stop
    finally:
        for b in load:
            b.kill()
            b.wait()
        for p in procs:
            if p.popen.poll() is None:
                p.popen.kill()
                p.popen.wait()
    time.sleep(0.1)  # the output pumps catch the last lines
    for p in procs:
        (workdir / f"{p.name}.log").write_text("\n".join(p.lines) + "\n")
    summary = _summary(plant)
    ticks = int(summary.get("ticks", 0))
    ticking_s = float(summary.get("loop_wall_s", wall))  # the plant's own time spent ticking
    returncodes = {p.name: p.popen.returncode for p in procs}
    return {
        "seconds": round(wall, 2),
        "burners": burners,
        "control_hz": CONTROL_HZ,
        "ticks": ticks,
        "ticking_s": round(ticking_s, 2),
        "ticks_expected": int(ticking_s * CONTROL_HZ),
        "tick_ratio": round(ticks / max(1.0, ticking_s * CONTROL_HZ), 4),
        "tick_overruns": summary.get("tick_overruns"),
        "stalls": summary.get("stalls"),
        "tick_period_us": summary.get("tick_period_us"),
        "impacts_sent": impacts,
        "disturbances_applied": summary.get("disturbances"),
        "plant_events": _count_events(plant.lines[:lines_before_stop]),
        "memory_mb": {n: {"start": mem0[n], "end": mem1[n]} for n in mem0},
        "cpu_share": {n: round((cpu1[n] - cpu0[n]) / wall, 3) for n in cpu0},
        "returncodes": returncodes,
        "killed_after_grace": killed,
        "stop_s": round(stop_s, 2),
        "clean_stop": not killed and all(rc == 0 for rc in returncodes.values()),
        "workdir": str(workdir),
    }


def soak_table(r: dict) -> str:
    mem = ", ".join(f"{n} {m['start']:.0f}->{m['end']:.0f}" for n, m in r["memory_mb"].items())
    ev = r["plant_events"]
    return "\n".join([
        f"soak: {r['seconds']:.0f} s realtime with {r['burners']} CPU burner(s)",
        f"  ticks {r['ticks']} of {r['ticks_expected']} expected (ratio {r['tick_ratio']:.3f}); "
        f"overruns {r['tick_overruns']}, stalls {r['stalls']}, tick period {r['tick_period_us']} us",
        f"  impacts sent {r['impacts_sent']}, disturbances applied {r['disturbances_applied']}",
        f"  watchdog holds {ev['watchdog_hold']}, controllers lost {ev['controller_lost']}, "
        f"nodes down {ev['node_down']}",
        f"  memory MiB (start->end): {mem}",
        f"  cpu share: {json.dumps(r['cpu_share'])}",
        f"  stop: {'clean' if r['clean_stop'] else 'NOT clean'} in {r['stop_s']:.1f} s, "
        f"return codes {r['returncodes']}" + (f", killed {r['killed_after_grace']}" if r['killed_after_grace']
                                              else ""),
    ])
