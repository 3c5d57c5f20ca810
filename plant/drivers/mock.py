"""``MockDriver``: a deterministic stand-in robot for tests of everything above the driver.

No physics. Per muscle the measured length follows the reference at most ``max_length_rate``
per second; tension is a linear spring of how far the wire is wound in from its rest length,
``f = max(0, base_tension + stiffness · (rest_length − length)) + scripted offsets``; joint
angles stay at the initial posture. Scripted tension steps (``add_tension_step``) let tests
provoke Δf jumps at chosen times. Same description shape as ``MujocoDriver`` (from the muscle
table and the MJCF joint limits), without loading MuJoCo.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from musclenet.plant.driver import (
    DescribedDriver,
    DriverError,
    FloatArray,
    LimbDescription,
    LimbState,
    RobotDescription,
)
from musclenet.plant.musashi import mjcf_gen, muscle_table

LIMBS = ("left_arm", "right_arm")
PREFIX = {"left_arm": "left", "right_arm": "right"}


@dataclass(frozen=True)
class MockConfig:
    """Mock parameters (SI)."""

    control_hz: float = 500.0
    seed: int = 0
    rest_length: float = 0.25  # m, every muscle's initial reference and length
    length_min: float = 0.05  # m
    length_max: float = 0.60  # m
    max_length_rate: float = 0.12  # m/s
    max_tension: float = 500.0  # N
    base_tension: float = 30.0  # N at rest length
    stiffness: float = 5000.0  # N/m
    tension_noise: float = 0.0  # N std, seeded


@dataclass(frozen=True)
class _Step:
    t: float
    limb: str
    muscle: int
    delta: float


class MockDriver(DescribedDriver):
    """Mirrors commands to states; see module docstring."""

    def __init__(self, config: MockConfig | None = None) -> None:
        self.cfg = config or MockConfig()
        self.table = muscle_table.load()
        n = len(self.table.muscles)
        joints = mjcf_gen.SHOULDER_JOINTS + (mjcf_gen.ELBOW_P, mjcf_gen.ELBOW_Y)
        self._desc = RobotDescription(
            robot="musashi",  # stands in for the MuJoCo Musashi; PlantInfo.driver tells them apart
            limbs=tuple(
                LimbDescription(
                    name=limb,
                    muscle_names=self.table.names,
                    muscle_numbers=self.table.numbers,
                    joint_names=tuple(f"{PREFIX[limb]}_{j[0]}" for j in joints),
                    joint_lower=tuple(float(j[2]) for j in joints),
                    joint_upper=tuple(float(j[3]) for j in joints),
                    length_min=(self.cfg.length_min,) * n,
                    length_max=(self.cfg.length_max,) * n,
                    max_length_rate=self.cfg.max_length_rate,
                    max_tension=self.cfg.max_tension,
                    inhibition=self.table.inhibition_indices(),
                    antagonists=self.table.antagonist_indices(),
                )
                for limb in LIMBS
            ),
            control_hz=self.cfg.control_hz,
            physics_hz=self.cfg.control_hz,
            extra={"seed": self.cfg.seed},
        )
        self._steps: list[_Step] = []
        self._reset()

    @classmethod
    def from_options(cls, options: Mapping[str, str]) -> MockDriver:
        """Build from string options (``seed``, ``control_hz``; ``physics_hz`` is ignored)."""
        kw: dict[str, float | int] = {}
        for key, value in options.items():
            if key == "seed":
                kw["seed"] = int(value)
            elif key == "physics_hz":
                continue
            elif key in MockConfig.__dataclass_fields__:
                kw[key] = float(value)
            else:
                raise ValueError(f"MockDriver: unknown option {key!r}")
        return cls(MockConfig(**kw))  # type: ignore[arg-type]

    def _reset(self) -> None:
        n = len(self.table.muscles)
        self._ref = {limb: np.full(n, self.cfg.rest_length) for limb in LIMBS}
        self._len = {limb: np.full(n, self.cfg.rest_length) for limb in LIMBS}
        self._q = {limb: np.array([0.0, 0.0, 0.0, -1.57, 0.0]) for limb in LIMBS}
        self._rng = np.random.default_rng(self.cfg.seed)
        self._t = 0.0
        self._active = False

    def add_tension_step(self, t: float, limb: str, muscle_index: int, delta: float) -> None:
        """From time ``t`` on, add ``delta`` N to muscle ``muscle_index`` (0-based) of ``limb``."""
        if limb not in LIMBS or not 0 <= muscle_index < len(self.table.muscles):
            raise DriverError(f"bad tension step target {limb!r}/{muscle_index}")
        self._steps.append(_Step(float(t), limb, int(muscle_index), float(delta)))

    def write(self, t: float, dt: float, commands: dict[str, FloatArray]) -> dict[str, FloatArray]:
        if not self._active:
            raise DriverError("MockDriver is not active")
        n = len(self.table.muscles)
        checked = {}
        for limb, cmd in commands.items():
            if limb not in LIMBS:
                raise DriverError(f"unknown limb {limb!r}")
            arr = np.asarray(cmd, dtype=np.float64)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise DriverError(f"{limb}: need {n} finite lengths, got {arr!r}")
            checked[limb] = np.clip(arr, self.cfg.length_min, self.cfg.length_max)
        for limb, arr in checked.items():
            self._ref[limb] = arr
        return {limb: self._ref[limb].copy() for limb in LIMBS}

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        if not self._active:
            raise DriverError("MockDriver is not active")
        self._t = float(t)
        step = self.cfg.max_length_rate * max(float(dt), 0.0)
        out = {}
        for limb in LIMBS:
            self._len[limb] += np.clip(self._ref[limb] - self._len[limb], -step, step)
            f = self.cfg.base_tension + self.cfg.stiffness * (self.cfg.rest_length - self._len[limb])
            for s in self._steps:
                if s.limb == limb and self._t >= s.t:
                    f[s.muscle] += s.delta
            if self.cfg.tension_noise:
                f = f + self._rng.normal(0.0, self.cfg.tension_noise, f.shape)
            out[limb] = LimbState(
                tension=np.clip(f, 0.0, self.cfg.max_tension),
                length=self._len[limb].copy(),
                joint_angle=self._q[limb].copy(),
            )
        return out
