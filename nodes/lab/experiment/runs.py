"""Many experiment runs: seeds and arms planned into runs, executed in parallel, regrouped.

A run is one condition of one experiment with one plant seed, measured on one arm, or on both
arms when the scenario is the same for either (``experiment.shared_run``: the lift moves both
arms, so one run serves both). Each run is made by ``experiment.run_limbs``: composed (its
nodes in the worker's thread, ``nodes/launch/compose.py``; the default) or as its own process
network with its own hub port (``PortBook`` hands every concurrent run a port no other running
one holds); ``real_runner(runner)`` picks. ``execute`` runs ``workers`` of them at once and
shows progress (a tqdm bar on a terminal, one plain line per finished run otherwise). A
composed run holds the GIL, so with more than one worker each composed run is made in a
worker process (``workers.py``; its nodes then in that process's thread): the parent's
threads only wait for them, and retries, resume, progress and reports stay in the parent.
"""
from __future__ import annotations

import json
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.experiment.cli import RUNNERS, LimbOutcome, Stoppable, run_limbs, shared_run
from musclenet.nodes.lab.experiment.defs import (
    EXPERIMENTS,
    PAPER_LIMB,
    Condition,
    Experiment,
)
from musclenet.nodes.lab.experiment.overrides import experiment_params
from musclenet.nodes.lab.experiment.workers import RunError, WorkerProcesses
from musclenet.nodes.launch.config import LaunchConfig
from musclenet.protocol.runtime.children import free_port

LIMBS = ("left_arm", "right_arm")

#: Largest seed list accepted (a typo such as 0-99999 should not plan a million runs).
MAX_SEEDS = 1000


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"``, ``"0,2,5-7"`` -> the seeds in the order given, without repeats."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if m is None:
            raise ValueError(f"--seeds: {part!r} is not a seed or a range LO-HI of non-negative integers")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ValueError(f"--seeds: range {part!r} runs backwards")
        if hi - lo + 1 + len(seeds) > MAX_SEEDS:
            raise ValueError(f"--seeds: more than {MAX_SEEDS} seeds")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return seeds


def parse_limbs(limb: str | None, name: str) -> tuple[str, ...]:
    """``--limb``: one arm, ``both``, or None for the paper's arm of experiment ``name``."""
    if limb == "both":
        return LIMBS
    return (limb or PAPER_LIMB[name],)


@dataclass(frozen=True)
class RunSpec:
    """One run to make."""

    exp: Experiment
    cond: Condition
    params: dict[str, float]
    seed: int
    limbs: tuple[str, ...]  # measured arms (two only for a shared run)
    run_dir: Path

    @property
    def label(self) -> str:
        return f"{self.exp.name}/{self.cond.name} seed {self.seed} {'+'.join(self.limbs)}"


def plan(names: list[str], conditions: set[str], overrides: dict[str, float], seeds: list[int],
         limb: str | None, out: Path, single: bool) -> list[RunSpec]:
    """Every (experiment, condition, seed, arm) run. ``single``: one seed and one arm, laid out
    as ``out/<exp>/<cond>/``; otherwise ``out/s<seed>/<arm or both_arms>/<exp>/<cond>/``."""
    specs: list[RunSpec] = []
    for name in names:
        exp = EXPERIMENTS[name]
        params = experiment_params(exp, overrides)
        limbs = parse_limbs(limb, name)
        groups = [limbs] if len(limbs) > 1 and shared_run(exp, params) else [(lb,) for lb in limbs]
        for cond in exp.conditions:
            if conditions and cond.name not in conditions:
                continue
            for seed in seeds:
                for group in groups:
                    tag = "both_arms" if len(group) > 1 else group[0]
                    run_dir = out / name / cond.name if single else out / f"s{seed}" / tag / name / cond.name
                    specs.append(RunSpec(exp, cond, params, seed, group, run_dir))
    return specs


