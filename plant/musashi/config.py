"""The simulated robot's physical parameters (``MujocoConfig``) and how ``--set key=value``
options become one. Every value's reason: plant/README.md.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from musclenet.plant.driver import (
    steps_per_tick,
)
from musclenet.plant.musashi import muscle_table
from musclenet.plant.musashi.bag import BAG_MODELS

XML_PATH = Path(__file__).with_name("musashi_arms.xml")
LIMBS: dict[str, str] = {"left_arm": "left", "right_arm": "right"}  # limb name -> MJCF prefix
DOFS = muscle_table.DOF_SUFFIXES
BENT_90: tuple[float, ...] = (0.0, 0.0, 0.0, -1.57, 0.0)
#: options that are a noise's spread, a tension, a duration, a friction or a damping: never < 0
NON_NEGATIVE = ("tension_noise", "length_noise", "angle_noise", "pretension", "min_tension",
                "settle_seconds", "tendon_frictionloss", "tendon_damping")


@dataclass(frozen=True)
class MujocoConfig:
    """Everything the simulated robot is made of besides the MJCF geometry. SI units."""

    physics_hz: float = 1000.0
    control_hz: float = 500.0
    motor_hz: float = 1000.0  # rate of the motor driver's tension/speed loop (<= physics_hz)
    seed: int = 0
    # sensors
    tension_noise: float = 0.5  # N, load-cell noise std
    length_noise: float = 0.0  # m, encoder noise std (encoders are effectively exact)
    angle_noise: float = 0.002  # rad, potentiometer noise std
    # elastic element f = f0 (exp(k dn) - 1)
    elastic_f0: float = 8.0  # N
    elastic_k: float = 3130.0  # 1/m
    max_tension: float = 500.0  # N, motor / load-cell physical maximum
    # motor layer (length-based muscle stiffness control on a geared motor)
    t_const: float = 10.0  # N
    k_stiff: float = 7770.0  # N/m
    tension_gain: float = 1.0e-3  # m/s per N
    v_max: float = 0.12  # m/s
    a_max: float = 5.0  # m/s^2
    tau_v: float = 0.005  # s
    # tension-loop bandwidth (Hz) at the pretension's elastic stiffness; sets the admittance when
    # not None (motor.gain_for_bandwidth), and tension_gain is then IGNORED (set
    # tension_loop_hz=none to use it). The calibrated 8.82 Hz is G = 4.1e-4 m/s per N; the old
    # G = 1e-3 would be ~21 Hz on today's stiffer element, and unstable near f_max at 500 Hz
    tension_loop_hz: float | None = 8.82
    # the reference speed (m/s) the plant's command gate passes, declared as max_length_rate: a
    # fault catcher far above the motor's v_max, which the motor model limits itself. Set it to
    # v_max (0.12) for the gate that slew-limited the reference at the motor's speed (until 2026-12)
    gate_max_rate: float = 25.0
    # stick-slip wire friction (friction.py): F_static / F_kinetic, 1 = MuJoCo's constant friction
    stiction_ratio: float = 1.42
    stiction_v: float = 5.0e-4  # m/s, path speed below which a sliding wire sticks
    # capstan wire friction (friction.py): kinetic friction = tendon frictionloss + this fraction
    # (1 - exp(-mu theta) of its guides) of the tension on the wire's high side: f pulled in,
    # f / (1 - fraction) pulled out by the load; 0 = constant friction
    friction_per_tension: float = 0.102
    # impact force profile (impact.py): None = half-sine; a rise time (s) = raised-cosine rise
    # over it and raised-cosine fall over the rest of the impact's duration
    impact_rise_time: float | None = 0.00719
    # wire path (overrides the MJCF values when not None)
    tendon_frictionloss: float | None = 4.13  # N
    tendon_damping: float | None = None  # N s/m
    # the dropped bag's contact with the forearms (MuJoCo solref of its contact pairs): the time
    # constant (s) and damping ratio of a cloth bag around a dumbbell, soft and lossy; they decide
    # how much of the drop's energy reaches the elbow (disturbances.set_bag_contact)
    bag_timeconst: float = 0.016
    bag_dampratio: float = 1.31
    # the bag's bodies (bag.py): "rigid" one body (the MJCF's) or "hanging" handles + a dumbbell
    # on a lossy spring-damper (the handle mass, kg; the link's stiffness, N/m, and damping ratio)
    bag_model: str = "rigid"
    bag_handle_mass: float = 0.3
    bag_link_stiffness: float = 2000.0
    bag_link_dampratio: float = 1.5
    # initial state
    pretension: float = 34.9  # N, holding tension before gravity balancing
    min_tension: float = 15.0  # N, floor for the gravity-balanced holding tensions
    initial_posture: dict[str, tuple[float, ...]] = field(
        default_factory=lambda: {"left_arm": BENT_90, "right_arm": BENT_90}
    )
    settle_seconds: float = 1.0
    # simulation only, not physics: start the parked bag and bar asleep (MuJoCo's sleeping
    # islands), ~8 us less CPU per tick; the arms' numbers then differ at round-off level
    # (docs/performance.md), so it is off by default
    sleep_parked: bool = False
    xml_path: str = str(XML_PATH)

    def __post_init__(self) -> None:
        _check_finite_and_signs(self)
        steps_per_tick(self.control_hz, self.physics_hz)  # a whole number of steps per tick
        if not 0 < self.motor_hz <= self.physics_hz:
            raise ValueError("need 0 < motor_hz <= physics_hz")
        if self.tau_v < 1.0 / self.motor_hz:
            # the speed loop is integrated explicitly at motor_hz: stable only for h <= tau_v
            raise ValueError(f"need tau_v >= 1/motor_hz ({1.0 / self.motor_hz:g} s), got {self.tau_v}")
        if not self.gate_max_rate > 0:
            raise ValueError("need gate_max_rate > 0 m/s")
        if not (self.stiction_ratio >= 1.0 and self.stiction_v > 0):
            raise ValueError("need stiction_ratio >= 1 and stiction_v > 0 m/s")
        if not (self.bag_timeconst >= 2.0 / self.physics_hz and self.bag_dampratio > 0):
            # MuJoCo clamps a contact's time constant to two steps: a shorter one would not be
            # the contact asked for
            raise ValueError(f"need bag_timeconst >= 2 physics steps ({2.0 / self.physics_hz:g} s) "
                             f"and bag_dampratio > 0, got {self.bag_timeconst}, {self.bag_dampratio}")
        if self.bag_model not in BAG_MODELS:
            raise ValueError(f"need bag_model in {BAG_MODELS}, got {self.bag_model!r}")
        if not (self.bag_handle_mass > 0 and self.bag_link_stiffness > 0
                and self.bag_link_dampratio >= 1.0):
            # the link is a linear spring: below critical damping the dumbbell would overshoot
            # past the link's rest length and be pushed by fabric that can only pull
            raise ValueError("need bag_handle_mass > 0 kg, bag_link_stiffness > 0 N/m and "
                             f"bag_link_dampratio >= 1, got {self.bag_handle_mass}, "
                             f"{self.bag_link_stiffness}, {self.bag_link_dampratio}")
        if not 0.0 <= self.friction_per_tension < 1.0:
            raise ValueError(f"need 0 <= friction_per_tension < 1, got {self.friction_per_tension}")
        for name in ("tension_loop_hz", "impact_rise_time"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"need {name} > 0 (or none), got {value}")
        for limb, q in self.initial_posture.items():
            if limb not in LIMBS or len(q) != len(DOFS):
                raise ValueError(f"initial_posture[{limb!r}] must be 5 angles of a known limb")


def _check_finite_and_signs(cfg: MujocoConfig) -> None:
    """Refuse a non-finite number anywhere (``float`` takes "nan" and "inf": a NaN noise
    would only show up as non-finite sensor frames, an infinite settle time as an overflow)
    and a negative one among ``NON_NEGATIVE``."""
    for name in MujocoConfig.__dataclass_fields__:
        value = getattr(cfg, name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"need a finite {name}, got {value}")
        if name in NON_NEGATIVE and value is not None and value < 0:
            raise ValueError(f"need {name} >= 0, got {value}")
    for limb, q in cfg.initial_posture.items():
        if not all(math.isfinite(x) for x in q):
            raise ValueError(f"initial_posture[{limb!r}] must be finite angles, got {q}")


def default_config(**overrides: object) -> MujocoConfig:
    """The default physical configuration, with keyword overrides."""
    return replace(MujocoConfig(), **overrides)  # type: ignore[arg-type]


def config_from_options(options: Mapping[str, str]) -> MujocoConfig:
    """``MujocoConfig`` from ``key=value`` strings (unknown keys raise ValueError)."""
    fields = MujocoConfig.__dataclass_fields__
    kw: dict[str, object] = {}
    posture = dict(MujocoConfig().initial_posture)
    for key, value in options.items():
        if key.startswith("posture_") and key[len("posture_"):] in LIMBS:
            angles = tuple(float(x) for x in value.split(","))
            posture[key[len("posture_"):]] = angles
        elif key == "seed":
            kw["seed"] = int(value)
        elif key in ("xml_path", "bag_model"):
            kw[key] = value
        elif key == "sleep_parked":
            kw[key] = _flag(key, value)
        elif key in fields and key != "initial_posture":
            kw[key] = None if value.lower() == "none" else float(value)
        else:
            raise ValueError(f"MujocoDriver: unknown option {key!r}")
    kw["initial_posture"] = posture
    return MujocoConfig(**kw)  # type: ignore[arg-type]


def _flag(key: str, value: str) -> bool:
    """A yes/no option: 1/true/yes/on or 0/false/no/off (anything else raises ValueError)."""
    v = value.strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"MujocoDriver: option {key!r} must be 1/true/yes/on or 0/false/no/off, got {value!r}")
