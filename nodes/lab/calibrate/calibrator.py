"""One calibration study: Optuna TPE over the preset's physical options, objective on the
no-reflex metrics only (``objective.py``).

A trial runs, once each, the no-reflex condition of every experiment the targets name, with the
trial's plant options (``--plant-set``) and scenario parameters (``--set``); the options the
preset holds (``fit = false``) are passed at their listed default, so a fit does not depend on
the plant's defaults of the day. Resumable, reproducible and parallel as ``musclenet tune``
is, on the same study machinery (``nodes/lab/study.py``): the study lives in ``study.journal``;
the random start-up trials are enqueued slots whose parameters depend only on (seed, slot);
a TPE trial's sampler is re-seeded with (seed, trials counted so far); ``workers`` trials are
asked at once (constant liar) and their runs made ``workers`` at a time
(``experiment.runs.execute``, composed runs in worker processes). With one worker the TPE
trials are those of a sequential study; with more, they differ (as ``Tuner``'s do).
"""
from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from musclenet.nodes.lab.calibrate.objective import Residual, objective, residuals
from musclenet.nodes.lab.calibrate.preset import Preset
from musclenet.nodes.lab.experiment.aggregate import json_default
from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, PAPER_LIMB, Condition, Experiment
from musclenet.nodes.lab.experiment.overrides import experiment_params
from musclenet.nodes.lab.tune.tuner import progress, progress_line

STUDY_NAME = "musclenet-calibrate"
JOURNAL = "study.journal"

#: (experiment, no-reflex condition, experiment parameters, plant options) -> the tested limb's metrics.
Runner = Callable[[Experiment, Condition, dict[str, float], list[str]], dict[str, Any]]


@dataclass(frozen=True)
class Job:
    """One run a trial needs: the trial's no-reflex condition of one experiment, with the
    trial's plant options."""

    exp: Experiment
    cond: Condition
    params: dict[str, float]
    plant: list[str]


#: Jobs -> per job its metrics or the exception that ended it (same order): a batch of runs.
BatchRunner = Callable[[list[Job]], list["dict[str, Any] | Exception"]]


@dataclass
class CalibrationConfig:
    preset: Preset
    trials: int = 24
    out: Path = Path("runs/calib")
    plant_set: list[str] = field(default_factory=list)  # extra fixed plant options (KEY=VALUE)
    overrides: dict[str, float] = field(default_factory=dict)  # extra fixed experiment --set
    retries: int = 1
    workers: int = 1  # trials asked and run at once (not part of the study's identity)

    def signature(self) -> dict[str, Any]:
        return {**self.preset.signature(), "plant_set": list(self.plant_set), "overrides": self.overrides}


def trial_options(cfg: CalibrationConfig, values: dict[str, float]) -> tuple[list[str], dict[str, float]]:
    """(plant options, experiment overrides) of a trial: held defaults, the trial's values,
    then the command line's fixed settings."""
    plant: dict[str, float] = {}
    exp: dict[str, float] = {}
    for p in cfg.preset.params:
        value = values.get(p.name, p.default) if p.fit else p.default
        (plant if p.where == "plant" else exp)[p.name] = value
    exp.update(cfg.overrides)
    fixed = dict(item.partition("=")[::2] for item in cfg.plant_set)
    plant_opts = [f"{k}={v!r}" for k, v in plant.items() if k not in fixed]
    return plant_opts + [f"{k}={v}" for k, v in fixed.items()], exp


def with_peak_delta_f(outcome: Any) -> dict[str, Any]:
    """A run's metrics plus ``peak_delta_f``, the largest tension rise per sample of any of the
    limb's muscles in the measured window (``metrics.triggers``): how hard the disturbance hits,
    read on the no-reflex run, so a preset can target it (the paper's disturbances fired the
    reflex: their Δf exceeded C′)."""
    return {**outcome.metrics, "peak_delta_f": outcome.triggers["peak_delta_f"]}


