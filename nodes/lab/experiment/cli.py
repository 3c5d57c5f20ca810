"""``musclenet experiment NAME|all --out DIR``: rerun the paper's experiments in simulation.

Each condition runs the real process network of ``deploy/local.toml`` (plant in lockstep,
both limb processes, posture, recorder, scenario) with a generated scenario, then metrics
(``exp_metrics.py``) are computed from the run's trace. Writes into DIR: per condition
``<exp>/<cond>/`` (recording.rrd, trace.npz, scenario.json, launch.log), ``<exp>.png``
figures, ``results.md`` (ours next to the paper's) and ``results.json``.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.experiment import metrics as exp_metrics
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, PAPER_LIMB, Condition, Experiment
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.demo import default_deploy_dir
from musclenet.nodes.launch.supervisor import Supervisor
from musclenet.nodes.limb.arc_options import limb_flags
from musclenet.nodes.scenario.trace import load
from musclenet.protocol.messages import PlantInfo

WAIT_FOR = "left_arm,right_arm,posture,recorder,scenario"


def limb_args(cond: Condition, limb: str) -> tuple[str, ...]:
    args: list[str] = ["--limb", limb]
    if cond.reflex is None:
        return (*args, "--no-reflex")
    return (*args, *limb_flags(cond.reflex))


def plant_options(params: dict[str, float], posture: dict[str, list[float]],
                  physical: list[str]) -> list[str]:
    """``--set`` options shared by the plant and the posture node's model of it."""
    opts = list(physical)
    for limb, angles in posture.items():
        opts.append(f"posture_{limb}=" + ",".join(repr(float(a)) for a in angles))
    return opts


def condition_config(base: LaunchConfig, exp: Experiment, cond: Condition, params: dict[str, float],
                     built: dict[str, Any], run_dir: Path, seed: int, physical: list[str]) -> LaunchConfig:
    sets = plant_options(params, built["posture"], physical)
    rates = ["--control-hz", repr(params["control_hz"]), "--physics-hz", repr(params["physics_hz"])]
    plant = ["--clock", "lockstep", "--wait-for", WAIT_FOR, "--seed", str(seed), *rates]
    for s in sets:
        plant += ["--set", s]
    posture: list[str] = []
    for s in sets:
        posture += ["--model-set", s]
    posture += ["--model-set", f"control_hz={params['control_hz']!r}",
                "--model-set", f"physics_hz={params['physics_hz']!r}"]
    config = base.replace_process("plant", args=tuple(plant))
    config = config.replace_process("left_limb", args=limb_args(cond, "left_arm"))
    config = config.replace_process("right_limb", args=limb_args(cond, "right_arm"))
    config = config.replace_process("posture", args=tuple(posture))
    config = config.replace_process("recorder", args=("--out", str(run_dir / "recording.rrd")))
    return config.replace_process("scenario", args=(str(run_dir / "scenario.json"), "--out", str(run_dir)))


def first_event_time(exp: Experiment, built: dict[str, Any], params: dict[str, float]) -> float:
    """When the measured part starts: first impact/drop, or the start of the lift."""
    if exp.name == "lift":
        return params["settle"]
    times = [d["t"] for d in built["scenario"].get("disturbance", []) if d["kind"] in ("impact", "drop")]
    return min(times)


def run_condition(exp: Experiment, cond: Condition, params: dict[str, float], limb: str, out: Path,
                  seed: int, base: LaunchConfig, physical: list[str]) -> dict[str, Any]:
    run_dir = (out / exp.name / cond.name).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    built = exp.build(params, limb)
    (run_dir / "scenario.json").write_text(json.dumps(built["scenario"], indent=1))
    config = condition_config(base, exp, cond, params, built, run_dir, seed, physical)
    with (run_dir / "launch.log").open("w") as log:
        result = Supervisor(config, port=0, out=log, handle_signals=False).run()
    if result.exit_code != 0:
        raise RuntimeError(f"{exp.name}/{cond.name}: the launch failed ({result.reason}); "
                           f"see {run_dir / 'launch.log'}")
    by_limb, events = load(run_dir)
    info = _plant_info(physical)
    arr = dict(by_limb[limb])
    arr["limb"] = limb  # type: ignore[assignment]
    t_first = first_event_time(exp, built, params)
    metrics = exp_metrics.METRICS[exp.name](arr, events, info.limb(limb), t_first, built["duration"])
    metrics["ticks"] = int(len(arr["t"]))
    return metrics


