"""A run stopped from another thread (Ctrl-C in ``execute``) is a failed run, not a short one:
its launch ends with exit code 0 (a clean stop) and a trace cut where it was stopped, which,
measured, would be saved as the run's outcome and reused by ``--resume``."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from musclenet.nodes.lab.experiment import cli as exp_cli
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.demo import default_deploy_dir


def _ticking(log: Path) -> bool:
    try:
        return "[plant] running" in log.read_text()
    except OSError:
        return False


def test_a_run_stopped_midway_is_not_measured(tmp_path: Path) -> None:
    exp = EXPERIMENTS["protective"]
    cond = next(c for c in exp.conditions if c.name == "none")
    params = exp.params({"settle": 0.3, "impacts": 1.0, "tail": 60.0})  # minutes of wall time
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    run_dir = tmp_path / "run"

    def started(run: exp_cli.Stoppable) -> None:
        def once_ticking() -> None:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline and not _ticking(run_dir / "launch.log"):
                time.sleep(0.05)
            time.sleep(0.3)
            run.stop("interrupted")

        threading.Thread(target=once_ticking, daemon=True).start()

    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match=r"stopped \(interrupted\) before its end; not measured"):
        exp_cli.run_limbs(exp, cond, params, ("left_arm",), run_dir, 0, base, [], started=started)
    assert time.monotonic() - t0 < 120.0  # stopped, not run to its end


def test_ctrl_c_during_a_run_in_the_main_thread_interrupts_its_caller(tmp_path: Path) -> None:
    """``musclenet calibrate`` makes its runs in the main thread, where a composed run takes
    SIGINT/SIGTERM to stop its nodes: the stop must reach the caller as the KeyboardInterrupt
    it is (not as a short run measured and told as a complete trial, the study going on)."""
    import os
    import signal

    exp = EXPERIMENTS["protective"]
    cond = next(c for c in exp.conditions if c.name == "none")
    params = exp.params({"settle": 0.3, "impacts": 1.0, "tail": 60.0})
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    run_dir = tmp_path / "run"

    def once_ticking() -> None:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not _ticking(run_dir / "launch.log"):
            time.sleep(0.05)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=once_ticking, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        exp_cli.run_limbs(exp, cond, params, ("left_arm",), run_dir, 0, base, [])
