"""Messages for the recorder tests and benchmark: a hand-made 10-muscle, 5-joint arm."""
from __future__ import annotations

import time

import numpy as np

from musclenet.protocol.messages import (
    BaseReference,
    LimbInfo,
    MuscleCommand,
    PlantInfo,
    ReflexEvent,
    SensorFrame,
)

MUSCLES = ("deltoid_a", "deltoid_p", "supraspinatus", "infraspinatus", "teres", "pectoralis",
           "latissimus", "triceps", "biceps", "brachialis")
JOINTS = ("S_p", "S_r", "S_y", "E_p", "E_y")


def limb_info(name: str = "left_arm") -> LimbInfo:
    """One arm as in the paper: muscles #1-#10 (#9 biceps, #10 brachialis), joints S-p..E-y."""
    return LimbInfo(name=name, muscle_names=MUSCLES, muscle_numbers=tuple(range(1, 11)),
                    joint_names=JOINTS, joint_lower=(-1.5,) * 5, joint_upper=(1.5,) * 5,
                    length_min=(0.1,) * 10, length_max=(0.4,) * 10, max_length_rate=0.2,
                    max_tension=400.0)


def plant_info(limbs: tuple[str, ...] = ("left_arm", "right_arm")) -> PlantInfo:
    """A PlantInfo for ``limbs``, 500 Hz control."""
    return PlantInfo(robot="musashi", limbs=tuple(limb_info(n) for n in limbs), control_hz=500.0,
                     physics_hz=1000.0, clock="realtime", driver="test")


def frame(limb: str, seq: int, hz: float = 500.0) -> SensorFrame:
    """A plausible sensor frame at tick ``seq``: tension wiggles, elbow bent."""
    t = seq / hz
    tension = 20.0 + 5.0 * np.sin(np.arange(10) + t * 6.0)
    length = 0.25 + 0.01 * np.cos(np.arange(10) + t)
    angles = np.array([0.1, 0.0, 0.0, -0.04 - 0.02 * np.sin(t), 0.0])
    return SensorFrame(limb=limb, seq=seq, t=t, stamp_ns=time.time_ns(), tension=tension,
                       length=length, joint_angle=angles, ref_length=np.full(10, 0.25))


def command(limb: str, seq: int, hz: float = 500.0) -> MuscleCommand:
    """The answer to ``frame(limb, seq)``."""
    return MuscleCommand(limb=limb, seq=seq, t=seq / hz, stamp_ns=time.time_ns(),
                         ref_length=np.full(10, 0.25), n_active=0)


def base(limb: str, seq: int, hz: float = 500.0) -> BaseReference:
    """A constant base reference at tick ``seq``."""
    return BaseReference(limb=limb, seq=seq, t=seq / hz, stamp_ns=time.time_ns(),
                         ref_length=np.full(10, 0.25))


def reflex(limb: str, seq: int, muscle: int = 8, hz: float = 500.0) -> ReflexEvent:
    """Muscle index ``muscle`` (#9 biceps by default) reflexing at tick ``seq``."""
    return ReflexEvent(limb=limb, seq=seq, t=seq / hz, stamp_ns=time.time_ns(), muscle_index=muscle,
                       muscle_number=muscle + 1, delta_f=22.5, contraction=0.01, inhibited=(7,))


#: Payloads that must count as malformed: not msgpack, truncated, unknown type, bad field.
GARBAGE: tuple[bytes, ...] = (b"\xc1garbage", b"", b"\x85\xa4type", b"\x82\xa4type\xa3Foo\xa1v\x92\x01\x00",
                              b"\x83\xa4type\xabSensorFrame\xa1v\x92\x01\x00\xa4limb\x01")

#: A tiny MJCF with both arms' joints named ``{l,r}_{S_p...E_y}`` and one tendon per arm.
ARMS_XML = """<mujoco>
  <worldbody>
    <body name="torso" pos="0 0 1.2">
      <geom type="box" size="0.1 0.15 0.2"/>
      {arms}
    </body>
  </worldbody>
  <tendon>{tendons}</tendon>
</mujoco>"""

ARM_XML = """<body name="{p}_upper" pos="0 {y} 0.15">
        <joint name="{p}_S_p" axis="0 1 0"/><joint name="{p}_S_r" axis="1 0 0"/>
        <joint name="{p}_S_y" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03"/>
        <site name="{p}_s1" pos="0.04 0 -0.05"/>
        <body name="{p}_fore" pos="0 0 -0.3">
          <joint name="{p}_E_p" axis="0 1 0"/><joint name="{p}_E_y" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.025"/>
          <site name="{p}_s2" pos="0.04 0 -0.08"/>
        </body>
      </body>"""


def arms_xml() -> str:
    """The MJCF text of ``ARMS_XML`` with both arms and a biceps tendon on each."""
    arms = "\n      ".join(ARM_XML.format(p=p, y=y) for p, y in (("l", 0.2), ("r", -0.2)))
    tendons = "".join(f'<spatial name="{p}_biceps"><site site="{p}_s1"/><site site="{p}_s2"/></spatial>'
                      for p in ("l", "r"))
    return ARMS_XML.format(arms=arms, tendons=tendons)