class PortBook:
    """Hub ports of the runs under way: ``take`` a free port no running run holds, ``give`` it back."""

    def __init__(self, host: str = "127.0.0.1") -> None:
        self._host = host
        self._lock = threading.Lock()
        self._held: set[int] = set()

    def take(self) -> int:
        with self._lock:
            while True:
                port = free_port(self._host)
                if port not in self._held:
                    self._held.add(port)
                    return port

    def give(self, port: int) -> None:
        with self._lock:
            self._held.discard(port)

    @contextmanager
    def port(self) -> Iterator[int]:
        port = self.take()
        try:
            yield port
        finally:
            self.give(port)


@dataclass
class Done:
    """A finished run: its outcome per measured arm, or the error that ended it."""

    spec: RunSpec
    outcomes: dict[str, LimbOutcome]
    error: str  # "" when the run succeeded (perhaps after retries)
    wall_s: float
    failed_attempts: list[str] = field(default_factory=list)  # the errors of the attempts that failed
    reused: bool = False  # the outcome a previous run saved (--resume)


#: (spec, base, plant options, hub port, started) -> outcome per arm; ``run_limbs`` by default.
Runner = Callable[[RunSpec, LaunchConfig, list[str], int, Callable[[Stoppable], None]],
                  dict[str, LimbOutcome]]


#: Written into a run's folder once it has been measured; ``--resume`` reuses it.
OUTCOME_FILE = "outcome.json"


def plant_defaults() -> dict[str, Any]:
    """The simulated plant's default options (``MujocoConfig``), as JSON data: a run measured
    before the defaults changed (the calibration of 2026-12-15) must not be reused."""
    from dataclasses import asdict

    from musclenet.plant.musashi.config import default_config

    cfg = asdict(default_config())
    cfg.pop("xml_path", None)  # where the checkout lives, not physics
    return cfg


def identity(spec: RunSpec, physical: list[str]) -> dict[str, Any]:
    """Everything that decides a run's outcome, as JSON data (a reused outcome must match it):
    the spec, the ``--plant-set`` options and the plant's defaults under them."""
    return json.loads(json.dumps({"experiment": spec.exp.name, "condition": spec.cond.name,
                                  "reflex": spec.cond.reflex, "params": spec.params, "seed": spec.seed,
                                  "limbs": list(spec.limbs), "plant_set": list(physical),
                                  "plant_defaults": plant_defaults()}))


def save_outcome(spec: RunSpec, physical: list[str], outcomes: dict[str, LimbOutcome]) -> None:
    doc = {"identity": identity(spec, physical),
           "limbs": {lb: {"metrics": o.metrics, "triggers": o.triggers} for lb, o in outcomes.items()}}
    tmp = spec.run_dir / (OUTCOME_FILE + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, default=float))
    tmp.replace(spec.run_dir / OUTCOME_FILE)


