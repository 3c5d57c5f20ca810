"""The launcher's supervision: prefixing, failure reports, restarts, main, duration, ready."""
from __future__ import annotations

import io
import time
from pathlib import Path

from launch_helpers import write_launch

from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.supervisor import LaunchResult, Supervisor

FOREVER = '''import signal, sys, time
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
print("up", flush=True)
time.sleep(60)'''


def launch(tmp_path: Path, text: str, **kw: object) -> tuple[LaunchResult, str]:
    cfg = LaunchConfig.from_file(write_launch(tmp_path, text))
    out = io.StringIO()
    result = Supervisor(cfg, out=out, handle_signals=False, color=False, **kw).run()  # type: ignore[arg-type]
    return result, out.getvalue()


class _StopOnLine(io.StringIO):
    """The launcher's output, which asks the supervisor to stop once ``line`` was written.

    A ``duration`` counts from the launch's start, so on a loaded machine it can end before a
    child's Python has even started (seen: a SIGINT during interpreter start-up ended the child
    with exit code 1 before it could install its handler). Stopping on the child's own "up"
    line, printed after its handler is in place, makes the SIGINT come provably after it.
    """

    def __init__(self, line: str) -> None:
        super().__init__()
        self.line = line
        self.supervisor: Supervisor | None = None
        self.stopped_at: float | None = None

    def write(self, text: str) -> int:
        n = super().write(text)
        if self.stopped_at is None and self.line in text and self.supervisor is not None:
            self.stopped_at = time.monotonic()
            self.supervisor.stop("the child is up")
        return n


def launch_until_up(tmp_path: Path, text: str, line: str) -> tuple[LaunchResult, str, float]:
    """Launch ``text`` and stop it once the output shows ``line``; also returns the seconds from
    that stop request to the end of ``run()``."""
    cfg = LaunchConfig.from_file(write_launch(tmp_path, text))
    out = _StopOnLine(line)
    sup = out.supervisor = Supervisor(cfg, out=out, handle_signals=False, color=False)
    result = sup.run()
    assert out.stopped_at is not None, out.getvalue()
    return result, out.getvalue(), time.monotonic() - out.stopped_at


def proc(name: str, code: str, extra: str = "") -> str:
    return f"[[process]]\nname = \"{name}\"\nargv = [\"{{python}}\", \"-c\", '''{code}''']\n{extra}\n"


def test_output_is_prefixed_and_aligned(tmp_path: Path) -> None:
    text = (proc("alpha_long", "print('one'); print('two')", "required = false")
            + proc("b", "import sys; print('err', file=sys.stderr)", "required = false"))
    result, out = launch(tmp_path, text)
    assert result.exit_code == 0, out
    lines = out.splitlines()
    assert "alpha_long | one" in lines and "alpha_long | two" in lines
    assert "b          | err" in lines  # stderr too, padded to the longest name
    assert any(line.startswith("launch     | ") for line in lines)


def test_failing_required_process_stops_launch_and_is_named(tmp_path: Path) -> None:
    text = proc("steady", FOREVER) + proc("crasher", "import time; time.sleep(0.2); raise SystemExit(3)")
    result, out = launch(tmp_path, text)
    assert result.exit_code == 1
    assert "crasher" in result.reason and "exited with code 3" in result.reason
    assert "FAILED" in out.splitlines()[-1] and "crasher" in out.splitlines()[-1]
    by = {r.name: r for r in result.processes}
    assert by["steady"].stopped and by["steady"].returncode == 0


