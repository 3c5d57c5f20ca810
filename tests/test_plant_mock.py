"""MockDriver mirrors commands to states, deterministically, with scripted tension steps."""
from __future__ import annotations

import numpy as np
import pytest

from musclenet.plant.driver import DriverError
from musclenet.plant.drivers.mock import MockDriver
from musclenet.plant.musashi.config import default_config
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

DT = 0.002


def test_same_description_shape_as_mujoco() -> None:
    a, b = MockDriver().describe(), MujocoDriver(default_config()).describe()
    for la, lb in zip(a.limbs, b.limbs, strict=True):
        assert (la.name, la.muscle_names, la.muscle_numbers, la.joint_names) == \
            (lb.name, lb.muscle_names, lb.muscle_numbers, lb.joint_names)
        assert la.joint_lower == lb.joint_lower and la.joint_upper == lb.joint_upper
        assert la.inhibition == lb.inhibition and la.antagonists == lb.antagonists


def test_length_follows_reference_rate_limited_and_tension_springs() -> None:
    drv = MockDriver()
    drv.activate()
    ref = np.full(10, 0.25)
    ref[8] = 0.24  # wind #9 in by 10 mm
    drv.write(0.0, DT, {"left_arm": ref})
    s = drv.read(DT, DT)["left_arm"]
    assert s.length[8] == pytest.approx(0.25 - drv.cfg.max_length_rate * DT)
    for k in range(100):
        s = drv.read((k + 2) * DT, DT)["left_arm"]
    assert s.length[8] == pytest.approx(0.24)
    assert s.tension[8] == pytest.approx(30.0 + 5000.0 * 0.01)
    assert s.tension[0] == pytest.approx(30.0)
    np.testing.assert_array_equal(s.joint_angle, [0.0, 0.0, 0.0, -1.57, 0.0])


def test_scripted_tension_step_and_determinism() -> None:
    runs = []
    for _ in range(2):
        drv = MockDriver()
        drv.activate()
        drv.add_tension_step(0.01, "right_arm", 9, 20.0)
        runs.append([drv.read(k * DT, DT)["right_arm"].tension.copy() for k in range(10)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    f = np.array(runs[0])[:, 9]
    assert np.diff(f).max() == pytest.approx(20.0)


def test_mock_rejects_bad_commands() -> None:
    drv = MockDriver()
    with pytest.raises(DriverError):
        drv.read(0.0, DT)
    drv.activate()
    with pytest.raises(DriverError):
        drv.write(0.0, DT, {"left_arm": np.zeros(3)})
    out = drv.write(0.0, DT, {"left_arm": np.full(10, 9.0)})
    assert out["left_arm"].max() == drv.cfg.length_max
    assert MockDriver.from_options({"seed": "3", "physics_hz": "1000"}).cfg.seed == 3