def saved_outcome(spec: RunSpec, physical: list[str]) -> dict[str, LimbOutcome] | None:
    """The outcome a previous run of exactly this spec saved, or None (absent, unreadable, or
    made with other parameters, seed, arms or plant options)."""
    path = spec.run_dir / OUTCOME_FILE
    try:
        doc = json.loads(path.read_text())
        if doc["identity"] != identity(spec, physical):
            return None
        return {lb: LimbOutcome(v["metrics"], v["triggers"]) for lb, v in doc["limbs"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


@dataclass(frozen=True)
class RealRunner:
    """Make a run for real: ``runner`` composed (its nodes in this process) or network (its
    processes; ``port`` is then its hub port); save and return its outcome. Data only, so it
    pickles: a worker process is handed it with the run's (spec, base, plant options)."""

    runner: str = "composed"

    def __post_init__(self) -> None:
        if self.runner not in RUNNERS:
            raise ValueError(f"runner must be one of {RUNNERS}, got {self.runner!r}")

    def __call__(self, spec: RunSpec, base: LaunchConfig, physical: list[str], port: int,
                 started: Callable[[Stoppable], None] | None) -> dict[str, LimbOutcome]:
        outcomes = run_limbs(spec.exp, spec.cond, spec.params, spec.limbs, spec.run_dir, spec.seed, base,
                             physical, port=port, started=started, runner=self.runner)
        save_outcome(spec, physical, outcomes)
        return outcomes


#: the composed runner, ``execute``'s default
_real_runner = RealRunner("composed")


def real_runner(runner: str) -> Runner:
    """The ``RealRunner`` of ``runner`` (``RUNNERS``: composed or network), for ``execute``."""
    return RealRunner(runner)


@dataclass(frozen=True)
class InWorkers:
    """``inner`` (a picklable ``Runner``) made in one of ``pool``'s worker processes."""

    inner: Runner
    pool: WorkerProcesses

    def __call__(self, spec: RunSpec, base: LaunchConfig, physical: list[str], port: int,
                 started: Callable[[Stoppable], None]) -> dict[str, LimbOutcome]:
        outcome: dict[str, LimbOutcome] = self.pool.call(self.inner, (spec, base, physical, port, None),
                                                         started)
        return outcome


def needs_processes(runner: Runner, workers: int) -> bool:
    """Whether ``execute`` makes ``runner``'s runs in worker processes: composed real runs,
    more than one at once (a network run is its own processes already; other runners, such
    as tests' fakes, stay in threads)."""
    return workers > 1 and isinstance(runner, RealRunner) and runner.runner == "composed"


@contextmanager
def lasting_workers(workers: int, runner: Runner = _real_runner) -> Iterator[WorkerProcesses | None]:
    """Worker processes kept for many ``execute`` calls (a study's batches of trials, a
    sweep's batches of points; pass them as ``execute(..., pool=)``), so each worker imports
    MuJoCo and the nodes once, not once per batch; None when ``execute`` would use none
    (``needs_processes``). Each starts when first needed; all end with the block (killed at
    once if it ends by an exception, e.g. Ctrl-C)."""
    if not needs_processes(runner, workers):
        yield None
        return
    with _closing(WorkerProcesses(workers)) as pool:
        yield pool


@contextmanager
def _closing(pool: WorkerProcesses) -> Iterator[WorkerProcesses]:
    try:
        yield pool
    except BaseException:
        pool.close(kill=True)
        raise
    pool.close()


@contextmanager
def _run_where(runner: Runner, workers: int, pool: WorkerProcesses | None) -> Iterator[Runner]:
    """``runner``, or, when ``needs_processes``, it made in worker processes: ``pool`` (left
    running), else ones of its own that are all ended when the block ends."""
    if not needs_processes(runner, workers):
        yield runner
        return
    if pool is not None:
        if pool.size < workers:
            raise ValueError(f"{workers} runs at once need {workers} worker processes, "
                             f"the pool has {pool.size}")
        yield InWorkers(runner, pool)
        return
    with _closing(WorkerProcesses(workers)) as own:
        yield InWorkers(runner, own)


def execute(specs: list[RunSpec], base: LaunchConfig, physical: list[str], workers: int = 1,
            report: Callable[[int, int, Done], None] | None = None, runner: Runner = _real_runner,
            progress_bar: bool | None = None, retries: int = 0, resume: bool = False,
            physicals: list[list[str]] | None = None, pool: WorkerProcesses | None = None) -> list[Done]:
    """Run every spec, ``workers`` at a time; a failed run is tried again up to ``retries``
    times (a loaded machine can make a process miss its stop deadline; the failed attempt's
    log is kept as ``launch.failed-N.log``), then reported, and the others go on. ``resume``:
    a run whose folder holds the saved outcome of exactly this spec is not run again.

    ``report(i, n, done)`` is called as each run ends (i-th of n). ``progress_bar``: a tqdm
    bar on stderr (default: when stderr is a terminal). Ctrl-C stops the runs under way and
    re-raises. ``physicals``: each spec's own plant options (a sweep over one), instead of
    ``physical`` for all. Composed real runs, more than one at once, are made in worker
    processes (``needs_processes``): ``pool``'s (``lasting_workers``), else ones of its own,
    all ended by the time this returns or raises.
    """
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if retries < 0:
        raise ValueError(f"--retries must be at least 0, got {retries}")
    ports = PortBook(base.network.host)
    running: set[Stoppable] = set()
    lock = threading.Lock()
    interrupted = threading.Event()
    own = {id(s): p for s, p in zip(specs, physicals, strict=True)} if physicals is not None else {}

    def one(spec: RunSpec) -> Done:
        physical_ = own.get(id(spec), physical)
        t0 = time.monotonic()
        mine: list[Stoppable] = []

        def started(sup: Stoppable) -> None:
            with lock:
                running.add(sup)
                mine.append(sup)
                if interrupted.is_set():  # started just as the batch was interrupted
                    sup.stop("interrupted")

        errors: list[str] = []
        if resume and (kept := saved_outcome(spec, physical_)) is not None:
            return Done(spec, kept, "", 0.0, reused=True)
        (spec.run_dir / OUTCOME_FILE).unlink(missing_ok=True)  # a new attempt: the old outcome is void
        try:
            for attempt in range(retries + 1):
                try:
                    with ports.port() as port:
                        outcomes = run(spec, base, physical_, port, started)
                    return Done(spec, outcomes, "", time.monotonic() - t0, errors)
                except Exception as exc:  # one run's failure (launch, trace, metrics) must not end the others
                    errors.append(exc.text if isinstance(exc, RunError) else f"{type(exc).__name__}: {exc}")
                    _keep_log(spec.run_dir, attempt + 1)
                if interrupted.is_set():  # stopped by Ctrl-C: another attempt would only be stopped too
                    break
            return Done(spec, {}, errors[-1], time.monotonic() - t0, errors)
        finally:
            with lock:
                running.difference_update(mine)

    bar = _bar(len(specs), progress_bar)
    finished: list[Done] = []
    with _run_where(runner, workers, pool) as run:  # worker processes of its own end with the block
        threads = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="exp-run")
        try:
            pending: set[Future[Done]] = {threads.submit(one, s) for s in specs}
            while pending:
                done_now, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for fut in done_now:
                    d = fut.result()
                    finished.append(d)
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix_str(d.spec.label + (" FAILED" if d.error else ""), refresh=True)
                    if report is not None:
                        report(len(finished), len(specs), d)
        except KeyboardInterrupt:
            threads.shutdown(wait=False, cancel_futures=True)
            with lock:
                interrupted.set()
                for sup in running:
                    sup.stop("interrupted")
            raise
        finally:
            threads.shutdown(wait=True, cancel_futures=True)
            if bar is not None:
                bar.close()
    order = {id(s): i for i, s in enumerate(specs)}
    return sorted(finished, key=lambda d: order[id(d.spec)])


def _keep_log(run_dir: Path, attempt: int) -> None:
    """Keep a failed attempt's launch log next to the run (the next attempt writes launch.log)."""
    log = run_dir / "launch.log"
    if log.is_file():
        log.replace(run_dir / f"launch.failed-{attempt}.log")


def _bar(total: int, wanted: bool | None) -> Any:
    """``progress_bar`` for ``execute``, whose parameter of that name hides the function."""
    return progress_bar(total, wanted)


def progress_bar(total: int, wanted: bool | None, unit: str = "run", initial: int = 0) -> Any:
    """A tqdm bar with ETA on stderr, or None (``wanted`` None: when stderr is a terminal; the
    caller then prints plain lines). Shared by experiment, tune and sweep."""
    if wanted is None:
        wanted = sys.stderr.isatty()
    if not wanted:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, file=sys.stderr, dynamic_ncols=True)


def by_run(done: list[Done]) -> tuple[dict[tuple[int, str], dict[str, Any]],
                                      dict[tuple[int, str], dict[str, Any]]]:
    """Regroup finished runs per (seed, arm): ({exp: {cond: metrics}}, {exp: {cond: triggers}})."""
    results: dict[tuple[int, str], dict[str, Any]] = {}
    triggers: dict[tuple[int, str], dict[str, Any]] = {}
    for d in done:
        for limb, outcome in d.outcomes.items():
            key = (d.spec.seed, limb)
            results.setdefault(key, {}).setdefault(d.spec.exp.name, {})[d.spec.cond.name] = outcome.metrics
            triggers.setdefault(key, {}).setdefault(d.spec.exp.name, {})[d.spec.cond.name] = outcome.triggers
        if not d.outcomes:  # failed: the (seed, arm) still counts, with the condition missing
            for limb in d.spec.limbs:
                results.setdefault((d.spec.seed, limb), {}).setdefault(d.spec.exp.name, {})
    return results, triggers