def default_runner(cfg: CalibrationConfig, launch: Path | None, keep_recordings: bool = False,
                   runner: str = "composed") -> BatchRunner:
    """The real nodes on each experiment's paper arm, ``cfg.workers`` runs at a time
    (``experiment.runs.execute``; ``runner``: composed, or the process network, bit-identical),
    each with its own trial's plant options, retried ``cfg.retries`` times."""
    from musclenet.nodes.lab.experiment import runs as exp_runs
    from musclenet.nodes.lab.runner_choice import resolve
    from musclenet.nodes.launch.config import LaunchConfig
    from musclenet.nodes.launch.demo import default_deploy_dir

    base = LaunchConfig.from_file(launch or default_deploy_dir() / "local.toml")
    run_one = resolve(runner)

    def run(jobs: list[Job]) -> list[dict[str, Any] | Exception]:
        limbs = [PAPER_LIMB[j.exp.name] for j in jobs]
        specs = [exp_runs.RunSpec(j.exp, j.cond, j.params, cfg.preset.seed, (limb,),
                                  (cfg.out / "runs" / j.exp.name / j.cond.name).resolve())
                 for j, limb in zip(jobs, limbs, strict=True)]
        done = exp_runs.execute(specs, base, [], cfg.workers, progress_bar=False,
                                retries=cfg.retries, runner=run_one, physicals=[j.plant for j in jobs])
        out: list[dict[str, Any] | Exception] = []
        for d, limb in zip(done, limbs, strict=True):
            if not keep_recordings:
                (d.spec.run_dir / "recording.rrd").unlink(missing_ok=True)
            out.append(RuntimeError(d.error) if d.error else with_peak_delta_f(d.outcomes[limb]))
        return out

    return run


