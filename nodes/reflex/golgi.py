"""The Golgi tendon reflex arc: relax (lengthen) a muscle whose tension is too high.

Pure (no Zenoh, clock or Rerun): a function of (state, sim time t, tensions, settings).

Behaviour, per muscle i, on each frame it is given (sim time t, tension f):

* demand: over = f − threshold. If over > 0 (strictly), the muscle asks for a relaxation of
  ``gain`` · over m, capped at ``relax`` m; with ``gain`` = 0, for ``relax`` m at once (the
  fixed form). Otherwise the demand is 0.
* time course: the relaxation in force is r(t) = level · (1 − (t − t_level) / recovery),
  clipped to [0, level]: it never falls faster than linearly to 0 over ``recovery`` s. When
  the demand is >= r(t) (and > 0), level and t_level are set to (demand, t) and recovery to
  the current ``recovery`` — so while the tension stays above the threshold the relaxation
  follows the demand upward and holds it, and once the tension has dropped it returns to 0
  at t_level + recovery. The offset is +r(t) (positive = lengthened).
* onset: a muscle whose relaxation was 0 and is raised this frame is an onset (one
  ``ReflexEvent`` of kind "golgi"); a relaxation in progress produces no further events.
* disabled: no new demand; relaxations in progress finish their recovery (no step).
* parameter changes: a relaxation keeps the recovery time it was raised with.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from musclenet.nodes.reflex.ramp import BoolArray, FloatArray, Ramps


@dataclass(frozen=True)
class GolgiSettings:
    """The Golgi arc's parameters (SI: N, m per N, m, s)."""

    enabled: bool = False
    threshold: float = 150.0
    gain: float = 1e-4
    relax: float = 0.010
    recovery: float = 0.5


@dataclass(frozen=True, eq=False)
class GolgiState(Ramps):
    """Per-muscle relaxation (ramps that lengthen the reference): ``amplitude`` is the level it
    was last raised to at ``t_start``, ``duration`` the recovery it was raised with. Never
    mutated."""

    @classmethod
    def initial(cls, n_muscles: int) -> GolgiState:
        return cls(**Ramps.idle(n_muscles))

    def active(self, t: float) -> BoolArray:
        """Muscles whose relaxation is not yet back to 0 at time ``t`` (a zero level is idle)."""
        return super().active(t) & (self.amplitude > 0.0)


@dataclass(frozen=True, eq=False)
class GolgiResult:
    """One frame's outcome: next state, offsets at the frame's time, onsets."""

    state: GolgiState
    offsets: FloatArray
    onsets: tuple[tuple[int, float, float], ...]  # (muscle index, tension over threshold N, relaxation m)


def demand(tension: FloatArray, settings: GolgiSettings) -> FloatArray:
    """The relaxation (m) each muscle's tension asks for right now."""
    over = np.asarray(tension, dtype=np.float64) - settings.threshold
    if not settings.enabled:
        return np.zeros_like(over)
    if settings.gain > 0.0:
        wanted = np.minimum(settings.gain * over, settings.relax)
    else:
        wanted = np.full_like(over, settings.relax)
    return np.where(over > 0.0, wanted, 0.0)


def step(state: GolgiState, t: float, tension: FloatArray, settings: GolgiSettings) -> GolgiResult:
    """Advance the Golgi arc by one frame (sim time ``t``, tensions in N)."""
    want = demand(tension, settings)
    current = state.offsets(t)
    raise_ = (want > 0.0) & (want >= current)
    if not raise_.any():
        return GolgiResult(state=state, offsets=current, onsets=())
    new = GolgiState(**state.restarted(raise_, t, want[raise_], settings.recovery))
    fresh = np.flatnonzero(raise_ & (current <= 0.0))
    onsets = tuple((int(i), float(tension[i] - settings.threshold), float(want[i])) for i in fresh)
    return GolgiResult(state=new, offsets=new.offsets(t), onsets=onsets)
