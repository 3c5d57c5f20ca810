"""``musclenet calibrate`` outputs: the fitted values (``fitted.toml``) and ``report.md``."""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from musclenet.nodes.lab.calibrate.calibrator import CalibrationConfig


def _f(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, int | float) and math.isfinite(v) else str(v)


def predict_command(plant: list[str], overrides: dict[str, float], seeds: str = "0") -> str:
    """The experiment command that runs the paper's four experiments, every condition (the
    reflex ones as predictions), at the fitted values (``arcs``, beyond the paper, left out)."""
    parts = ["uv run musclenet experiment all", "--conditions none,reflex,0,1,2,3", f"--seeds {seeds}"]
    parts += [f"--plant-set {p}" for p in plant]
    parts += [f"--set {k}={v!r}" for k, v in overrides.items()]
    return " ".join(parts) + " --out runs/calib-predict"


def write_fitted(path: Path, cfg: CalibrationConfig, number: int, value: float, plant: list[str],
                 overrides: dict[str, float], res: list[dict[str, Any]], counted: int) -> None:
    """The best trial's values: ``[plant]`` (``--plant-set``) and ``[experiment]`` (``--set``)
    tables, each residual as a comment."""
    searched = {p.name for p in cfg.preset.searched}
    lines = [f"# musclenet calibrate: best of {counted} trial(s): trial {number}, objective {value:.5g}",
             "# (sum(w r^2)/sum(w) over the no-reflex targets; r = normalised residual)",
             "# residuals:"]
    lines += [f"#   {r['metric']}: sim {_f(r['sim'])} vs paper {_f(r['paper'])} ({r['kind']}), "
              f"r = {r['residual']:+.3f}" for r in res]
    lines += ["# values marked 'held' were not searched (the preset's default)", "", "[plant]"]
    for item in plant:
        k, _, v = item.partition("=")
        lines.append(f"{k} = {v}" + ("" if k in searched else "  # held"))
    lines += ["", "[experiment]"]
    # a scoped key (postural.impact_force) is quoted: bare, TOML would read it as a nested table
    lines += [(f'"{k}"' if "." in k else k) + f" = {v!r}" + ("" if k in searched else "  # held")
              for k, v in overrides.items()]
    path.write_text("\n".join(lines) + "\n")


def write_report(path: Path, cfg: CalibrationConfig, rows: list[dict[str, Any]], best: int,
                 plant: list[str], overrides: dict[str, float]) -> None:
    """Targets with their sources, the best trial's residuals, the trials by objective, and the
    command that runs the reflex conditions as predictions at the fitted values."""
    done = sorted((r for r in rows if r["state"] == "COMPLETE"), key=lambda r: (r["objective"], r["number"]))
    failed = [r for r in rows if r["state"] == "FAIL"]
    best_row = next(r for r in rows if r["number"] == best)
    out = [f"# Calibration: {len(done)} complete trial(s), {len(failed)} failed", "",
           f"Best: trial {best}, objective {best_row['objective']:.4g}.", "",
           "| target | kind | paper | sim | scale | weight | residual |", "|---|---|---|---|---|---|---|"]
    for r in best_row["residuals"]:
        out.append(f"| `{r['metric']}` | {r['kind']} | {_f(r['paper'])} | {_f(r['sim'])} | "
                   f"{_f(r['scale'])} | {_f(r['weight'])} | {r['residual']:+.2f} |")
    out += ["", "Fitted values (searched) and held values:", "", "| name | where | value | range | fitted |",
            "|---|---|---|---|---|"]
    chosen = {item.partition("=")[0]: item.partition("=")[2] for item in plant}
    chosen.update({k: repr(v) for k, v in overrides.items()})
    for p in cfg.preset.params:
        out.append(f"| `{p.name}` | {p.where} | {_f(float(chosen.get(p.name, p.default)))} | "
                   f"{p.low:g}–{p.high:g}{' log' if p.log else ''} | {'yes' if p.fit else 'held'} |")
    names = [p.name for p in cfg.preset.searched]
    keys = [t.key for t in cfg.preset.targets]
    out += ["", "Trials by objective:", "",
            "| trial | objective | " + " | ".join(names) + " | "
            + " | ".join(k.split(".", 1)[1] for k in keys) + " |",
            "|" + "---|" * (2 + len(names) + len(keys))]
    for r in done:
        sims = {x["metric"]: x["sim"] for x in r["residuals"]}
        out.append(f"| {r['number']} | {r['objective']:.4g} | "
                   + " | ".join(_f(r["params"].get(n)) for n in names)
                   + " | " + " | ".join(_f(sims.get(k)) for k in keys) + " |")
    for r in failed:
        out.append(f"\nTrial {r['number']} failed: {r['error']}")
    out += ["", "Sources of the targets:", ""]
    out += [f"- `{t.key}`: {t.source}" for t in cfg.preset.targets]
    out += ["", "The reflex conditions at the fitted values (predictions, not fitted):", "", "```sh",
            predict_command(plant, overrides), "```", ""]
    path.write_text("\n".join(out))
