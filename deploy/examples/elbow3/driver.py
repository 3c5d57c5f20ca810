"""``Elbow3Driver``: a hypothetical robot elbow (1 joint, 3 wire muscles) behind the Driver API.

This is the worked example of docs/drivers.md. A real lab would replace the body of
``_physics`` / ``read`` / ``write`` with calls to its motor and load-cell drivers; the rest
(description, lifecycle, option parsing, validation) stays as it is.

The simulated robot, SI units throughout: a forearm (inertia ``inertia``, viscous damping,
gravity torque m g l sin q) on one hinge ``elbow_flex`` (q = 0: hanging, q grows with
flexion). Muscle i has a constant moment arm r_i (flexors > 0: biceps, brachialis;
extensor < 0: triceps), so its path length is L_i(q) = L0_i - r_i q. A motor winds its wire
to the reference length at most ``v_max`` m/s; the wire reaches the bone through a linear
spring, tension f_i = k max(0, L_i(q) - w_i). Sensors: tension (+ seeded noise), the wound
length w_i (encoder) and q (+ noise).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

import numpy as np

from musclenet.plant.driver import (
    Disturbance,
    DisturbanceNotSupported,
    Driver,
    DriverError,
    FloatArray,
    LimbDescription,
    LimbState,
    RobotDescription,
    steps_per_tick,
)

LIMB = "elbow"
MUSCLES = ("biceps", "brachialis", "triceps")
MOMENT_ARMS = np.array([0.030, 0.020, -0.025])  # m; > 0 flexes the elbow
REST_LENGTHS = np.array([0.30, 0.22, 0.28])  # m, path lengths at q = 0
Q_RANGE = (0.0, 2.4)  # rad


@dataclass(frozen=True)
class Elbow3Config:
    """The robot's parameters (SI). Every field is a ``--set`` option."""

    control_hz: float = 500.0
    physics_hz: float = 2000.0
    seed: int = 0
    q0: float = 1.2  # rad, initial posture
    holding_tension: float = 60.0  # N, flexor tension at q0 (the extensor balances gravity)
    stiffness: float = 3000.0  # N/m, series spring
    v_max: float = 0.10  # m/s, motor speed limit
    max_tension: float = 300.0  # N
    inertia: float = 0.05  # kg m^2
    damping: float = 0.3  # N m s
    mass_lever: float = 0.22  # kg m: forearm mass x distance to its centre of mass
    tension_noise: float = 0.2  # N std
    angle_noise: float = 0.001  # rad std


