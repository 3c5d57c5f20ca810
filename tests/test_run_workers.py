"""Composed runs with more than one worker are made in worker processes, and that changes
nothing but where they run: the same bytes as one worker in-process, the same error text, and
no worker process left once ``execute`` returns or is interrupted (checked by pid)."""
from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from musclenet.nodes.lab.experiment import runs as exp_runs
from musclenet.nodes.lab.experiment.cli import write_run
from musclenet.nodes.lab.experiment.workers import RunError, WorkerProcesses
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.nodes.launch.demo import default_deploy_dir

SHORT = {"settle": 0.3, "impacts": 1.0, "tail": 0.2}
FILES = ("trace.npz", "outcome.json", "scenario.json")  # events.json holds wall times


class Recorded(WorkerProcesses):
    """WorkerProcesses that remember every instance (to check their pids afterwards)."""

    made: list[Recorded] = []

    def __init__(self, size: int) -> None:
        super().__init__(size)
        Recorded.made.append(self)


@pytest.fixture()
def recorded(monkeypatch: pytest.MonkeyPatch) -> list[Recorded]:
    Recorded.made = []
    monkeypatch.setattr(exp_runs, "WorkerProcesses", Recorded)
    return Recorded.made


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def children() -> set[int]:
    """The pids of this process's children (from /proc)."""
    mine = str(os.getpid())
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[1] == mine:
            found.add(int(stat.parent.name))
    return found


def specs(out: Path, conditions: set[str]) -> list[exp_runs.RunSpec]:
    return exp_runs.plan(["protective"], conditions, SHORT, [0], None, out, single=True)


def run(out: Path, workers: int, physical: list[str] | None = None) -> list[exp_runs.Done]:
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    done = exp_runs.execute(specs(out, {"none", "reflex"}), base, physical or [], workers,
                            runner=exp_runs.real_runner("composed"), progress_bar=False)
    if physical is None:
        results, triggers = exp_runs.by_run(done)
        write_run(results[(0, "left_arm")], triggers[(0, "left_arm")], out, {}, figures=False)
    return done


def test_two_workers_give_the_bytes_of_one_and_leave_no_process(tmp_path: Path,
                                                                 recorded: list[Recorded]) -> None:
    before = children()
    one = run(tmp_path / "w1", 1)
    assert recorded == []  # one worker: in this process
    two = run(tmp_path / "w2", 2)
    assert [d.error for d in one + two] == [""] * 4
    assert len(recorded) == 1 and len(recorded[0].pids) == 2  # each run in a worker of its own
    assert os.getpid() not in recorded[0].pids
    assert not [pid for pid in recorded[0].pids if alive(pid)]
    assert children() == before
    assert (tmp_path / "w1" / "results.json").read_bytes() == (tmp_path / "w2" / "results.json").read_bytes()
    for cond in ("none", "reflex"):
        for name in FILES:
            a = (tmp_path / "w1" / "protective" / cond / name).read_bytes()
            b = (tmp_path / "w2" / "protective" / cond / name).read_bytes()
            assert a == b, (cond, name)
    assert [d.outcomes for d in one] == [d.outcomes for d in two]


def test_a_failed_run_reports_the_same_error_from_a_worker(tmp_path: Path, recorded: list[Recorded]) -> None:
    bad = ["no_such_option=1"]
    in_process = run(tmp_path / "w1", 1, bad)
    in_workers = run(tmp_path / "w2", 2, bad)
    errors = [d.error for d in in_process]
    assert all("the launch failed (the plant's options)" in e for e in errors), errors
    log = tmp_path / "w2" / "protective" / "none" / "launch.failed-1.log"  # kept as the failed attempt's
    assert "no_such_option" in log.read_text()  # written by the worker
    assert [d.error.replace("/w2/", "/w1/") for d in in_workers] == errors
    assert not [pid for pid in recorded[0].pids if alive(pid)]


