"""``musclenet tune`` outputs: the best parameters as a limb config, the sweep report and plots.

``rows`` are ``Tuner.rows()``: one dict per finished trial (number, state, params, value,
feasible, constraints, metrics as ``exp.metric`` -> float, error).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from musclenet.nodes.lab.tune.tuner import TuneConfig

_TRADEOFF_WORDS = ("tension", "drift", "t_conv", "cocontraction", "elbow_pitch")


def _toml_value(v: float | bool) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v))


def write_best_toml(path: Path, cfg: TuneConfig, best: Any, values: dict[str, float | bool], feasible: bool,
                    n_trials: int) -> None:
    """A ``[reflex]`` table the limb loads: ``musclenet limb --limb L --params best.toml`` (L: the
    arm tuned, ``--limb`` or the objective's experiment's)."""
    from musclenet.nodes.lab.experiment.defs import PAPER_LIMB

    limb = cfg.limb or PAPER_LIMB[cfg.objective.exp]
    lines = [f"# musclenet tune: best of {n_trials} trial(s): trial {best.number}, "
             f"{cfg.objective} = {best.value:.6g} ({cfg.direction})",
             "# constraints: " + (", ".join(str(c) for c in cfg.constraints) or "none")
             + ("" if feasible or not cfg.constraints else "  -- NOT satisfied by any trial"),
             f"# seed {cfg.seed}; experiment overrides {cfg.overrides or 'none'}",
             f"# use: musclenet limb --limb {limb} --params {path.name}",
             "[reflex]"]
    lines += [f"{name} = {_toml_value(v)}" for name, v in sorted(values.items())]
    path.write_text("\n".join(lines) + "\n")


def _complete(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r["state"] == "COMPLETE"]


def tradeoff_metrics(cfg: TuneConfig, rows: list[dict[str, Any]], limit: int = 4) -> list[str]:
    """Metrics for the trade-off figure: objective, constraints, then tension/drift/... ones."""
    names = [str(cfg.objective)] + [str(c.target) for c in cfg.constraints]
    seen = {k for r in _complete(rows) for k in r["metrics"]}
    names += sorted(k for k in seen if any(w in k for w in _TRADEOFF_WORDS))
    return [n for n in dict.fromkeys(names) if n in seen][:limit]


def write_plots(out: Path, cfg: TuneConfig, rows: list[dict[str, Any]], best: int | None) -> None:
    """``sweep.png`` (objective over each parameter) and ``tradeoffs.png`` (parameters x metrics)."""
    done = _complete(rows)
    if not done:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = list(cfg.space)
    metrics = tradeoff_metrics(cfg, rows)
    for fname, ys in (("sweep.png", [str(cfg.objective)]), ("tradeoffs.png", metrics)):
        fig, axes = plt.subplots(len(ys), len(params), figsize=(3.2 * len(params), 2.8 * len(ys)),
                                 squeeze=False)
        for r_i, metric in enumerate(ys):
            for c_i, name in enumerate(params):
                ax = axes[r_i][c_i]
                for row in done:
                    x, y = row["params"].get(name), row["metrics"].get(metric, math.nan)
                    if x is None:
                        continue
                    style = "o" if row["feasible"] else "x"
                    color = "C3" if row["number"] == best else ("C0" if row["feasible"] else "0.5")
                    ax.plot(x, y, style, color=color, ms=9 if row["number"] == best else 5)
                if cfg.space[name].log:
                    ax.set_xscale("log")
                ax.set_xlabel(name)
                if c_i == 0:
                    ax.set_ylabel(metric)
                ax.grid(alpha=0.3)
        fig.suptitle(f"{cfg.objective} ({cfg.direction}); red = best, x = constraint violated", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=80)
        plt.close(fig)


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return "n/a" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def write_report(path: Path, cfg: TuneConfig, rows: list[dict[str, Any]], best: int | None) -> None:
    """The sweep report: settings, best trial, every trial sorted by objective, figures."""
    params = list(cfg.space)
    shown = tradeoff_metrics(cfg, rows)
    sign = 1.0 if cfg.direction == "minimize" else -1.0
    done = sorted(_complete(rows), key=lambda r: (not r["feasible"], sign * r["value"], r["number"]))
    failed = [r for r in rows if r["state"] != "COMPLETE"]
    lines = ["# musclenet tune", "",
             f"- objective: `{cfg.objective}` ({cfg.direction})",
             f"- constraints: {', '.join(f'`{c}`' for c in cfg.constraints) or 'none'}",
             "- searched: " + ", ".join(f"`{p.name}` in [{p.low:g}, {p.high:g}]{' (log)' if p.log else ''}"
                                         for p in cfg.space.values()),
             f"- fixed: {cfg.fixed or 'nothing'}; experiment overrides: {cfg.overrides or 'none'}; "
             f"seed {cfg.seed}; sampler: Optuna TPE ({cfg.startup} random start-up trials)",
             f"- trials: {len(done)} complete, {len(failed)} failed or interrupted", ""]
    if best is not None:
        lines += [f"Best: trial {best} (`best.toml`, load with `musclenet limb --params best.toml`).", ""]
    lines += ["| trial | feasible | " + " | ".join(params) + " | " + " | ".join(shown) + " |",
              "|---" * (2 + len(params) + len(shown)) + "|"]
    for r in done:
        mark = "**" if r["number"] == best else ""
        lines.append(f"| {mark}{r['number']}{mark} | {'yes' if r['feasible'] else 'no'} | "
                     + " | ".join(_fmt(r["params"].get(p)) for p in params) + " | "
                     + " | ".join(_fmt(r["metrics"].get(m)) for m in shown) + " |")
    for r in failed:
        lines.append(f"| {r['number']} | {r['state'].lower()} | " + " | ".join(_fmt(r['params'].get(p))
                                                                            for p in params)
                     + " | " + " | ".join("—" for _ in shown) + " |")
    lines += ["", "![objective over each parameter](sweep.png)", "",
              "![parameters against the runs' tension, drift and convergence metrics](tradeoffs.png)", ""]
    path.write_text("\n".join(lines))
