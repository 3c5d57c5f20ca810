"""The force profile of a forearm impact: the fraction of its peak force at each time.

Two profiles, both zero at the start and (but see the last case below) at the end of the
impact (``duration`` s):

* **half-sine** (``rise_time=None``, the default): ``sin(π t / D)``. Its rise time (to the
  peak) is fixed at ``D/2``; its steepest slope, at the start, is ``π F / D``. The classic
  model of a short elastic impact.
* **raised-cosine rise and fall** (``rise_time=t_r``, 0 < t_r < D): a raised-cosine rise to
  the peak over ``t_r``, then a raised-cosine fall over the remaining ``D − t_r``:

      s(t) = (1 − cos(π t / t_r)) / 2                 for 0 ≤ t ≤ t_r
      s(t) = (1 + cos(π (t − t_r) / (D − t_r))) / 2   for t_r < t ≤ D

  A hand strike: the contact force builds up over a few ms as the hand's soft tissue
  compresses and decays more slowly as the arm recoils. The rise's steepest slope, at
  mid-rise, is ``π F / (2 t_r)`` (equal to the half-sine's when ``t_r = D/2``), the fall's
  ``π F / (2 (D − t_r))``; for ``t_r ≤ D/2`` (the slow-decay strike) the rise is the steeper,
  so the rise time alone sets how fast the force, and so the wires' tension, changes per
  sample. The impulse is ``F D / 2`` whatever ``t_r`` is (the half-sine's is ``2 F D / π``),
  so varying the rise time does not change how hard the arm is hit overall.

  A rise time of ``D`` or more is cut to ``D``: the force then rises over the whole impact
  and ends at its peak, dropping to zero at once (no fall; impulse ``F D / 2`` still).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImpactProfile:
    """Fraction of the peak force over an impact; ``rise_time`` None = half-sine."""

    rise_time: float | None = None  # s

    def __post_init__(self) -> None:
        if self.rise_time is not None and not self.rise_time > 0:
            raise ValueError(f"impact rise_time must be > 0 s (or None), got {self.rise_time}")

    def rise(self, duration: float) -> float:
        """Time (s) from the start of an impact of ``duration`` s to its peak."""
        if self.rise_time is None:
            return 0.5 * duration
        return min(self.rise_time, duration)

    def fraction(self, t: float, duration: float) -> float:
        """Fraction of the peak force at ``t`` s after the start (0 outside [0, duration])."""
        if t < 0.0 or t > duration:
            return 0.0
        if self.rise_time is None:  # as np.sin(np.pi * s) always was: bit-identical to before
            return float(np.sin(np.pi * (t / duration)))
        tr = self.rise(duration)
        if t <= tr:
            return 0.5 * (1.0 - math.cos(math.pi * t / tr))
        fall = duration - tr
        return 0.5 * (1.0 + math.cos(math.pi * (t - tr) / fall)) if fall > 0 else 0.0
