"""``composed_rtf``: the bench's lockstep network composed into this one process.

MuJoCo plant + both limbs + posture + the recording, as ``lockstep_rtf``'s network but on a
``LocalBus`` (``nodes/launch/compose.py``), for ``duration_s`` of sim time. The figure is sim
seconds per wall second of the plant's tick loop; writing the recording afterwards
(``nodes/record/composed.py``) is reported beside it (``record_s``) and in
``rtf_with_recording`` (sim s per wall s of tick loop + recording).
"""
from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

from musclenet.nodes.launch.compose import run_composed
from musclenet.nodes.launch.config import LaunchConfig

_PLANT_SUMMARY = re.compile(r"^\[plant\] summary (.*)$", re.MULTILINE)


def composed_config(duration_s: float, recording: Path) -> LaunchConfig:
    """The bench network (no scenario: the plant is told the duration) as a launch config."""
    wait = "left_arm,right_arm,posture,recorder"
    return LaunchConfig.from_dict({"process": [
        {"name": "plant", "command": "plant",
         "args": ["--clock", "lockstep", "--duration", repr(duration_s), "--wait-for", wait]},
        {"name": "left_limb", "command": "limb", "args": ["--limb", "left_arm"]},
        {"name": "right_limb", "command": "limb", "args": ["--limb", "right_arm"]},
        {"name": "posture", "command": "posture"},
        {"name": "recorder", "command": "record", "args": ["--out", str(recording)]},
    ]}, source="<bench composed>")


def composed_run(duration_s: float, workdir: Path) -> dict:
    """One composed run; its RTF, CPU, tick phases and the recording's cost."""
    workdir.mkdir(parents=True, exist_ok=True)
    log_path = workdir / "composed.log"
    cpu0 = time.process_time()
    with log_path.open("w") as log:
        result = run_composed(composed_config(duration_s, workdir / "recording.rrd"), log)
    cpu = time.process_time() - cpu0
    if result.exit_code != 0:
        raise RuntimeError(f"the composed run failed ({result.reason}); see {log_path}")
    found = _PLANT_SUMMARY.findall(log_path.read_text())
    plant = json.loads(found[-1]) if found else {}
    sim = plant.get("sim_time_s", 0.0)
    loop = max(result.loop_wall_s, 1e-9)
    return {"rtf": round(sim / loop, 2), "ticks": result.ticks, "loop_wall_s": round(loop, 3),
            "loop_cpu_s": plant.get("loop_cpu_s"), "rtf_cpu": round(sim / plant["loop_cpu_s"], 2)
            if plant.get("loop_cpu_s") else None,
            "record_s": round(result.record_s, 3),
            "rtf_with_recording": round(sim / (loop + result.record_s), 2),
            "wall_s": round(result.wall_s, 3), "cpu_s": round(cpu, 3),
            "tick_period_us": plant.get("tick_period_us", {}),
            "tick_phase_us": plant.get("tick_phase_us", {}),
            "deadline_misses": plant.get("deadline_misses")}


def composed_bench(workdir: Path, repeat: int = 1, duration_s: float = 4.0,
                   plant_alone_s: float = 4.0) -> dict:
    """``musclenet bench --composed``: ``plant_alone_rtf`` and ``composed_rtf`` only, as the whole
    bench measures them, ``repeat`` times alternating (the machine's speed drifts: compare
    within one run), with the CPU per tick and the load average before each pair."""
    from musclenet.plant.musashi.bench import run_plant_alone  # MuJoCo import only here

    pairs = []
    for i in range(repeat):
        load = os.getloadavg()[0]
        alone = run_plant_alone(plant_alone_s)
        comp = composed_run(duration_s, workdir / f"composed-{i}")
        pairs.append({"load_avg": round(load, 2), "plant_alone_rtf": round(alone["rtf"], 2),
                      "plant_alone_cpu_us_per_tick": round(alone["cpu_us_per_tick"], 1),
                      "composed_rtf": comp["rtf"], "composed_rtf_cpu": comp["rtf_cpu"],
                      "composed_cpu_us_per_tick": round(comp["loop_cpu_s"] / comp["ticks"] * 1e6, 1),
                      "vs_plant_alone": round(comp["rtf"] / max(alone["rtf"], 1e-9), 3),
                      "rtf_with_recording": comp["rtf_with_recording"],
                      "tick_phase_p50_us": {k: v.get("p50") for k, v in comp["tick_phase_us"].items()}})
    return {"pairs": pairs, "duration_s": duration_s, "plant_alone_s": plant_alone_s}


def composed_table(result: dict) -> str:
    lines = [f"{'load':>6} {'plant alone':>12} {'composed':>9} {'ratio':>6} {'CPU us/tick':>12} "
             f"{'CPU-based':>10} {'+recording':>11}"]
    for p in result["pairs"]:
        lines.append(f"{p['load_avg']:6.1f} {p['plant_alone_rtf']:11.1f}x {p['composed_rtf']:8.2f}x "
                     f"{p['vs_plant_alone']:6.2f} {p['composed_cpu_us_per_tick']:12.0f} "
                     f"{p['composed_rtf_cpu']:9.2f}x {p['rtf_with_recording']:10.2f}x")
    return "\n".join(lines)