class Calibrator:
    """Ask the sampler for a batch of trials, run their no-reflex conditions, tell the
    objective, write outputs. ``runner``: one run at a time (tests' fakes); ``batch``: many
    (``default_runner``)."""

    def __init__(self, cfg: CalibrationConfig, runner: Runner | None = None,
                 log: Callable[[str], None] = print, batch: BatchRunner | None = None) -> None:
        import optuna

        from musclenet.nodes.lab.study import open_storage

        if (runner is None) == (batch is None):
            raise ValueError("Calibrator needs exactly one of runner (one run) and batch (many runs)")
        if cfg.workers < 1:
            raise ValueError(f"--workers must be at least 1, got {cfg.workers}")
        self.optuna, self.cfg, self.runner, self.log = optuna, cfg, runner, log
        self.batch: BatchRunner = batch if batch is not None else self._one_by_one
        cfg.out.mkdir(parents=True, exist_ok=True)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
        storage = open_storage(None, cfg.out / JOURNAL)
        self.study = optuna.create_study(study_name=STUDY_NAME, storage=storage, direction="minimize",
                                         load_if_exists=True, sampler=self._sampler(0))
        wanted = json.loads(json.dumps(cfg.signature()))
        stored = self.study.user_attrs.get("config")
        if stored is None:
            self.study.set_user_attr("config", wanted)
        elif stored != wanted:
            raise ValueError(f"{cfg.out / JOURNAL} holds a different calibration; use another --out "
                             f"or the same preset and options")

    def _sampler(self, counted: int) -> Any:
        """TPE seeded by (seed, trials counted so far); the constant liar acts only on trials
        under way besides the one asked (none with one worker)."""
        p = self.cfg.preset
        return self.optuna.samplers.TPESampler(seed=p.seed * 100_003 + counted, n_startup_trials=p.startup,
                                               multivariate=True, constant_liar=True)

    def _distributions(self) -> dict[str, Any]:
        FD = self.optuna.distributions.FloatDistribution
        return {p.name: FD(p.low, p.high, log=p.log) for p in self.cfg.preset.searched}

    def counted(self) -> list[Any]:
        from musclenet.nodes.lab.study import counts

        return [t for t in self.study.get_trials(deepcopy=False) if counts(t)]

    def run(self) -> int:
        from musclenet.nodes.lab.study import enqueue_missing, fail_interrupted, random_point, take_batch

        fail_interrupted(self.study)  # interrupted: not counted, run again
        dists = self._distributions()
        p = self.cfg.preset
        enqueue_missing(self.study, [random_point(p.seed * 100_003 + k, dists)
                                     for k in range(min(p.startup, self.cfg.trials))])
        done = first = len(self.counted())
        if done:
            self.log(f"resuming {self.cfg.out / JOURNAL}: {done} of {self.cfg.trials} trials done")
        started = time.monotonic()
        while done < self.cfg.trials:
            batch = take_batch(self.study, dists, self.cfg.workers, self.cfg.trials, self._sampler, done)
            if not batch:
                break
            self._run_batch(batch, done)
            done = len(self.counted())
            best = self.best()
            best_text = "none yet" if best is None else f"{best.value:.4g} (trial {best.number})"
            self.log(progress_line(done, self.cfg.trials, first, started, f"best objective {best_text}"))
            self.write_outputs()
        self.write_outputs()
        best = self.best()
        if best is None:
            self.log("no trial succeeded; see trials.json")
            return 1
        self.log(f"best: trial {best.number}, objective {best.value:.4g}; "
                 f"{self.cfg.out / 'fitted.toml'}, {self.cfg.out / 'report.md'}")
        return 0

    def _run_batch(self, trials: list[Any], index: int) -> None:
        jobs: list[Job] = []
        owner: list[Any] = []
        for trial in trials:
            name = f"trial_{trial.number:04d}"
            self.log(f"{progress(index, self.cfg.trials)} {name}: "
                     + ", ".join(f"{k}={v:.4g}" for k, v in trial.params.items()) + " ...")
            plant, overrides = trial_options(self.cfg, trial.params)
            for exp_name in self.cfg.preset.experiments:
                exp = EXPERIMENTS[exp_name]
                cond = Condition(name, f"calibrate {name}", None)
                jobs.append(Job(exp, cond, experiment_params(exp, overrides), plant))
                owner.append(trial)
        results = self.batch(jobs)
        metrics: dict[int, dict[str, dict[str, dict[str, Any]]]] = {}
        errors: dict[int, str] = {}
        for job, trial, res in zip(jobs, owner, results, strict=True):
            if isinstance(res, Exception):
                errors.setdefault(trial.number, f"{job.exp.name}: {res}")
            else:
                cond_name = self.cfg.preset.condition(job.exp.name)
                metrics.setdefault(trial.number, {})[job.exp.name] = {cond_name: res}
        for trial in dict.fromkeys(owner):
            if trial.number in errors:
                trial.set_user_attr("error", errors[trial.number])
                self.study.tell(trial, state=self.optuna.trial.TrialState.FAIL)
                self.log(f"  trial_{trial.number:04d} failed: {errors[trial.number]}")
            else:
                self._tell(trial, metrics[trial.number])

    def _tell(self, trial: Any, metrics: dict[str, dict[str, dict[str, Any]]]) -> None:
        res = residuals(self.cfg.preset.targets, metrics, self.cfg.preset.cap)
        value = objective(res)
        trial.set_user_attr("metrics", json.loads(json.dumps(metrics, default=json_default)))
        trial.set_user_attr("residuals", [r.as_dict() for r in res])
        self.log(f"  trial_{trial.number:04d} objective {value:.4g}: "
                 + ", ".join(f"{r.target.key}={r.sim:.4g} (r {r.r:+.2f})" for r in res))
        self.study.tell(trial, value)

    def _one_by_one(self, jobs: list[Job]) -> list[dict[str, Any] | Exception]:
        """The batch runner over a one-run ``runner``: each job in turn, retried on RuntimeError."""
        out: list[dict[str, Any] | Exception] = []
        for job in jobs:
            try:
                out.append(self._attempt(job))
            except (RuntimeError, ValueError, KeyError, FileNotFoundError) as exc:
                out.append(exc)
        return out

    def _attempt(self, job: Job) -> dict[str, Any]:
        assert self.runner is not None
        for attempt in range(self.cfg.retries + 1):
            try:
                return self.runner(job.exp, job.cond, job.params, job.plant)
            except RuntimeError as exc:
                if attempt == self.cfg.retries:
                    raise
                self.log(f"  {job.cond.name}/{job.exp.name}: {exc}; running it again")
        raise AssertionError("unreachable")  # pragma: no cover

    def best(self) -> Any | None:
        done = [t for t in self.study.get_trials(deepcopy=False)
                if t.state == self.optuna.trial.TrialState.COMPLETE]
        return min(done, key=lambda t: (t.value, t.number)) if done else None

    def rows(self) -> list[dict[str, Any]]:
        """The counted trials (an interrupted one was run again and is left out)."""
        from musclenet.nodes.lab.study import counts

        return [{"number": t.number, "state": t.state.name, "params": t.params, "objective": t.value,
                 "residuals": t.user_attrs.get("residuals", []), "metrics": t.user_attrs.get("metrics", {}),
                 "error": t.user_attrs.get("error")}
                for t in self.study.get_trials(deepcopy=False) if counts(t)]

    def write_outputs(self) -> None:
        """trials.json, and (once a trial succeeded) fitted.toml and report.md."""
        from musclenet.nodes.lab.calibrate.report import write_fitted, write_report

        rows = self.rows()
        (self.cfg.out / "trials.json").write_text(
            json.dumps({"config": self.cfg.signature(), "trials": rows}, indent=1, default=str))
        best = self.best()
        if best is None:
            return
        plant, overrides = trial_options(self.cfg, best.params)
        res = best.user_attrs.get("residuals", [])
        write_fitted(self.cfg.out / "fitted.toml", self.cfg, best.number, best.value, plant, overrides, res,
                     len(self.counted()))
        write_report(self.cfg.out / "report.md", self.cfg, rows, best.number, plant, overrides)



__all__ = ["BatchRunner", "CalibrationConfig", "Calibrator", "Job", "Residual", "Runner", "default_runner",
           "trial_options"]
