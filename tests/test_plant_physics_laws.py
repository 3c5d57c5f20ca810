"""The plant's switchable physical laws (issue 17 §4), each tested as a law and in the plant:
stick-slip wire friction, capstan friction, the impact's rise time, the tension-loop bandwidth,
the gate's bound."""
from __future__ import annotations

import numpy as np
import pytest

from musclenet.nodes.plant.gate import CommandGate
from musclenet.plant.driver import Disturbance
from musclenet.plant.musashi.config import config_from_options, default_config
from musclenet.plant.musashi.friction import WireStiction, capstan_kinetic
from musclenet.plant.musashi.impact import ImpactProfile
from musclenet.plant.musashi.motor import MotorBank, MotorParams, gain_for_bandwidth
from musclenet.plant.musashi.mujoco_driver import MujocoDriver

DT = 0.002  # s, control sample
EP = 3  # E-p in the joint order
BICEPS, BRACHIALIS = 8, 9  # muscle indices of #9 and #10


#: Each law is tested alone: the other friction laws off (since the sixth fit the defaults turn
#: stiction and capstan friction on, plant/README.md "The calibrated defaults").
LAWS_OFF: dict[str, object] = {"stiction_ratio": 1.0, "friction_per_tension": 0.0}


def active(**kw: object) -> MujocoDriver:
    drv = MujocoDriver(default_config(tension_noise=0.0, angle_noise=0.0, **{**LAWS_OFF, **kw}))
    drv.configure()
    drv.activate()
    return drv


# ---- stick-slip wire friction --------------------------------------------------------------
def test_stiction_law_breaks_above_static_slides_at_kinetic_and_sticks_at_rest() -> None:
    law = WireStiction(np.array([6.0, 6.0]), ratio=2.0, v_stick=1e-3)
    np.testing.assert_array_equal(law.bound, [12.0, 12.0])  # at rest: stuck, static bound
    law.update(np.array([1.5e-3, 0.0]))  # inside the hysteresis band: still stuck
    assert law.stuck.all()
    law.update(np.array([3e-3, 0.0]))  # faster than 2 v_stick: the constraint let go
    np.testing.assert_array_equal(law.bound, [6.0, 12.0])
    assert law.breakaways == 1
    law.update(np.array([1.5e-3, 0.0]))  # sliding and above v_stick: still sliding
    assert not law.stuck[0]
    law.update(np.array([0.5e-3, 0.0]))  # slower than v_stick: sticks
    np.testing.assert_array_equal(law.bound, [12.0, 12.0])
    law.update(np.array([5e-3, 0.0]))
    law.update(np.array([-5e-3, 0.0]))  # reversed within one step: passed through rest
    assert law.stuck[0] and law.breakaways == 2
    with pytest.raises(ValueError):
        WireStiction(np.array([6.0]), ratio=0.5, v_stick=1e-3)


def test_stiction_law_does_not_chatter_on_creep() -> None:
    """A held wire creeping (|v| < 2 v_stick, any sign pattern) never breaks away."""
    law = WireStiction(np.full(20, 6.0), ratio=1.5, v_stick=5e-4)
    rng = np.random.default_rng(0)
    for _ in range(5000):
        law.update(rng.uniform(-9.9e-4, 9.9e-4, 20))
    assert law.stuck.all() and law.breakaways == 0


def _breakaway_force(ratio: float, **kw: object) -> tuple[float, int]:
    """Slowly rising push on the forearm (half-sine, 20 N peak over 2 s): the force at which
    E-p first moves 2 mrad, and how many wires broke away at rest before the push."""
    drv = active(stiction_ratio=ratio, impact_rise_time=None, **kw)  # the push is a half-sine
    t = 0.0
    for _ in range(100):  # 0.2 s at rest
        t += DT
        drv.read(t, DT)
    at_rest = drv.stiction.breakaways if drv.stiction is not None else 0
    q0 = drv.joint_angles("left_arm")[EP]
    drv.disturb(Disturbance("impact", "left_arm", {"peak_force": 20.0, "duration": 2.0}))
    for k in range(1, 400):
        t += DT
        drv.read(t, DT)
        if abs(drv.joint_angles("left_arm")[EP] - q0) > 0.002:
            return 20.0 * float(np.sin(np.pi * k * DT / 2.0)), at_rest
    return float("inf"), at_rest


def test_plant_with_stiction_holds_a_larger_push_and_stays_put_at_rest() -> None:
    kinetic_only, _ = _breakaway_force(1.0)
    static, broke_at_rest = _breakaway_force(2.0)
    assert broke_at_rest == 0  # at rest every wire stays stuck (no chattering)
    # F_s = 2 F_k: the elbow holds a clearly larger push before it gives (measured 1.26x at the
    # calibrated defaults, 4.6 -> 5.8 N; 1.6x on the pre-calibration plant: the joints' own
    # friction and the tendons' damping do not scale with the ratio)
    assert 1.15 * kinetic_only < static < 2.5 * kinetic_only


