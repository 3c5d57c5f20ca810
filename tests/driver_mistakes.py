"""Drivers with the mistakes a driver author for real hardware most likely makes (issue 19).

Importable by a plant process started with ``PYTHONPATH`` holding ``tests/``: each wraps the
mock robot and gets one thing wrong, so the conformance checks must name exactly that.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from musclenet.plant.driver import DriverError, LimbState, RobotDescription
from musclenet.plant.drivers.mock import MockDriver


class MmLengthDriver(MockDriver):
    """Reports muscle lengths in millimetres (the encoder's native unit), not metres."""

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        return {k: replace(s, length=s.length * 1000.0) for k, s in super().read(t, dt).items()}


class NegativeTensionDriver(MockDriver):
    """A load cell wired the wrong way round: every tension comes out negative."""

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        return {k: replace(s, tension=-np.abs(s.tension) - 5.0) for k, s in super().read(t, dt).items()}


class DegreesDriver(MockDriver):
    """Reports joint angles in degrees."""

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        return {k: replace(s, joint_angle=np.degrees(s.joint_angle)) for k, s in super().read(t, dt).items()}


class MyRobotDriver(MockDriver):
    """A correct driver whose robot is called ``myrobot`` (not the ``--robot`` default)."""

    def describe(self) -> RobotDescription:
        return replace(super().describe(), robot="myrobot")


class ListNamesDriver(MockDriver):
    """A correct driver that gives its names and limits as lists (and numpy scalars)."""

    def describe(self) -> RobotDescription:
        d = super().describe()
        limbs = [replace(lb, muscle_names=list(lb.muscle_names), joint_names=list(lb.joint_names),
                         muscle_numbers=list(np.asarray(lb.muscle_numbers)),
                         length_min=list(np.asarray(lb.length_min))) for lb in d.limbs]
        return RobotDescription(robot=d.robot, limbs=limbs, control_hz=d.control_hz, physics_hz=d.physics_hz)


class BusTimeoutDriver(MockDriver):
    """Its hardware stops answering after 20 reads: ``read`` raises DriverError (as it should)."""

    reads = 0

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        self.reads += 1
        if self.reads > 20:
            raise DriverError("CAN bus: no answer from motor board 2 within 1 ms")
        return super().read(t, dt)


class SlowReadDriver(MockDriver):
    """Each read takes 3 ms (a blocking bus call): longer than a 500 Hz tick."""

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        time.sleep(0.003)
        return super().read(t, dt)


class NoBusDriver(MockDriver):
    """``configure`` cannot open the hardware."""

    def configure(self) -> None:
        raise DriverError("cannot open /dev/ttyUSB0: no such device")
