"""A robustness map's figures: per claim, the fraction of (seed, arm) runs where it holds over
the swept axes — a heatmap over two axes, a line over one — with the default value marked;
for a protective map with an ``impact_force`` axis also ``band.png``, each point's outcome
(``band.outcome``) over the forces."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from musclenet.nodes.lab.sweep.band import FORCE, OUTCOMES, outcome
from musclenet.nodes.lab.sweep.mapping import claim_grid


def _default_position(axis: dict[str, Any]) -> float | None:
    """Where the axis' default lies, in grid-index units (None: no default, or outside the grid)."""
    values = np.asarray(axis["values"], dtype=float)
    d = axis.get("default")
    if d is None or not values.min() <= d <= values.max() or len(values) < 2:
        return 0.0 if d is not None and len(values) == 1 and d == values[0] else None
    order = np.argsort(values)
    return float(np.interp(d, values[order], np.arange(len(values))[order]))


def _label(axis: dict[str, Any]) -> str:
    d = axis.get("default")
    where = f" in condition {axis['condition']}" if axis.get("condition") else ""
    return f"{axis['key']}{where} ({axis['kind']}; default {'—' if d is None else f'{d:g}'})"


def _ticks(values: list[float]) -> list[str]:
    return [f"{v:.4g}" for v in values]


def plot_claim(doc: dict[str, Any], claim: str, path: Path) -> None:
    """One claim's figure into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = claim_grid(doc, claim)
    axes = doc["axes"]
    runs = max((row["runs"] for row in doc["points"]), default=0)
    title = f"{claim}\nfraction of (seed, arm) runs where it holds ({runs} per point)"
    if len(axes) == 1:
        fig, ax = plt.subplots(figsize=(5.5, 3.6))
        x = np.asarray(axes[0]["values"], dtype=float)
        ax.plot(x, grid, "o-")
        if axes[0].get("default") is not None:
            ax.axvline(axes[0]["default"], color="C3", ls="--", label="default")
            ax.legend(fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(_label(axes[0]), fontsize=8)
        ax.set_ylabel("fraction holding")
        ax.grid(alpha=0.3)
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        # axis 0 (the first --grid) across, axis 1 up
        image = ax.imshow(grid.T, origin="lower", vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
        fig.colorbar(image, ax=ax, label="fraction holding")
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                text = "—" if np.isnan(grid[i, j]) else f"{grid[i, j]:.2f}"
                ax.text(i, j, text, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(grid.shape[0]), _ticks(axes[0]["values"]), fontsize=7, rotation=45)
        ax.set_yticks(range(grid.shape[1]), _ticks(axes[1]["values"]), fontsize=7)
        ax.set_xlabel(_label(axes[0]), fontsize=8)
        ax.set_ylabel(_label(axes[1]), fontsize=8)
        px, py = _default_position(axes[0]), _default_position(axes[1])
        if px is not None and py is not None:
            ax.plot(px, py, marker="*", ms=16, mfc="none", mec="k", mew=1.5, ls="", label="default")
            ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_band(doc: dict[str, Any], path: Path) -> None:
    """The protected band's figure into ``path`` (PNG): forces across, the other axis (if any)
    up, each cell coloured by its outcome; the default marked as in ``plot_claim``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    axes = doc["axes"]
    i_force = [a["key"] for a in axes].index(FORCE)
    shape = tuple(len(a["values"]) for a in axes)
    grid = np.zeros(shape, dtype=int)
    for flat, row in enumerate(doc["points"]):
        grid[np.unravel_index(flat, shape)] = outcome(row["metrics"])
    if len(axes) == 1:
        grid = grid[:, None]
    elif i_force == 1:
        grid = grid.T
    colours = ["white", "#d9d9d9", "#d7301f", "#fc8d59", "#1a9850", "#6a3d9a"]
    fig, ax = plt.subplots(figsize=(6.4, 3.2 + 0.25 * grid.shape[1]))
    ax.imshow(grid.T, origin="lower", cmap=ListedColormap(colours), vmin=-0.5, vmax=len(OUTCOMES) - 0.5,
              aspect="auto")
    force = axes[i_force]
    ax.set_xticks(range(grid.shape[0]), _ticks(force["values"]), fontsize=7, rotation=45)
    ax.set_xlabel(_label(force), fontsize=8)
    other = axes[1 - i_force] if len(axes) == 2 else None
    if other is not None:
        ax.set_yticks(range(grid.shape[1]), _ticks(other["values"]), fontsize=7)
        ax.set_ylabel(_label(other), fontsize=8)
    else:
        ax.set_yticks([])
    runs = max((row["runs"] for row in doc["points"]), default=0)
    ax.set_title(f"protected band of impact force: each point's outcome (majority of {runs} runs)",
                 fontsize=9)
    handles = [plt.Rectangle((0, 0), 1, 1, fc=c, ec="k", lw=0.5) for c in colours]
    ax.legend(handles, OUTCOMES, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_all(doc: dict[str, Any], out: Path) -> list[Path]:
    """Every claim of the map's experiment: ``out/claim_<id>.png``; and ``out/band.png`` when
    the map has a protected band."""
    paths = []
    for claim in doc["claims"]:
        path = out / f"claim_{claim}.png"
        plot_claim(doc, claim, path)
        paths.append(path)
    if doc.get("band") is not None:
        plot_band(doc, out / "band.png")
        paths.append(out / "band.png")
    return paths