def test_capstan_law_friction_grows_with_the_tension_and_stiction_scales_with_it() -> None:
    out = np.zeros(3)
    np.testing.assert_allclose(capstan_kinetic(np.full(3, 6.0), 0.15, np.array([0.0, 100.0, 200.0]), out),
                               [6.0, 21.0, 36.0])
    # Euler-Eytelwein: the friction is the fraction of the HIGH side's tension. Pulled in
    # (shortening or at rest) that is the motor's f; pulled out by the load (lengthening) the
    # load's f + friction, so friction = c f / (1 - c): 100 N at c = 0.3 -> 30 N in, 42.9 N out
    f = np.full(3, 100.0)
    got = capstan_kinetic(np.zeros(3), 0.3, f, out, velocity=np.array([-1e-3, 0.0, 1e-3]))
    np.testing.assert_allclose(got, [30.0, 30.0, 300.0 / 7.0])
    load_side = np.where([False, False, True], f + got, f - got)  # the tension past the guides
    np.testing.assert_allclose(got, 0.3 * np.maximum(f, load_side))  # c x the high side, both ways
    law = WireStiction(np.array([6.0, 6.0]), ratio=2.0, v_stick=1e-3)
    law.update(np.array([3e-3, 0.0]))  # wire 0 slides, wire 1 stays stuck
    np.testing.assert_allclose(law.set_kinetic(np.array([21.0, 21.0])), [21.0, 42.0])
    with pytest.raises(ValueError):
        default_config(friction_per_tension=1.0)


def test_plant_with_capstan_friction_sets_each_bound_from_its_tension_and_holds_more() -> None:
    drv = active(friction_per_tension=0.15)
    for _ in range(50):
        drv.read(0.0, DT)
    bounds = drv.m.tendon_frictionloss[drv.tendon_ids]
    out = drv.d.ten_velocity[drv.tendon_ids] > 0.0  # wires the load pulls out (creeping at rest)
    # the last step's tensions, of the high side: f pulled in, f / (1 - c) pulled out
    constant_part = drv.cfg.tendon_frictionloss
    np.testing.assert_allclose(bounds, constant_part + 0.15 * drv.f / np.where(out, 0.85, 1.0))
    assert np.ptp(bounds) > 3.0  # loaded wires hold more than slack ones
    constant, _ = _breakaway_force(1.0)
    capstan, _ = _breakaway_force(1.0, friction_per_tension=0.15)
    # the bent-90 holding tensions are 15-60 N: 0.15 f adds 2-9 N to each wire's constant part
    assert 1.2 * constant < capstan


def test_stiction_on_by_default_off_at_ratio_one_and_set_from_options() -> None:
    assert default_config().stiction_ratio > 1.0  # the sixth fit's value (plant/README.md)
    assert default_config(stiction_ratio=1.0).stiction_ratio == 1.0
    cfg = config_from_options({"stiction_ratio": "1.5", "stiction_v": "0.001",
                               "impact_rise_time": "none", "tension_loop_hz": "20"})
    assert (cfg.stiction_ratio, cfg.stiction_v, cfg.impact_rise_time, cfg.tension_loop_hz) == (
        1.5, 0.001, None, 20.0)
    with pytest.raises(ValueError):
        default_config(stiction_ratio=0.9)


# ---- impact profile ------------------------------------------------------------------------
def test_impact_profiles_rise_time_slope_and_impulse() -> None:
    d = 0.03
    half = ImpactProfile()
    assert half.rise(d) == pytest.approx(0.015)
    assert half.fraction(0.015, d) == pytest.approx(1.0)
    t = np.linspace(0.0, d, 30001)
    for tr in (0.002, 0.005, 0.015, 0.025):
        p = ImpactProfile(tr)
        s = np.array([p.fraction(x, d) for x in t])
        assert s[0] == 0.0 and s[-1] == pytest.approx(0.0, abs=1e-12)
        assert t[int(np.argmax(s))] == pytest.approx(tr, abs=2e-6)  # peak at the rise time
        assert np.all(np.diff(s[t <= tr]) >= 0) and np.all(np.diff(s[t >= tr]) <= 1e-15)
        slope = np.diff(s).max() / (t[1] - t[0])
        assert slope == pytest.approx(np.pi / (2 * tr), rel=1e-3)  # steepest at mid-rise
        assert np.trapezoid(s, t) == pytest.approx(d / 2, rel=1e-4)  # impulse F D / 2 for any t_r
    assert ImpactProfile(0.05).rise(d) == d  # a rise longer than the impact is the impact
    assert ImpactProfile(0.005).fraction(-1e-3, d) == 0.0 == ImpactProfile(0.005).fraction(d + 1e-3, d)
    with pytest.raises(ValueError):
        ImpactProfile(0.0)


