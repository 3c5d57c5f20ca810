"""MujocoDriver behaviour: elastic element, sensing, commands, impacts, friction hysteresis."""
from __future__ import annotations

import numpy as np
import pytest

from musclenet.plant.driver import Disturbance, DriverError
from musclenet.plant.musashi.config import config_from_options, default_config
from musclenet.plant.musashi.elastic import ElasticElement
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

DT = 0.002  # s, control sample


def run(drv: MujocoDriver, seconds: float, t0: float = 0.0) -> tuple[float, list]:
    t, out = t0, []
    for _ in range(int(round(seconds / DT))):
        t += DT
        out.append(drv.read(t, DT))
    return t, out


def active(**kw: object) -> MujocoDriver:
    drv = MujocoDriver(default_config(**kw))
    drv.configure()
    drv.activate()
    return drv


def test_elastic_element_is_tension_only_and_clipped() -> None:
    el = ElasticElement(8.0, 400.0, 500.0)
    assert el.tension(-0.01) == 0.0 and el.tension(0.0) == 0.0
    assert el.tension(0.005) == pytest.approx(8.0 * (np.exp(2.0) - 1.0))
    assert el.tension(1.0) == pytest.approx(500.0)
    f = np.array([0.0, 10.0, 100.0, 499.0])
    np.testing.assert_allclose(el.tension(el.elongation(f)), f, atol=1e-9)


def test_slack_wire_carries_no_tension() -> None:
    drv = active(tension_noise=0.0)
    refs = {lb.name: np.array(lb.length_max) for lb in drv.describe().limbs}
    drv.motors.w[:] = drv.length_max  # pay all wire out at once: every muscle slack
    drv.write(0.0, DT, refs)
    _, states = run(drv, 0.004)
    assert np.all(states[-1]["left_arm"].tension == 0.0)


def test_settled_initial_state_holds_pretension_and_posture() -> None:
    drv = active(tension_noise=0.0, angle_noise=0.0)
    q0 = drv.joint_angles("left_arm")
    _, states = run(drv, 0.5)
    f = states[-1]["left_arm"].tension
    assert np.all(f > 10.0) and np.all(f < 80.0)
    assert np.abs(drv.joint_angles("left_arm") - q0).max() < 1e-3


def test_same_seed_is_bit_identical_and_seed_changes_noise() -> None:
    a, b, c = active(seed=3), active(seed=3), active(seed=4)
    for drv in (a, b, c):
        drv.disturb(Disturbance("impact", "left_arm", {"peak_force": 80.0}))
    _, sa = run(a, 0.1)
    _, sb = run(b, 0.1)
    _, sc = run(c, 0.1)
    for x, y in zip(sa, sb, strict=True):
        for limb in x:
            assert np.array_equal(x[limb].tension, y[limb].tension)
            assert np.array_equal(x[limb].length, y[limb].length)
            assert np.array_equal(x[limb].joint_angle, y[limb].joint_angle)
    assert not np.array_equal(sa[-1]["left_arm"].tension, sc[-1]["left_arm"].tension)


def test_write_rejects_bad_commands_and_clamps_out_of_range() -> None:
    drv = active()
    lb = drv.describe().limb("left_arm")
    before = drv.references("left_arm")
    with pytest.raises(DriverError):
        drv.write(0.0, DT, {"left_arm": np.zeros(9)})
    with pytest.raises(DriverError):
        drv.write(0.0, DT, {"left_arm": np.full(10, np.nan)})
    with pytest.raises(DriverError):
        drv.write(0.0, DT, {"tail": np.zeros(10)})
    with pytest.raises(DriverError):  # nothing applied if any limb is bad
        drv.write(0.0, DT, {"right_arm": np.zeros(10), "left_arm": np.ones(3)})
    np.testing.assert_array_equal(drv.references("left_arm"), before)
    cmd = before.copy()
    cmd[0], cmd[1] = -5.0, 5.0
    applied = drv.write(0.0, DT, {"left_arm": cmd})
    assert applied["left_arm"][0] == lb.length_min[0]
    assert applied["left_arm"][1] == lb.length_max[1]
    np.testing.assert_array_equal(applied["right_arm"], drv.references("right_arm"))