def test_signal_death_is_reported_by_name(tmp_path: Path) -> None:
    result, _ = launch(tmp_path, proc("victim", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"))
    assert result.exit_code == 1
    assert "victim" in result.reason and "SIGKILL" in result.reason


def test_restart_on_failure_up_to_max_restarts(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    code = f"open({str(runs)!r}, 'a').write('x'); raise SystemExit(1)"
    extra = 'restart = "on-failure"\nmax_restarts = 2\nrestart_backoff = 0.05'
    result, out = launch(tmp_path, proc("flaky", code, extra))
    assert runs.read_text() == "xxx"  # first run + 2 restarts
    assert result.processes[0].restarts == 2
    assert result.exit_code == 1 and "after 2 restarts" in result.reason
    assert "restarting in 0.05 s (1/2)" in out and "restarting in 0.1 s (2/2)" in out


def test_on_failure_does_not_restart_success_but_always_does(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    code = f"open({str(runs)!r}, 'a').write('x')"
    text = (proc("ok", code, 'restart = "on-failure"\nrequired = false')
            + proc("again", code, 'restart = "always"\nmax_restarts = 1\nrestart_backoff = 0.01\n'
                   'required = false'))
    result, _ = launch(tmp_path, text)
    assert result.exit_code == 0
    assert runs.read_text() == "xxx"  # ok once, again twice
    assert [r.restarts for r in result.processes] == [0, 1]


def test_main_exit_ends_launch_with_success(tmp_path: Path) -> None:
    text = proc("server", FOREVER) + proc("scenario", "import time; time.sleep(0.2); print('done')",
                                          "main = true")
    result, out = launch(tmp_path, text)
    assert result.exit_code == 0, out
    assert result.reason == "main process 'scenario' finished"
    assert result.elapsed < 3


def test_main_failure_fails_launch(tmp_path: Path) -> None:
    text = proc("server", FOREVER) + proc("scenario", "raise SystemExit(4)", "main = true")
    result, _ = launch(tmp_path, text)
    assert result.exit_code == 1 and "main process 'scenario' exited with code 4" in result.reason


def test_duration_stops_everything_cleanly(tmp_path: Path) -> None:
    result, _ = launch(tmp_path, proc("a", FOREVER) + proc("b", FOREVER), duration=0.5)
    assert result.exit_code == 0, result.reason
    assert "duration" in result.reason and 0.5 <= result.elapsed < 3
    assert all(r.stopped and not r.killed for r in result.processes)


def test_default_keyboard_interrupt_counts_as_clean_stop(tmp_path: Path) -> None:
    # the SIGINT comes after the child printed "up": its default handler raises KeyboardInterrupt
    result, out, _ = launch_until_up(
        tmp_path, proc("plain", "import time; print('up', flush=True); time.sleep(60)"), "plain  | up")
    assert result.exit_code == 0, result.reason + "\n" + out
    assert result.processes[0].returncode == -2  # Python re-raises an uncaught SIGINT on itself


def test_wait_ready_holds_back_the_next_process(tmp_path: Path) -> None:
    slow = "import signal, sys, time\nsignal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n" \
           "time.sleep(0.3); print('I am ready', flush=True); time.sleep(60)"
    text = (proc("slow", slow, 'wait_ready = "am ready"')
            + proc("after", "print('hi')", "main = true"))
    result, out = launch(tmp_path, text)
    assert result.exit_code == 0, out
    lines = out.splitlines()
    ready = lines.index("slow   | I am ready")
    started = next(i for i, line in enumerate(lines) if "started after" in line)
    assert ready < started


def test_ready_timeout_fails(tmp_path: Path) -> None:
    text = proc("mute", FOREVER, 'wait_ready = "never printed"\nready_timeout = 0.3')
    result, _ = launch(tmp_path, text)
    assert result.exit_code == 1 and "'mute' was not ready after 0.3 s" in result.reason


def test_sigint_ignoring_child_is_killed_after_grace(tmp_path: Path) -> None:
    stubborn = "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n" \
               "print('up', flush=True)\ntime.sleep(60)"
    text = "[launch]\ngrace_period = 0.5\n" + proc("stubborn", stubborn)
    result, out, after_stop = launch_until_up(tmp_path, text, "stubborn | up")
    r = result.processes[0]
    assert r.killed and r.returncode == -9, out
    assert result.exit_code == 1 and "grace" in result.reason
    assert 0.5 <= after_stop < 2.5, out  # killed once the 0.5 s grace has passed, not much later


def test_missing_program_is_reported(tmp_path: Path) -> None:
    result, _ = launch(tmp_path, '[[process]]\nname = "ghost"\nargv = ["/nonexistent/prog"]\n')
    assert result.exit_code == 1 and "ghost" in result.reason and "could not start" in result.reason
    assert result.processes[0].describe() == "did not start"