def test_plant_applies_the_impact_profile() -> None:
    """The force MuJoCo receives on the forearm follows the profile, sample by sample."""
    for rise in (None, 0.005):
        drv = active(impact_rise_time=rise)
        body = drv.dist._forearm_point("left", 0.2)[0]
        t0 = drv.sim_time
        drv.disturb(Disturbance("impact", "left_arm", {"peak_force": 100.0, "duration": 0.03}))
        profile, h = ImpactProfile(rise), 1.0 / drv.cfg.physics_hz
        t = 0.0
        for _ in range(14):
            t += DT
            drv.read(t, DT)
            applied_at = drv.sim_time - h - t0  # xfrc_applied holds the last step's force
            force = float(np.linalg.norm(drv.d.xfrc_applied[body, :3]))
            assert force == pytest.approx(100.0 * profile.fraction(applied_at, 0.03), abs=1e-6)


# ---- tension-loop bandwidth ----------------------------------------------------------------
def test_tension_loop_has_the_bandwidth_it_is_given() -> None:
    """Against a linear spring with a fixed target tension, the tension error decays with
    time constant 1 / (2π · bandwidth) (speed loop fast, no limit binding)."""
    k_e, bw, h = 15_000.0, 20.0, 1e-4
    g = gain_for_bandwidth(bw, k_e)
    assert gain_for_bandwidth(2.42, 400.0 * (30.0 + 8.0)) == pytest.approx(1.0e-3, rel=0.01)
    bank = MotorBank(MotorParams(10.0, 5000.0, g, v_max=10.0, a_max=1e6, tau_v=h),
                     np.array([-1.0]), np.array([1.0]))
    L, l_ref = 0.3, np.array([1.0])  # w < l_ref: T_target = T_const = 10 N
    bank.reset(np.array([L - 20.0 / k_e]))  # f = 20 N: 10 N above the target
    tau = 1.0 / (2 * np.pi * bw)
    for _ in range(int(round(tau / h))):
        f = k_e * (L - bank.w)
        bank.step(f, l_ref, h)
    err = float(k_e * (L - bank.w[0])) - 10.0
    assert err == pytest.approx(10.0 * np.exp(-1.0), rel=0.03)


def _tension_rise_time(**kw: object) -> float:
    """Seconds until #10's tension has made 63 % of its rise after a 2 mm shortening."""
    drv = active(a_max=1000.0, tau_v=0.002, **kw)  # tau_v = one motor step
    f0 = drv.true_tensions("left_arm")[BRACHIALIS]
    refs = drv.references("left_arm")
    refs[BRACHIALIS] -= 0.002
    drv.write(0.0, DT, {"left_arm": refs})
    t, fs = 0.0, []
    for _ in range(250):
        t += DT
        drv.read(t, DT)
        fs.append(drv.true_tensions("left_arm")[BRACHIALIS])
    rise = np.array(fs) - f0
    return (int(np.argmax(rise >= 0.63 * rise[-1])) + 1) * DT


def test_plant_tension_follows_faster_with_a_faster_tension_loop() -> None:
    drv = MujocoDriver(default_config(tension_loop_hz=20.0))
    assert drv.motor_params.tension_gain == pytest.approx(
        2 * np.pi * 20.0 / float(drv.elastic.stiffness(drv.cfg.pretension)))
    # without a bandwidth the admittance is tension_gain as given
    assert MujocoDriver(default_config(tension_loop_hz=None)).motor_params.tension_gain == 1.0e-3
    slow, fast = _tension_rise_time(tension_loop_hz=2.42), _tension_rise_time(tension_loop_hz=20.0)
    assert fast < slow / 3


# ---- the gate's bound ----------------------------------------------------------------------
def test_gate_passes_a_reflex_step_at_once_and_the_old_slew_stays_available() -> None:
    """The driver declares the gate's bound (max_length_rate), not the motor's speed: a 10 mm
    contraction passes the gate in one tick; gate_max_rate=0.12 is the old 0.24 mm per tick."""
    for rate, expected_step in ((None, 0.010), (0.12, 0.12 * DT)):
        drv = MujocoDriver(default_config() if rate is None else default_config(gate_max_rate=rate))
        limb = drv.describe().limbs[0]
        ref = np.array(limb.length_max) - 0.05
        gate = CommandGate(limb, DT, ref.copy())  # type: ignore[arg-type]
        target = ref.copy()
        target[BICEPS] -= 0.010
        applied = gate.slew(target)
        assert ref[BICEPS] - applied[BICEPS] == pytest.approx(expected_step)
        big = ref.copy()
        big[BICEPS] -= 0.2  # a runaway step far beyond any reflex is still bounded
        assert ref[BICEPS] - CommandGate(limb, DT, ref.copy()).slew(big)[BICEPS] <= 0.05 + 1e-12  # type: ignore[arg-type]


def test_speed_loop_faster_than_the_motor_step_is_refused() -> None:
    """The motor update is explicit at motor_hz: tau_v below one step would blow up."""
    with pytest.raises(ValueError, match="tau_v"):
        default_config(tau_v=0.0005)  # 500 Hz motor loop: 2 ms steps
    assert default_config(tau_v=0.001, motor_hz=1000.0).tau_v == 0.001  # 1 ms steps: allowed
