"""h(θ): joint posture -> base reference muscle lengths, from the model's own geometry.

For posture θ the muscle path length L(θ) comes from the MJCF (tendon kinematics). The muscle
should hold θ with tensions f that balance gravity around a chosen pretension; the elastic
element then stretches by Δn(f) (its law f = f0 (e^{kΔn} − 1)), so the motor's wire length is
w = L(θ) − Δn(f), and the stiffness law f = T_const + K (w − l_ref) gives the reference
l_ref = w − (f − T_const) / K. This is the same chain the simulated plant uses to settle its
initial posture, so h(θ_initial) reproduces the plant's initial references.

A real robot would replace this with a data-fitted map (Kawaharazuka et al., "online
learning of joint-muscle mapping"); anything with ``lengths(limb, q, pretension)`` will do.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class MuscleLengthMap(Protocol):
    """What the posture node needs from h."""

    def lengths(self, limb: str, q: FloatArray, pretension: float | None) -> FloatArray:
        """Base reference lengths (m) that hold ``limb`` at posture ``q`` (rad)."""
        ...


class ModelMuscleMap:
    """h(θ) from the simulated robot's MJCF and its elastic/motor laws (see module doc)."""

    def __init__(self, options: Mapping[str, str] | None = None) -> None:
        from musclenet.plant.musashi.mujoco_driver import MujocoDriver  # the model, not a simulation

        self._model = MujocoDriver.from_options(dict(options or {}))
        self._last: dict[str, tuple[bytes, float | None, FloatArray]] = {}

    def lengths(self, limb: str, q: FloatArray, pretension: float | None = None) -> FloatArray:
        """h(q), remembered per limb for the last (q, pretension): a held posture asks for the
        same value at every base tick, and one evaluation (kinematics, gravity, the active-set
        tension solve) costs 0.3–0.8 ms, on the lockstep critical path."""
        q = np.asarray(q, dtype=np.float64)
        key = q.tobytes()
        last = self._last.get(limb)
        if last is not None and last[0] == key and last[1] == pretension:
            return last[2].copy()
        ref = self._model.initial_references(limb, q, pretension)
        self._last[limb] = (key, pretension, ref.copy())
        return ref