def _plant_info(physical: list[str]) -> PlantInfo:
    """The description the plant served (same driver options, built locally)."""
    from musclenet.plant.musashi.mujoco_driver import MujocoDriver
    from musclenet.plant.registry import parse_sets as parse_driver_sets

    desc = MujocoDriver.from_options(parse_driver_sets(physical)).describe()
    return PlantInfo(robot=desc.robot, limbs=desc.limbs, control_hz=desc.control_hz,
                     physics_hz=desc.physics_hz)


def parse_sets(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set expects key=value, got {item!r}")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--set {key}: {value!r} is not a number") from None
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=[*EXPERIMENTS, "all"], help="experiment to run, or all")
    parser.add_argument("--out", type=Path, default=Path("runs/experiments"), help="output directory")
    parser.add_argument("--limb", choices=["left_arm", "right_arm"], default=None,
                        help="the arm tested (default: the paper's: left for impacts, right for lift)")
    parser.add_argument("--seed", type=int, default=0, help="plant seed (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario parameter override, e.g. impact_force=80 impacts=3 mass=5")
    parser.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                        help="physical option of the simulated robot (plant --set), e.g. k_stiff=20000; "
                             "for sensitivity sweeps")
    parser.add_argument("--conditions", default="",
                        help="comma-separated subset of conditions to run (default: all)")
    parser.add_argument("--launch", type=Path, default=None, help="launch file (default deploy/local.toml)")


def run(args: argparse.Namespace) -> int:
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    try:
        overrides = parse_sets(args.set)
        for name in names:
            if args.name != "all":
                EXPERIMENTS[name].params(overrides)
        base = LaunchConfig.from_file(args.launch or default_deploy_dir() / "local.toml")
    except (ValueError, OSError) as exc:
        print(f"musclenet experiment: {exc}", file=sys.stderr)
        return 2
    wanted = {c for c in args.conditions.split(",") if c}
    plan = [(EXPERIMENTS[n], c) for n in names for c in EXPERIMENTS[n].conditions
            if not wanted or c.name in wanted]
    if not plan:
        print("musclenet experiment: no condition selected", file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    started = time.monotonic()
    for i, (exp, cond) in enumerate(plan, 1):
        limb = args.limb or PAPER_LIMB[exp.name]
        known = {k: v for k, v in overrides.items() if k in exp.defaults or k in ("control_hz", "physics_hz",
                                                                                     "settle")}
        params = exp.params(known)
        print(f"[{i}/{len(plan)}] {exp.name} / {cond.name} ({cond.label}) on {limb} ...", end="", flush=True)
        t0 = time.monotonic()
        try:
            metrics = run_condition(exp, cond, params, limb, out, args.seed, base, args.plant_set)
        except (RuntimeError, KeyError, FileNotFoundError) as exc:
            print(f" failed\nmusclenet experiment: {exc}", file=sys.stderr)
            return 1
        results.setdefault(exp.name, {})[cond.name] = metrics
        shown = ", ".join(f"{k}={_fmt(v)}" for k, v in metrics.items() if k not in ("reflexes", "ticks"))
        print(f" {time.monotonic() - t0:.0f} s: {shown}", flush=True)
    results["meta"] = _meta(args, overrides)
    (out / "results.json").write_text(json.dumps(results, indent=1, default=_json_default))
    from musclenet.nodes.lab.experiment.report import write_figures, write_table

    write_table(results, out / "results.md")
    write_figures(results, out, args.limb)
    print(f"done in {time.monotonic() - started:.0f} s: {out / 'results.md'}, {out / 'results.json'}")
    print((out / "results.md").read_text())
    return 0


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _json_default(v: Any) -> Any:
    return float(v) if hasattr(v, "__float__") else str(v)


def _meta(args: argparse.Namespace, overrides: dict[str, float]) -> dict[str, Any]:
    return {"seed": args.seed, "limb": args.limb or "paper default", "overrides": overrides,
            "plant_set": list(args.plant_set),
            "parameters": {n: e.params({k: v for k, v in overrides.items() if k in e.defaults})
                           for n, e in EXPERIMENTS.items()},
            "versions": {p: version(p) for p in ("musclenet", "mujoco", "eclipse-zenoh", "rerun-sdk",
                                                  "numpy")},
            "python": platform.python_version(), "machine": platform.machine()}
