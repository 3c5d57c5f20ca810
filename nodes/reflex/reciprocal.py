"""Reciprocal innervation: a muscle's stretch reflex relaxes its antagonists.

Pure (no Zenoh, clock or Rerun). The arc has no sensor input of its own: it is driven by the
stretch arc's triggers (``nodes/reflex/arcs.py`` passes them, through the arc's delay line).

Behaviour: when agonist i's stretch reflex is applied (at sim time t), every antagonist j of
i (``LimbInfo.antagonists[i]``) that is not *excluded* (the composition excludes muscles in a
stretch reflex of their own) is lengthened by ``relax`` m at once, and the offset returns to
0 linearly, reaching exactly 0 at t + ``time`` (active while elapsed < time − 1 ns). A new
trigger on a muscle already relaxing restarts it at full ``relax`` (relaxations do not add).
Several agonists naming the same antagonist on one tick give one relaxation, attributed to
the lowest-indexed agonist. ``relax`` = 0 or disabled: nothing starts; relaxations in
progress finish (no step). A relaxation keeps the amount and time it started with.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from musclenet.nodes.reflex.ramp import BoolArray, Ramps
from musclenet.nodes.reflex.stretch import index_matrix


@dataclass(frozen=True, eq=False)
class RecipSettings:
    """``antagonists[i, j]``: j is an antagonist of i (j != i)."""

    antagonists: BoolArray
    enabled: bool = False
    relax: float = 0.005  # m
    time: float = 0.5  # s

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[int]], n_muscles: int, enabled: bool = False,
                  relax: float = 0.005, time: float = 0.5) -> RecipSettings:
        """From per-muscle antagonist index lists (``LimbInfo.antagonists``; empty = none)."""
        return cls(antagonists=index_matrix(rows, n_muscles, "antagonist"), enabled=enabled,
                   relax=relax, time=time)


@dataclass(frozen=True, eq=False)
class RecipState(Ramps):
    """Per-muscle relaxation in progress (ramps that lengthen the reference). Never mutated."""

    @classmethod
    def initial(cls, n_muscles: int) -> RecipState:
        return cls(**Ramps.idle(n_muscles))


def start(state: RecipState, t: float, agonists: Sequence[tuple[int, float]], excluded: BoolArray,
          settings: RecipSettings) -> tuple[RecipState, tuple[tuple[int, int, float], ...]]:
    """Relax the antagonists of ``agonists`` ((index, trigger Δ), any order) at time ``t``.

    Returns the new state and the onsets (antagonist index, agonist index, agonist's Δ).
    """
    if not settings.enabled or settings.relax <= 0.0 or not agonists:
        return state, ()
    chosen: dict[int, tuple[int, float]] = {}
    for i, delta in sorted(agonists):
        for j in np.flatnonzero(settings.antagonists[i] & ~excluded):
            chosen.setdefault(int(j), (i, delta))
    if not chosen:
        return state, ()
    idx = np.array(sorted(chosen))
    onsets = tuple((j, chosen[j][0], chosen[j][1]) for j in sorted(chosen))
    return RecipState(**state.restarted(idx, t, settings.relax, settings.time)), onsets
