"""A fixed-seed run of the MuJoCo driver, saved, to prove a code change kept its numbers.

``uv run python -m musclenet.plant.musashi.fingerprint run OUT.npz [key=value ...]`` drives the
driver for 5.5 s of simulated time (2,750 ticks at 500 Hz) with a slow sinusoidal command on
every muscle and every disturbance kind in turn (impacts, a drop, a fixed upper arm, a
release, a dumbbell), and saves per tick what the driver returned and its state: ``qpos``,
``qvel``, true tensions ``f``, wire lengths ``w``, the sensor readings, the applied
references, and the body poses every 50 ticks. ``key=value`` are driver options.
``... compare A.npz B.npz`` prints per array "identical" or the largest absolute difference
and exits 0 only if the two runs are bit for bit the same.

How the per-tick speed-ups of docs/performance.md were checked: run before, run after, compare.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from musclenet.plant.driver import Disturbance
from musclenet.plant.musashi.config import config_from_options
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

TICKS = 2750
#: tick -> the disturbance applied just before it
EVENTS: dict[int, Disturbance] = {
    250: Disturbance("impact", "left_arm", {"peak_force": 120.0, "duration": 0.03}),
    500: Disturbance("drop", "right_arm", {}),
    1000: Disturbance("fix_upper_arm", "left_arm", {}),
    1250: Disturbance("impact", "left_arm", {"peak_force": 80.0, "duration": 0.01}),
    1500: Disturbance("release", "", {}),
    1750: Disturbance("dumbbell", "", {"mass": 4.0}),
    2250: Disturbance("release", "", {}),
}
KEYS = ("qpos", "qvel", "f", "w", "tension", "length", "angle", "ref", "poses")


def record(options: dict[str, str] | None = None, ticks: int = TICKS) -> dict[str, np.ndarray]:
    """The run's arrays (see the module docstring), ``ticks`` ticks long."""
    drv = MujocoDriver(config_from_options(options or {}))
    drv.configure()
    drv.activate()
    assert drv.d is not None
    limbs = [lb.name for lb in drv.describe().limbs]
    refs0 = {limb: drv.references(limb) for limb in limbs}
    dt = 1.0 / drv.cfg.control_hz
    rows: dict[str, list[np.ndarray]] = {k: [] for k in KEYS}
    for i in range(ticks):
        if i in EVENTS:
            drv.disturb(EVENTS[i])
        t = (i + 1) * dt
        s = np.sin(2 * np.pi * 1.5 * t)
        ref = drv.write(t, dt, {lb: r + 0.004 * s * np.linspace(-1, 1, len(r)) for lb, r in refs0.items()})
        state = drv.read(t, dt)
        rows["qpos"].append(drv.d.qpos.copy())
        rows["qvel"].append(drv.d.qvel.copy())
        rows["f"].append(drv.f.copy())
        rows["w"].append(drv.motors.w.copy())
        rows["ref"].append(np.concatenate([ref[lb] for lb in limbs]))
        for key, name in (("tension", "tension"), ("length", "length"), ("angle", "joint_angle")):
            rows[key].append(np.concatenate([getattr(state[lb], name) for lb in limbs]))
        if i % 50 == 0:
            rows["poses"].append(np.asarray(drv.body_poses().pos).copy())
    return {k: np.array(v) for k, v in rows.items()}


def compare(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[bool, list[str]]:
    """(bit-identical?, one line per array: "identical" or its largest absolute difference)."""
    same, lines = True, []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if x is None or y is None or x.shape != y.shape:
            same = False
            lines.append(f"{key:8s} only in one run or shapes differ")
        elif np.array_equal(x, y):
            lines.append(f"{key:8s} identical")
        else:
            same = False
            lines.append(f"{key:8s} max abs difference {float(np.max(np.abs(x - y))):.3e}")
    return same, lines


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) >= 2 and args[0] == "run" and all("=" in a for a in args[2:]):
        np.savez(args[1], **record(dict(a.split("=", 1) for a in args[2:])))
        print(f"fingerprint: {TICKS} ticks -> {args[1]}")
        return 0
    if len(args) == 3 and args[0] == "compare":
        runs = [dict(np.load(Path(p))) for p in args[1:]]
        same, lines = compare(*runs)
        print("\n".join(lines))
        print("BIT-IDENTICAL" if same else "DIFFERENT")
        return 0 if same else 1
    print(__doc__.strip().splitlines()[0] + "\nusage: fingerprint run OUT.npz [key=value ...] | "
          "fingerprint compare A.npz B.npz", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
