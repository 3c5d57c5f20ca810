"""``musclenet demo``: the main job on the embedded default, in one command.

Launches ``deploy/local.toml`` (plant in lockstep, both limb processes, posture, recorder,
scenario; Zenoh peers on loopback, no router, headless) with the demo scenario, writes
``runs/<id>/`` (the Rerun recording, compacted after the run; the trace; a summary) and prints
the summary and how to open the recording.

``--secure`` runs ``deploy/secure/demo.toml`` instead: the same nodes as clients of a TLS
router with client certificates and access control by certificate name; it makes the
certificates (``deploy/secure/make-certs.sh``, needs openssl) if ``deploy/secure/certs/`` has
none, and runs from the checkout (the certificate paths are relative to it).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from musclenet.nodes.launch.config import LaunchConfig, LaunchConfigError
from musclenet.nodes.launch.supervisor import run_launch
from musclenet.nodes.record.rrd_compact import compact_recording
from musclenet.nodes.scenario.scenario_file import Scenario, ScenarioError
from musclenet.nodes.scenario.summary import format_summary

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def default_deploy_dir() -> Path:
    """``deploy/`` of the source tree (editable install) or of the working directory."""
    for candidate in (DEPLOY, Path.cwd() / "deploy"):
        if (candidate / "local.toml").is_file():
            return candidate
    raise FileNotFoundError("deploy/local.toml not found (run from the musclenet checkout)")


def prepare(launch_file: Path, scenario: Path, run_dir: Path) -> LaunchConfig:
    """The launch config with the recorder and scenario writing into ``run_dir`` (a Zenoh
    config file their arguments name is kept).

    The plant runs exactly the scenario's duration and then idles until the launch stops it,
    so the plant's ticks, the limbs' frames, the recorder's frames and the scenario's window
    are one count (4.5 s at 500 Hz: 2250 everywhere).
    """
    config = LaunchConfig.from_file(launch_file)

    def zenoh_config(name: str) -> tuple[str, ...]:
        args = tuple(config.process(name).args)
        i = args.index("--zenoh-config") if "--zenoh-config" in args else -1
        return args[i:i + 2] if i >= 0 else ()

    config = config.replace_process("recorder", args=("--out", str(run_dir / "recording.rrd"),
                                                      *zenoh_config("recorder")))
    duration = Scenario.from_file(scenario).duration
    if duration > 0:
        plant = config.process("plant")
        config = config.replace_process("plant", args=(*plant.args, "--duration", f"{duration:g}",
                                                       "--then", "idle"))
    return config.replace_process("scenario", args=(str(scenario), "--out", str(run_dir),
                                                    *zenoh_config("scenario")))


def ensure_certificates(deploy: Path) -> None:
    """Make the secure demo's test certificates unless ``deploy/secure/certs/`` has them."""
    certs = deploy / "secure" / "certs"
    if not (certs / "ca.pem").is_file():
        print(f"musclenet demo: making test certificates in {certs} (deploy/secure/make-certs.sh)",
              flush=True)
        subprocess.run(["sh", str(deploy / "secure" / "make-certs.sh"), str(certs)], check=True,
                       timeout=120)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--launch", type=Path, default=None,
                        help="launch file (default: deploy/local.toml)")
    parser.add_argument("--scenario", type=Path, default=None,
                        help="scenario file (default: deploy/scenarios/demo.toml)")
    parser.add_argument("--runs", type=Path, default=Path("runs"), help="parent of the run folder")
    parser.add_argument("--id", default=None, help="run id (default: a timestamp)")
    parser.add_argument("--secure", action="store_true",
                        help="run deploy/secure/demo.toml: TLS router, client certificates and "
                             "access control (makes test certificates if there are none)")


def run(args: argparse.Namespace) -> int:
    try:
        deploy = default_deploy_dir()
    except FileNotFoundError as exc:
        print(f"musclenet demo: {exc}", file=sys.stderr)
        return 2
    default_launch = deploy / "secure" / "demo.toml" if args.secure else deploy / "local.toml"
    launch_file = (args.launch or default_launch).resolve()
    scenario = (args.scenario or deploy / "scenarios" / "demo.toml").resolve()
    run_id = args.id or time.strftime("%Y%m%d-%H%M%S")
    args.runs = args.runs.resolve()
    run_dir = args.runs / run_id
    if args.secure:
        try:
            ensure_certificates(deploy)
        except (OSError, subprocess.SubprocessError) as exc:
            print(f"musclenet demo: cannot make the certificates: {exc}", file=sys.stderr)
            return 2
        os.chdir(deploy.parent)  # the certificate paths in deploy/secure/*.json5 are relative
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        config = prepare(launch_file, scenario.resolve(), run_dir)
    except (LaunchConfigError, KeyError, ScenarioError) as exc:
        print(f"musclenet demo: {exc}", file=sys.stderr)
        return 2
    print(f"musclenet demo: {launch_file.name} + {scenario.name} -> {run_dir}", flush=True)
    started = time.monotonic()
    code = run_launch(config, port=0)
    elapsed = time.monotonic() - started
    latest = args.runs / "latest"
    try:
        if latest.is_symlink() or latest.exists():
            latest.unlink()
        os.symlink(run_id, latest)
    except OSError:
        pass
    summary_file = run_dir / "summary.json"
    rrd = run_dir / "recording.rrd"
    if rrd.is_file():  # after the launch: compacting inside the recorder would eat its grace period
        print(f"musclenet demo: {compact_recording(rrd)}", flush=True)
    print()
    if summary_file.is_file():
        print(format_summary(json.loads(summary_file.read_text())["limbs"]))
    print(f"\nrun folder: {run_dir}  ({elapsed:.1f} s wall)")
    if rrd.is_file():
        print(f"recording:  {rrd}\nopen it with:  uv run rerun {rrd}")
    if code != 0:
        print(f"musclenet demo: the launch failed (exit {code}); see the output above", file=sys.stderr)
        return code
    if not summary_file.is_file() or not rrd.is_file():
        print("musclenet demo: the run did not produce its summary and recording", file=sys.stderr)
        return 1
    return 0
