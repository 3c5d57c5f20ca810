"""The launcher reports a process that stopped making progress (and when it resumes)."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from test_launch import launch, proc

from musclenet.nodes.launch.progress import ProgressWatch, process_state


def test_a_stall_its_monitor_prints_is_reported_for_a_required_process(tmp_path: Path) -> None:
    code = ("import time; print('[plant] error: loop_stalled: the loop has not ticked for 1.20 s', "
            "flush=True); time.sleep(0.3); print('[plant] warn: loop_resumed: the loop ticks again "
            "after a 1.50 s stall', flush=True)")
    result, out = launch(tmp_path, proc("plant", code))
    assert "launch | required process 'plant' stopped making progress (the loop has not ticked " \
           "for 1.20 s)" in out, out
    assert "required process 'plant' makes progress again" in out
    assert result.processes[0].stalls == 1 and "stalled 1x" in result.processes[0].describe()


def test_a_stopped_process_is_reported_after_a_second(tmp_path: Path) -> None:
    code = ("import os, signal, time; print('up', flush=True); time.sleep(0.2); "
            "os.kill(os.getpid(), signal.SIGSTOP); time.sleep(1.0)")
    marker = tmp_path / "seen"

    def resume_later() -> None:  # SIGCONT from outside once the report is out (or after 10 s)
        import threading

        def run() -> None:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 10 and not marker.exists():
                time.sleep(0.05)
            for pid in _children():
                os.kill(pid, signal.SIGCONT)
        threading.Thread(target=run, daemon=True).start()

    class Out:
        def __init__(self) -> None:
            self.text = ""

        def write(self, s: str) -> int:
            self.text += s
            if "stopped making progress" in s:
                marker.touch()
            return len(s)

        def flush(self) -> None:
            pass

    from launch_helpers import write_launch

    from musclenet.nodes.launch.config import LaunchConfig
    from musclenet.nodes.launch.supervisor import Supervisor

    out = Out()
    resume_later()
    cfg = LaunchConfig.from_file(write_launch(tmp_path, proc("frozen", code)))
    result = Supervisor(cfg, out=out, handle_signals=False, color=False).run()  # type: ignore[arg-type]
    assert "required process 'frozen' stopped making progress: the process has been stopped" in out.text
    assert "'frozen' runs again" in out.text
    assert result.processes[0].stalls == 1


def _children() -> list[int]:
    """Pids of this test process's stopped descendants (the launched child)."""
    me, out = os.getpid(), []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] == "T" and int(fields[1]) == me:
                out.append(int(entry.name))
    return out


def test_process_state_reads_this_process() -> None:
    assert process_state(os.getpid()) in ("R", "S")
    assert process_state(2 ** 22 + 12345) == ""  # no such pid


def test_progress_watch_ignores_other_lines_and_resumes_only_after_a_stall() -> None:
    w = ProgressWatch()
    assert w.on_line("[limb/left_arm] info: node_up: plant up") is None
    assert w.on_line("[plant] warn: loop_resumed: again") is None  # no stall before it
    assert w.on_line("[plant] error: loop_stalled: gap") is not None and w.stalled