class Elbow3Driver(Driver):
    """One limb ``elbow``: 3 muscles, 1 joint (see module docstring)."""

    def __init__(self, config: Elbow3Config | None = None) -> None:
        self.cfg = cfg = config or Elbow3Config()
        steps_per_tick(cfg.control_hz, cfg.physics_hz)  # ValueError unless a whole number >= 1
        paths = [REST_LENGTHS - MOMENT_ARMS * q for q in Q_RANGE]
        lo = np.minimum(*paths) - cfg.max_tension / cfg.stiffness - 0.01
        hi = np.maximum(*paths) + 0.02
        self._desc = RobotDescription(
            robot="elbow3",
            limbs=(LimbDescription(
                name=LIMB, muscle_names=MUSCLES, muscle_numbers=(1, 2, 3), joint_names=("elbow_flex",),
                joint_lower=(Q_RANGE[0],), joint_upper=(Q_RANGE[1],),
                length_min=tuple(float(x) for x in lo), length_max=tuple(float(x) for x in hi),
                max_length_rate=cfg.v_max, max_tension=cfg.max_tension,
                inhibition=((2,), (2,), (0, 1)),  # a flexor's reflex inhibits the extensor and back
                antagonists=((2,), (2,), (0, 1))),),
            control_hz=cfg.control_hz, physics_hz=cfg.physics_hz, extra={"seed": cfg.seed})
        self._lo, self._hi = lo, hi
        self._active = False
        self._configured = False

    @classmethod
    def from_options(cls, options: Mapping[str, str]) -> Elbow3Driver:
        """``--set name=value`` for any ``Elbow3Config`` field (``seed`` is an int)."""
        known = {f.name for f in fields(Elbow3Config)}
        unknown = set(options) - known
        if unknown:
            raise ValueError(f"Elbow3Driver: unknown option(s) {sorted(unknown)}; known: {sorted(known)}")
        kw = {k: int(v) if k == "seed" else float(v) for k, v in options.items()}
        return cls(replace(Elbow3Config(), **kw))

    def describe(self) -> RobotDescription:
        return self._desc

    # -- lifecycle ----------------------------------------------------------------------------
    def configure(self) -> None:
        """A real robot would open its bus here. The simulation sets its initial state."""
        cfg = self.cfg
        self._rng = np.random.default_rng(cfg.seed)
        self.q, self.qd = cfg.q0, 0.0
        gravity = cfg.mass_lever * 9.81 * np.sin(cfg.q0)
        f = np.array([cfg.holding_tension, cfg.holding_tension, 0.0])
        f[2] = (MOMENT_ARMS[:2] @ f[:2] - gravity) / -MOMENT_ARMS[2]
        if f[2] < 0:
            raise DriverError("holding_tension too low to hold q0 against gravity")
        self.w = REST_LENGTHS - MOMENT_ARMS * cfg.q0 - f / cfg.stiffness  # wound wire lengths
        self.ref = self.w.copy()
        self._torque_pulses: list[tuple[float, float]] = []  # (remaining s, N m)
        self._configured = True

    def activate(self) -> None:
        if not self._configured:
            self.configure()
        self._active = True

    def deactivate(self) -> None:
        self._active = False  # the motors hold their last reference

    # -- I/O ------------------------------------------------------------------------------------
    def _need_active(self) -> None:
        if not self._active:
            raise DriverError("Elbow3Driver is not active: call configure() and activate() first")

    def write(self, t: float, dt: float, commands: dict[str, FloatArray]) -> dict[str, FloatArray]:
        """Wrong limb/shape or non-finite values raise DriverError (nothing applied); values
        outside the limits are clamped. Returns the references after clamping."""
        self._need_active()
        for limb, cmd in commands.items():
            if limb != LIMB:
                raise DriverError(f"unknown limb {limb!r}; this robot has {LIMB!r}")
            arr = np.asarray(cmd, dtype=np.float64)
            if arr.shape != (3,) or not np.isfinite(arr).all():
                raise DriverError(f"{LIMB}: need 3 finite reference lengths, got {arr!r}")
            self.ref = np.clip(arr, self._lo, self._hi)
        return {LIMB: self.ref.copy()}

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        self._need_active()
        n = int(round(max(dt, 0.0) * self.cfg.physics_hz))
        for _ in range(n):
            self._physics(1.0 / self.cfg.physics_hz)
        f = self._tension()
        noisy = f + self.cfg.tension_noise * self._rng.standard_normal(3)
        q = self.q + self.cfg.angle_noise * self._rng.standard_normal()
        return {LIMB: LimbState(tension=np.clip(noisy, 0.0, self.cfg.max_tension), length=self.w.copy(),
                                joint_angle=np.array([q]))}

    def disturb(self, request: Disturbance) -> None:
        """``impact``: a torque pulse, params ``torque`` (N m, > 0 flexes) and ``duration`` (s)."""
        if request.kind != "impact":
            raise DisturbanceNotSupported(f"Elbow3Driver applies only 'impact', not {request.kind!r}")
        self._torque_pulses.append((float(request.params.get("duration", 0.02)),
                                    float(request.params.get("torque", -5.0))))

    # -- the simulated robot (a real driver talks to hardware instead) ---------------------------
    def _tension(self) -> FloatArray:
        stretch = REST_LENGTHS - MOMENT_ARMS * self.q - self.w
        return np.clip(self.cfg.stiffness * np.maximum(stretch, 0.0), 0.0, self.cfg.max_tension)

    def _physics(self, h: float) -> None:
        cfg = self.cfg
        self.w += np.clip(self.ref - self.w, -cfg.v_max * h, cfg.v_max * h)
        gravity = cfg.mass_lever * 9.81 * np.sin(self.q)
        torque = MOMENT_ARMS @ self._tension() - gravity - cfg.damping * self.qd
        pulses = []
        for remaining, tau in self._torque_pulses:
            torque += tau
            if remaining > h:
                pulses.append((remaining - h, tau))
        self._torque_pulses = pulses
        self.qd += h * torque / cfg.inertia
        self.q += h * self.qd
        if not Q_RANGE[0] <= self.q <= Q_RANGE[1]:
            self.q = min(max(self.q, Q_RANGE[0]), Q_RANGE[1])
            self.qd = 0.0