def test_ctrl_c_kills_the_runs_under_way(tmp_path: Path, recorded: list[Recorded]) -> None:
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    short = specs(tmp_path / "short", {"none"})
    # 60 s of sim: minutes of wall time; only a kill ends them before their outcome is written
    long = exp_runs.plan(["protective"], set(), {**SHORT, "tail": 60.0}, [0], None, tmp_path / "long",
                         single=True)
    seen: list[str] = []
    before = children()

    def report(_i: int, _n: int, d: exp_runs.Done) -> None:
        seen.append(d.spec.label)
        raise KeyboardInterrupt  # as Ctrl-C in the batch's wait loop

    with pytest.raises(KeyboardInterrupt):
        exp_runs.execute(short + long, base, [], 2, report=report, runner=exp_runs.real_runner("composed"),
                         progress_bar=False)
    assert seen == [short[0].label]
    pids = recorded[0].pids
    assert len(pids) == 2 and not [pid for pid in pids if alive(pid)] and children() == before
    assert (short[0].run_dir / exp_runs.OUTCOME_FILE).exists()
    assert not [s.label for s in long if (s.run_dir / exp_runs.OUTCOME_FILE).exists()]


def test_a_dead_worker_and_a_failing_call_are_told_apart() -> None:
    pool = WorkerProcesses(1)
    try:
        assert pool.call(int, ("12",)) == 12
        with pytest.raises(RunError, match=r"^ValueError: invalid literal for int\(\)"):
            pool.call(int, ("twelve",))
        assert pool.call(int, ("7",)) == 7 and len(pool.pids) == 1  # the worker is reused
        with pytest.raises(TypeError, match="pickle"):  # a closure's data: refused before it is sent
            pool.call(int, (threading.Lock(),))
        assert pool.call(int, ("8",)) == 8 and len(pool.pids) == 1
        with pytest.raises(RunError, match=r"the worker process \(pid \d+\) exited with code 3"):
            pool.call(os._exit, (3,))
        assert pool.call(int, ("5",)) == 5  # a new worker replaces the dead one
    finally:
        pool.close()
    assert len(pool.pids) == 2 and not [pid for pid in pool.pids if alive(pid)]


def test_a_failing_started_callback_returns_the_worker_to_the_pool() -> None:
    pool = WorkerProcesses(1)

    def refuse(_handle: object) -> None:
        raise RuntimeError("not now")

    try:
        with pytest.raises(RuntimeError, match="not now"):
            pool.call(int, ("1",), started=refuse)
        assert pool.call(int, ("2",)) == 2 and len(pool.pids) == 1  # the same worker, not a new one
    finally:
        pool.close()


def test_lasting_workers_serve_many_executes_and_end_with_their_block(tmp_path: Path,
                                                                      recorded: list[Recorded]) -> None:
    """A study's or a sweep's batches reuse one set of worker processes (no new start-up per
    batch) and get the same bytes."""
    base = LaunchConfig.from_file(default_deploy_dir() / "local.toml")
    before = children()
    composed = exp_runs.real_runner("composed")
    with exp_runs.lasting_workers(2, composed) as pool:
        assert pool is not None and pool.pids == []  # started when first needed
        first = exp_runs.execute(specs(tmp_path / "a", {"none", "reflex"}), base, [], 2, runner=composed,
                                 progress_bar=False, pool=pool)
        pids = pool.pids
        second = exp_runs.execute(specs(tmp_path / "b", {"none", "reflex"}), base, [], 2, runner=composed,
                                  progress_bar=False, pool=pool)
        assert len(pids) == 2 and pool.pids == pids and all(alive(pid) for pid in pids)
        with pytest.raises(ValueError, match="the pool has 2"):
            exp_runs.execute(specs(tmp_path / "c", {"none"}), base, [], 3, runner=composed, pool=pool)
    assert len(recorded) == 1  # execute started none of its own
    assert not [pid for pid in pids if alive(pid)] and children() == before
    assert [d.error for d in first + second] == [""] * 4
    for cond in ("none", "reflex"):
        a = (tmp_path / "a" / "protective" / cond / "trace.npz").read_bytes()
        assert a == (tmp_path / "b" / "protective" / cond / "trace.npz").read_bytes(), cond
    with exp_runs.lasting_workers(1, composed) as none:
        assert none is None  # one at a time: in this process, as execute does