def test_lifecycle_errors() -> None:
    drv = MujocoDriver(default_config())
    with pytest.raises(DriverError):
        drv.read(0.0, DT)
    with pytest.raises(ValueError):
        config_from_options({"no_such_option": "1"})
    cfg = config_from_options({"seed": "7", "physics_hz": "2000", "posture_left_arm":
                               "0,0,0,-0.04,0"})
    assert cfg.seed == 7 and cfg.physics_hz == 2000.0
    assert cfg.initial_posture["left_arm"][3] == -0.04


@pytest.mark.parametrize(("options", "says"), [
    ({"tension_noise": "nan"}, "need a finite tension_noise"),
    ({"settle_seconds": "inf"}, "need a finite settle_seconds"),
    ({"angle_noise": "-0.01"}, "need angle_noise >= 0"),
    ({"tendon_damping": "-1"}, "need tendon_damping >= 0"),
    ({"posture_left_arm": "0,0,0,nan,0"}, "must be finite angles"),
])
def test_options_that_are_not_finite_or_have_the_wrong_sign_are_refused(options: dict[str, str],
                                                                         says: str) -> None:
    """``float`` takes "nan" and "inf": refused when the options are read, not as NaN frames
    or an overflow once the plant runs."""
    with pytest.raises(ValueError, match=says):
        config_from_options(options)
    config_from_options({"tendon_damping": "none", "angle_noise": "0"})  # None: the MJCF's; 0 is fine


def test_motor_wire_speed_is_limited() -> None:
    drv = active(tension_noise=0.0)
    refs = drv.references("left_arm")
    i9 = drv.table.index_of(9)
    refs[i9] -= 0.05  # a 50 mm shortening step of the biceps reference
    w0 = drv.motors.w[i9]
    drv.write(0.0, DT, {"left_arm": refs})
    _, states = run(drv, 0.1)
    lengths = np.array([s["left_arm"].length[i9] for s in states])
    assert np.abs(np.diff(np.r_[w0, lengths])).max() <= drv.cfg.v_max * DT + 1e-12


@pytest.fixture(scope="module")
def impact_run() -> dict:
    """Impact toward extension on the bent-90 forearm, no reflex (references held)."""
    drv = active(tension_noise=0.0, angle_noise=0.0)
    t, _ = run(drv, 0.2)
    f_before = drv.true_tensions("left_arm")
    q_before = drv.joint_angles("left_arm")[3]
    drv.disturb(Disturbance("impact", "left_arm", {"peak_force": 100.0, "duration": 0.03}))
    fs, qs = [f_before], []
    for _ in range(int(1.5 / DT)):
        t += DT
        drv.read(t, DT)
        fs.append(drv.true_tensions("left_arm"))
        qs.append(drv.joint_angles("left_arm")[3])
    return {"drv": drv, "f": np.array(fs), "q": np.array(qs), "q_before": q_before}


def test_impact_raises_flexor_tension_more_than_15N_per_sample(impact_run: dict) -> None:
    drv, df = impact_run["drv"], np.diff(impact_run["f"], axis=0)
    i9, i10 = drv.table.index_of(9), drv.table.index_of(10)
    assert max(df[:, i9].max(), df[:, i10].max()) > 15.0
    # the elbow was pushed open: 0.026 rad at the calibrated (stiffer) defaults, > 0.05 before
    assert impact_run["q"].max() > impact_run["q_before"] + 0.015


def test_posture_does_not_return_after_impact_without_reflex(impact_run: dict) -> None:
    q = impact_run["q"]
    drift = q[-1] - impact_run["q_before"]
    assert drift > 0.005  # stays toward extension: friction hysteresis
    assert abs(q[-1] - q[-100]) < 2e-3  # and it is at rest there, not still returning
