"""The driver conformance checks (no network) and the pure verdicts behind the network checks."""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from musclenet.plant.conformance.checks import (
    DRIVER_CHECKS,
    assert_passed,
    check_driver,
    format_table,
    frame_issues,
    plant_info_issues,
    rate_verdict,
    response_verdict,
    seq_time_issues,
)
from musclenet.plant.driver import LimbState
from musclenet.plant.drivers.mock import MockDriver
from musclenet.plant.musashi.mujoco_driver import MujocoDriver
from musclenet.protocol.messages import LimbInfo, PlantInfo, SensorFrame

EXAMPLES = Path(__file__).resolve().parents[1] / "deploy" / "examples"


def _by_name(results):
    return {r.name: r for r in results}


@pytest.mark.parametrize("driver", [MockDriver, MujocoDriver])
def test_builtin_drivers_pass_every_driver_check(driver) -> None:
    results = check_driver(driver, expect_deterministic=True)
    assert [r.name for r in results] == list(DRIVER_CHECKS)
    assert all(r.status == "PASS" for r in results), format_table(results)


def test_the_elbow3_example_passes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(EXAMPLES))
    from elbow3.driver import Elbow3Driver

    results = check_driver(Elbow3Driver, {"tension_noise": "0.5"}, expect_deterministic=True)
    assert_passed(results)
    assert "elbow (3 muscles, 1 joints)" in _by_name(results)["describe"].detail
    sys.modules.pop("elbow3.driver", None)


def test_a_driver_that_ignores_commands_fails_command_response() -> None:
    class Deaf(MockDriver):
        def write(self, t, dt, commands):
            return super().write(t, dt, {})  # accepts nothing, says so honestly

    results = _by_name(check_driver(Deaf))
    assert results["command_response"].status == "FAIL"
    assert results["missing_limb_keeps"].status == "FAIL"  # the reference never became the command
    skipped = _by_name(check_driver(Deaf, skip=["command_response", "missing_limb_keeps"]))
    assert skipped["command_response"].status == "SKIP"
    with pytest.raises(ValueError, match="unknown driver checks"):
        check_driver(Deaf, skip=["nope"])


def test_a_driver_with_a_bad_description_stops_at_describe() -> None:
    class Uppercase(MockDriver):
        def describe(self):
            d = super().describe()
            return type(d)(robot="Bad Robot", limbs=d.limbs, control_hz=d.control_hz, physics_hz=d.physics_hz)

    results = check_driver(Uppercase)
    assert results[0].status == "FAIL" and "RobotDescription.robot 'Bad Robot'" in results[0].detail
    assert all(r.status == "SKIP" for r in results[1:])
    with pytest.raises(AssertionError, match="conformance failed"):
        assert_passed(results)


def test_a_driver_accepting_wrong_shapes_fails_bad_write_refused() -> None:
    class Lax(MockDriver):
        def write(self, t, dt, commands):
            return super().write(t, dt, {k: np.resize(v, 10) for k, v in commands.items()})

    assert _by_name(check_driver(Lax))["bad_write_refused"].status == "FAIL"


def _limb(n: int = 3, m: int = 1) -> LimbInfo:
    return LimbInfo(name="elbow", muscle_names=tuple(f"m{i}" for i in range(n)),
                    muscle_numbers=tuple(range(n)), joint_names=tuple(f"j{i}" for i in range(m)),
                    joint_lower=(0.0,) * m, joint_upper=(1.0,) * m, length_min=(0.1,) * n,
                    length_max=(0.3,) * n, max_length_rate=0.1, max_tension=100.0)


def _frame(seq: int, hz: float = 500.0, n: int = 3, ref: float = 0.2, limb: str = "elbow") -> SensorFrame:
    return SensorFrame(limb=limb, seq=seq, t=seq / hz, stamp_ns=0, tension=np.zeros(n), length=np.zeros(n),
                       joint_angle=np.zeros(1), ref_length=np.full(n, ref))


def test_plant_info_and_frame_verdicts() -> None:
    limb = _limb()
    assert plant_info_issues(PlantInfo(robot="r", limbs=(limb,), control_hz=500, physics_hz=500)) == []
    reserved = replace(limb, name="plant")
    assert any("reserved" in x for x in plant_info_issues(
        PlantInfo(robot="r", limbs=(reserved, reserved), control_hz=500, physics_hz=100)))
    key = "musclenet/r/elbow/sensors"
    assert frame_issues(key, _frame(1), limb) == []
    assert "expected 3" in frame_issues(key, _frame(1, n=4), limb)[0]
    assert "outside" in frame_issues(key, _frame(1, ref=0.5), limb)[0]
    assert "on musclenet/r/other/sensors" in frame_issues("musclenet/r/other/sensors", _frame(1), limb)[0]


def test_seq_and_rate_verdicts() -> None:
    assert seq_time_issues([_frame(k) for k in range(5)], 500.0) == []
    assert "missing" in seq_time_issues([_frame(k) for k in (0, 1, 3)], 500.0)[0]
    assert "went from 2 to 1" in seq_time_issues([_frame(k) for k in (0, 2, 1)], 500.0)[0]
    slow = [_frame(0, hz=250.0), _frame(1, hz=250.0)]
    assert "expected seq / control_hz" in seq_time_issues(slow, 500.0)[0]
    assert rate_verdict([k / 500 for k in range(500)], 500.0, 0.05).status == "PASS"
    assert rate_verdict([k / 400 for k in range(400)], 500.0, 0.05).status == "FAIL"
    assert rate_verdict([0.0, 0.1], 500.0, 0.05).status == "FAIL"


def test_response_verdict_directions() -> None:
    def states(f: float, length: float) -> list[LimbState]:
        return [LimbState(np.array([f]), np.array([length]), np.zeros(1))] * 5

    assert response_verdict("x", states(10, 0.2), states(20, 0.2), 0, 0.005).status == "PASS"  # pulls harder
    assert response_verdict("x", states(10, 0.2), states(10, 0.196), 0, 0.005).status == "PASS"  # shortens
    assert response_verdict("x", states(10, 0.2), states(10, 0.2), 0, 0.005).status == "FAIL"  # nothing
    wrong = response_verdict("x", states(10, 0.2), states(5, 0.205), 0, 0.005)
    assert wrong.status == "FAIL" and "inverted" in wrong.detail
