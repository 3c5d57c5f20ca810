"""The nonlinear elastic element in series with each muscle wire (tension only).

f(Δn) = f0 · (exp(k·Δn) − 1) for Δn > 0, 0 when slack (Δn ≤ 0), where Δn = tendon path length
− motor-side (wound-out) wire length. The element cannot pass more than ``f_max``: beyond that
the motor is back-driven (see motor.py), so Δn never exceeds ``dn_max`` = elongation(f_max).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from musclenet.plant.driver import FloatArray


@dataclass(frozen=True)
class ElasticElement:
    """Exponential, tension-only spring. f0 in N, k in 1/m, f_max in N."""

    f0: float
    k: float
    f_max: float

    def __post_init__(self) -> None:
        if not (self.f0 > 0 and self.k > 0 and self.f_max > 0):
            raise ValueError(f"elastic element needs f0, k, f_max > 0, got {self}")

    @property
    def dn_max(self) -> float:
        """Elongation (m) at the maximum tension."""
        return float(np.log1p(self.f_max / self.f0) / self.k)

    def tension(self, dn: FloatArray | float) -> FloatArray:
        """Tension (N) at elongation ``dn`` (m); 0 when slack, clipped at ``f_max``."""
        x = np.clip(np.asarray(dn, dtype=np.float64), 0.0, self.dn_max)
        return self.f0 * np.expm1(self.k * x)

    def elongation(self, f: FloatArray | float) -> FloatArray:
        """Elongation (m) that carries tension ``f`` (N); inverse of ``tension`` on [0, f_max]."""
        x = np.clip(np.asarray(f, dtype=np.float64), 0.0, self.f_max)
        return np.log1p(x / self.f0) / self.k

    def stiffness(self, f: FloatArray | float) -> FloatArray:
        """df/dΔn (N/m) at tension ``f``: k·(f + f0)."""
        return self.k * (np.asarray(f, dtype=np.float64) + self.f0)
