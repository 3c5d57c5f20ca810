"""The driver boundary: what the plant process needs from any robot, simulated or real.

Shaped after ros2_control's ``SystemInterface`` and lerobot's ``Robot``: an explicit
lifecycle, ``read(t, dt)`` / ``write(t, dt, commands)`` with time injected by the caller, and
a static description. Drivers know nothing of Zenoh; the plant process does all messaging,
pacing, safety and the watchdog around them.

Time: the plant calls ``write`` then ``read`` once per control tick. ``read(t, dt)`` returns
the robot's state at time ``t``; a simulated driver integrates its physics over the ``dt``
seconds since the previous read with the references last written, a real driver just samples
its sensors. All quantities are SI: m, N, rad, s.
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from musclenet.protocol.keys import is_name
from musclenet.protocol.messages import LimbInfo, limb_named

FloatArray = npt.NDArray[np.float64]


class DriverError(RuntimeError):
    """A driver could not do what was asked (bad lifecycle order, hardware fault...)."""


class DisturbanceNotSupported(DriverError):
    """The driver cannot apply this kind of disturbance (e.g. a real robot and a 'drop')."""


#: One independently reflexing limb: muscles, joints, limits, inhibition map. It is the
#: protocol's ``LimbInfo`` itself, so a driver's description goes on the wire unchanged.
LimbDescription = LimbInfo


def steps_per_tick(control_hz: float, physics_hz: float, rel_tol: float = 1e-6) -> int:
    """Physics steps per control tick: ``physics_hz / control_hz``, which must be a whole number.

    Like dm_control's ``compute_n_steps``: a ratio that is not an integer (e.g. 2000 / 300)
    or below 1 (100 / 500: no step at all per tick) raises ``ValueError`` saying so.
    """
    if not (math.isfinite(control_hz) and math.isfinite(physics_hz)) or control_hz <= 0 or physics_hz <= 0:
        raise ValueError(f"rates must be finite and > 0 Hz, got control_hz={control_hz!r}, "
                         f"physics_hz={physics_hz!r}")
    ratio = physics_hz / control_hz
    n = round(ratio)
    if n < 1 or abs(ratio - n) > rel_tol * ratio:
        raise ValueError(f"physics_hz ({physics_hz:g}) must be a whole multiple (>= 1) of control_hz "
                         f"({control_hz:g}); the ratio is {ratio:.6g}. Use e.g. --physics-hz "
                         f"{max(1, math.ceil(ratio - rel_tol)) * control_hz:g}")
    return n


@dataclass(frozen=True)
class RobotDescription:
    """What a driver drives: its limbs and the rates it was built for.

    ``robot``: the robot's name, a key segment (lowercase letters, digits, ``_``, ``-``). The
    plant serves the robot under its ``--robot`` key segment and warns when it differs from
    this name. ``limbs``: one ``LimbDescription`` per independently reflexing limb (a list is
    accepted). ``control_hz``: read/write ticks per second. ``physics_hz``: simulation steps
    per second, a whole multiple of ``control_hz`` (hardware: equal to it). ``extra``: free
    information (e.g. the seed), not sent on the wire. Construction checks all of this and
    raises ``ValueError``/``TypeError`` naming the field.
    """

    robot: str
    limbs: tuple[LimbDescription, ...]
    control_hz: float  # rate of read/write ticks
    physics_hz: float  # simulation step rate (equal to control_hz for hardware)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not is_name(self.robot):
            raise ValueError(f"RobotDescription.robot {self.robot!r} must be a key segment: 1-63 "
                             "lowercase letters, digits, '_' or '-'")
        if isinstance(self.limbs, LimbDescription):
            raise TypeError("RobotDescription.limbs must be a sequence of LimbDescription, not one")
        object.__setattr__(self, "limbs", tuple(self.limbs))
        for i, limb in enumerate(self.limbs):
            if not isinstance(limb, LimbDescription):
                raise TypeError(f"RobotDescription.limbs[{i}] is a {type(limb).__name__}, not a "
                                "LimbDescription (musclenet.plant.driver.LimbDescription)")
        if not self.limbs:
            raise ValueError("RobotDescription.limbs is empty: describe at least one limb")
        steps_per_tick(self.control_hz, self.physics_hz)

    def limb(self, name: str) -> LimbDescription:
        return limb_named(self.limbs, name)


@dataclass(frozen=True)
class LimbState:
    """One limb's sensor readings at one instant (what the plant turns into a sensor frame).

    ``joint_angle`` is for evaluation only (potentiometers on Musashi); reflex arcs must not
    use it.
    """

    tension: FloatArray  # N, per muscle (load cell)
    length: FloatArray  # m, per muscle (motor encoder)
    joint_angle: FloatArray  # rad, per joint (potentiometer, noisy)


@dataclass(frozen=True)
class BodyPoseState:
    """World poses of a robot's rigid bodies at one instant (what the plant sends as BodyPoses).

    ``pos`` is (n, 3) in m, ``quat`` (n, 4) unit quaternions w x y z, row i for ``names[i]``.
    """

    names: tuple[str, ...]
    pos: FloatArray
    quat: FloatArray


@dataclass(frozen=True)
class Disturbance:
    """A request to disturb the robot; ``kind`` picks the meaning of ``params`` (SI units).

    Kinds the MuJoCo driver knows (see plant/README.md): ``impact``, ``drop``, ``dumbbell``,
    ``fix_upper_arm``, ``release``.
    """

    kind: str
    limb: str = ""
    params: dict[str, float] = field(default_factory=dict)


class Driver(abc.ABC):
    """A robot the plant process can run: lifecycle, read, write, description."""

    @abc.abstractmethod
    def describe(self) -> RobotDescription:
        """The static description; valid before ``configure``."""

    def configure(self) -> None:
        """Allocate resources / open hardware. Called once, before ``activate``."""

    def activate(self) -> None:
        """Start accepting ``write`` and producing ``read``."""

    def deactivate(self) -> None:
        """Stop motion safely (hold the last references); may be re-activated."""

    def close(self) -> None:
        """Release everything; the driver is unusable afterwards."""

    @abc.abstractmethod
    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        """The state of every limb at time ``t`` (``dt`` seconds after the previous read)."""

    @abc.abstractmethod
    def write(self, t: float, dt: float, commands: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """Apply reference muscle lengths (m) per limb; return what was actually applied.

        Limbs missing from ``commands`` keep their previous reference. The returned arrays
        are the references after the driver's own validation and clamping.
        """

    def disturb(self, request: Disturbance) -> None:
        """Apply a disturbance at the current time; default: not supported."""
        raise DisturbanceNotSupported(f"{type(self).__name__} cannot apply {request.kind!r}")

    def body_poses(self) -> BodyPoseState | None:
        """World poses of the bodies at the last ``read``, if the driver knows them; optional.

        Default ``None`` (a real robot measures joints, not bodies): the plant then sends no
        BodyPoses and viewers pose their model from the frames' joint angles.
        """
        return None


class DescribedDriver(Driver):
    """A driver whose description is fixed when it is built and whose lifecycle is a flag.

    Subclasses set ``self._desc`` in ``__init__``; ``describe`` returns it and
    ``activate``/``deactivate`` switch ``self._active`` (False until activated), which their
    ``read``/``write`` check.
    """

    _desc: RobotDescription
    _active: bool = False

    def describe(self) -> RobotDescription:
        return self._desc

    def activate(self) -> None:
        self._active = True

    def deactivate(self) -> None:
        self._active = False
