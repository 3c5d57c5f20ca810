"""``SyntheticDriver``: any number of limbs and muscles, and reflexes on a timetable (benchmarks).

No physics: each muscle's measured length equals the reference last written; tension is
``base_tension`` except that every ``jump_every`` ticks one muscle per limb (round robin)
reads ``jump`` N more for exactly one tick. With C′ below ``jump`` every such frame
triggers exactly one reflex (no inhibition map), so a benchmark knows which frames must
produce one. Options (``--set key=value``): ``limbs``, ``muscles``, ``joints``,
``jump_every`` (ticks, 0: never), ``jump`` (N), ``base_tension`` (N), ``control_hz``.

    musclenet plant --driver synthetic --set limbs=8 --set muscles=20 --set jump_every=10
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from musclenet.plant.driver import (
    DescribedDriver,
    DriverError,
    FloatArray,
    LimbDescription,
    LimbState,
    RobotDescription,
)


@dataclass(frozen=True)
class SyntheticConfig:
    limbs: int = 2
    muscles: int = 10
    joints: int = 2
    control_hz: float = 500.0
    jump_every: int = 10  # ticks between tension jumps (0: none)
    jump: float = 50.0  # N
    base_tension: float = 30.0  # N
    length: float = 0.25  # m, initial reference
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.limbs <= 64 or not 1 <= self.muscles <= 512 or not 0 <= self.joints <= 64:
            raise ValueError("synthetic: need 1..64 limbs, 1..512 muscles, 0..64 joints")
        if self.control_hz <= 0 or self.jump_every < 0:
            raise ValueError("synthetic: control_hz must be > 0 and jump_every >= 0")


def limb_names(n: int) -> tuple[str, ...]:
    """``left_arm``, ``right_arm`` for two limbs (drop-in for the demo), else ``limb0``..."""
    return ("left_arm", "right_arm") if n == 2 else tuple(f"limb{i}" for i in range(n))


class SyntheticDriver(DescribedDriver):
    """See the module docstring."""

    def __init__(self, config: SyntheticConfig | None = None) -> None:
        self.cfg = c = config or SyntheticConfig()
        m = c.muscles
        self._names = limb_names(c.limbs)
        self._desc = RobotDescription(
            robot="synthetic",
            limbs=tuple(LimbDescription(
                name=name, muscle_names=tuple(f"m{i}" for i in range(m)),
                muscle_numbers=tuple(range(1, m + 1)),
                joint_names=tuple(f"{name}_j{j}" for j in range(c.joints)),
                joint_lower=(-3.0,) * c.joints, joint_upper=(3.0,) * c.joints,
                length_min=(0.05,) * m, length_max=(0.6,) * m,
                max_length_rate=1.0, max_tension=1000.0) for name in self._names),
            control_hz=c.control_hz, physics_hz=c.control_hz, extra={"seed": c.seed})
        self._ref = {name: np.full(m, c.length) for name in self._names}
        self._base = np.full(m, c.base_tension)
        self._q = np.zeros(c.joints)
        self._active = False

    @classmethod
    def from_options(cls, options: Mapping[str, str]) -> SyntheticDriver:
        kinds = {f.name: f.type for f in fields(SyntheticConfig)}
        kw: dict[str, float | int] = {}
        for key, value in options.items():
            if key == "physics_hz":
                continue
            if key not in kinds:
                raise ValueError(f"SyntheticDriver: unknown option {key!r} (known: {sorted(kinds)})")
            kw[key] = int(value) if kinds[key] in ("int", int) else float(value)
        return cls(SyntheticConfig(**kw))  # type: ignore[arg-type]

    def jump_tick(self, seq: int) -> bool:
        """Whether the frame of tick ``seq`` carries a tension jump."""
        e = self.cfg.jump_every
        return e > 0 and seq > 0 and seq % e == 0

    def write(self, t: float, dt: float, commands: dict[str, FloatArray]) -> dict[str, FloatArray]:
        if not self._active:
            raise DriverError("SyntheticDriver is not active")
        for name, ref in commands.items():
            if name not in self._ref:
                raise DriverError(f"unknown limb {name!r}")
            self._ref[name] = np.asarray(ref, dtype=np.float64).copy()
        return {name: ref.copy() for name, ref in self._ref.items()}

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        if not self._active:
            raise DriverError("SyntheticDriver is not active")
        seq = round(t * self.cfg.control_hz)
        jump = self.jump_tick(seq)
        muscle = (seq // max(self.cfg.jump_every, 1)) % self.cfg.muscles
        out = {}
        for name in self._names:
            f = self._base.copy()
            if jump:
                f[muscle] += self.cfg.jump
            out[name] = LimbState(tension=f, length=self._ref[name].copy(), joint_angle=self._q.copy())
        return out
