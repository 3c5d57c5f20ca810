"""Exact tick-by-tick behaviour of each reflex arc (Golgi, reciprocal, delay), 500 Hz frames."""
from __future__ import annotations

import math

import numpy as np
import pytest

from musclenet.nodes.reflex import golgi as arc_golgi
from musclenet.nodes.reflex import reciprocal as arc_reciprocal
from musclenet.nodes.reflex.delay import DelayLine
from musclenet.nodes.reflex.golgi import GolgiSettings, GolgiState
from musclenet.nodes.reflex.reciprocal import RecipSettings, RecipState

DT = 0.002


# -- delay line -----------------------------------------------------------------------------------

def test_delay_zero_releases_on_the_same_tick() -> None:
    line: DelayLine[str] = DelayLine()
    due, line = line.push(0.0, "a").release(0.0, 0.0)
    assert due == ("a",) and len(line) == 0


def test_delay_releases_after_whole_ticks_oldest_first() -> None:
    line: DelayLine[int] = DelayLine()
    released = []
    for k in range(10):
        due, line = line.push(k * DT, k).release(k * DT, 0.010)  # 5 ticks at 500 Hz
        released.append(due)
    assert released == [(), (), (), (), (), (0,), (1,), (2,), (3,), (4,)]
    assert len(line) == 5


def test_delay_not_a_whole_tick_is_rounded_up() -> None:
    line: DelayLine[int] = DelayLine()
    out = []
    for k in range(12):
        due, line = line.push(k * DT, k).release(k * DT, 0.015)  # 7.5 ticks -> 8
        out.append(due)
    assert [k for k, d in enumerate(out) if d] == [8, 9, 10, 11]
    assert out[8] == (0,)


def test_delay_shortened_releases_the_backlog_at_once() -> None:
    line: DelayLine[int] = DelayLine()
    for k in range(5):
        _, line = line.push(k * DT, k).release(k * DT, 0.05)
    due, line = line.push(5 * DT, 5).release(5 * DT, 0.004)
    assert due == (0, 1, 2, 3) and [i for _, i in line.items] == [4, 5]


def test_delay_refuses_time_going_back() -> None:
    with pytest.raises(ValueError, match="before the newest"):
        DelayLine().push(1.0, "a").push(0.5, "b")


def test_delay_line_is_immutable() -> None:
    line: DelayLine[int] = DelayLine().push(0.0, 1)
    _, rest = line.release(1.0, 0.0)
    assert len(line) == 1 and len(rest) == 0


# -- Golgi tendon reflex --------------------------------------------------------------------------

def golgi_run(tensions: list[list[float]], s: GolgiSettings) -> list[arc_golgi.GolgiResult]:
    state = GolgiState.initial(len(tensions[0]))
    out = []
    for k, f in enumerate(tensions):
        r = arc_golgi.step(state, k * DT, np.array(f), s)
        out.append(r)
        state = r.state
    return out


def test_golgi_threshold_is_strict_and_gain_scales_the_excess() -> None:
    s = GolgiSettings(enabled=True, threshold=100.0, gain=1e-4, relax=0.02, recovery=0.1)
    r = golgi_run([[100.0, 150.0, 400.0, 50.0]], s)[0]
    assert r.offsets.tolist() == [0.0, 50.0 * 1e-4, 0.02, 0.0]  # 300 N over -> 30 mm, capped 20 mm
    assert r.onsets == ((1, 50.0, 50.0 * 1e-4), (2, 300.0, 0.02))


def test_golgi_fixed_relaxation_when_gain_is_zero() -> None:
    s = GolgiSettings(enabled=True, threshold=100.0, gain=0.0, relax=0.008, recovery=0.1)
    r = golgi_run([[100.5, 99.0]], s)[0]
    assert r.offsets.tolist() == [0.008, 0.0]


def test_golgi_holds_while_over_then_recovers_linearly_to_zero() -> None:
    # 0.1 s recovery = 50 ticks. Over the threshold on ticks 0-4 (fixed 10 mm), then below.
    s = GolgiSettings(enabled=True, threshold=100.0, gain=0.0, relax=0.010, recovery=0.1)
    tensions = [[150.0]] * 5 + [[50.0]] * 60
    results = golgi_run(tensions, s)
    offs = [r.offsets[0] for r in results]
    assert offs[:5] == [0.010] * 5
    for k in range(5, 55):
        assert offs[k] == pytest.approx(0.010 * (1 - (k - 4) / 50), abs=1e-15)
    assert offs[54] == 0.0 and all(o == 0.0 for o in offs[54:])
    assert [bool(r.onsets) for r in results].count(True) == 1  # one event, at tick 0
    assert results[0].onsets == ((0, 50.0, 0.010),)


def test_golgi_follows_a_rising_demand_and_never_falls_faster_than_recovery() -> None:
    s = GolgiSettings(enabled=True, threshold=100.0, gain=1e-4, relax=0.05, recovery=0.1)
    # demand: 2 mm, 5 mm, then 1 mm (below the ramp -> ramp), then 0
    results = golgi_run([[120.0], [150.0], [110.0], [90.0]], s)
    offs = [r.offsets[0] for r in results]
    assert offs[0] == pytest.approx(0.002) and offs[1] == pytest.approx(0.005)
    assert offs[2] == pytest.approx(0.005 * (1 - 1 / 50))
    assert offs[3] == pytest.approx(0.005 * (1 - 2 / 50))
    assert results[1].onsets == ()  # raised, not an onset


def test_golgi_disabled_makes_no_demand_but_lets_relaxation_recover() -> None:
    on = GolgiSettings(enabled=True, threshold=100.0, gain=0.0, relax=0.01, recovery=0.1)
    off = GolgiSettings(enabled=False, threshold=100.0, gain=0.0, relax=0.01, recovery=0.1)
    r0 = arc_golgi.step(GolgiState.initial(1), 0.0, np.array([500.0]), on)
    r1 = arc_golgi.step(r0.state, DT, np.array([500.0]), off)
    assert r1.offsets[0] == pytest.approx(0.01 * (1 - 1 / 50)) and r1.onsets == ()
    assert golgi_run([[500.0]], off)[0].offsets.tolist() == [0.0]


def test_golgi_relaxation_keeps_its_recovery_time() -> None:
    fast = GolgiSettings(enabled=True, threshold=100.0, gain=0.0, relax=0.01, recovery=0.004)
    slow = GolgiSettings(enabled=True, threshold=100.0, gain=0.0, relax=0.01, recovery=1.0)
    r0 = arc_golgi.step(GolgiState.initial(1), 0.0, np.array([500.0]), fast)
    r1 = arc_golgi.step(r0.state, DT, np.array([0.0]), slow)
    r2 = arc_golgi.step(r1.state, 2 * DT, np.array([0.0]), slow)
    assert r1.offsets[0] == pytest.approx(0.005) and r2.offsets[0] == 0.0


# -- reciprocal innervation -----------------------------------------------------------------------

def recip(enabled: bool = True, relax: float = 0.005, time: float = 0.1) -> RecipSettings:
    # 0 <-> 1 antagonists, 2 antagonist of 0 too
    return RecipSettings.from_rows(((1, 2), (0,), (0,)), 3, enabled=enabled, relax=relax, time=time)


def test_recip_relaxes_the_antagonists_then_returns_linearly() -> None:
    s = recip()
    none = np.zeros(3, dtype=bool)
    state, onsets = arc_reciprocal.start(RecipState.initial(3), 0.0, [(0, 20.0)], none, s)
    assert onsets == ((1, 0, 20.0), (2, 0, 20.0))
    offs = [state.offsets(k * DT).tolist() for k in range(52)]
    assert offs[0] == [0.0, 0.005, 0.005]
    assert offs[10] == pytest.approx([0.0, 0.005 * 0.8, 0.005 * 0.8])
    assert offs[49][1] > 0.0 and offs[50] == [0.0, 0.0, 0.0]


def test_recip_excludes_muscles_in_a_stretch_reflex_and_dedups_targets() -> None:
    s = recip()
    excluded = np.array([False, False, True])
    state, onsets = arc_reciprocal.start(RecipState.initial(3), 0.0, [(2, 30.0), (1, 25.0), (0, 20.0)],
                                         excluded, s)
    # 0 is the antagonist of 1 and of 2: one relaxation, attributed to the lowest agonist (1).
    assert onsets == ((0, 1, 25.0), (1, 0, 20.0))
    assert state.offsets(0.0).tolist() == [0.005, 0.005, 0.0]


def test_recip_retrigger_restarts_at_full_amount() -> None:
    s = recip()
    none = np.zeros(3, dtype=bool)
    state, _ = arc_reciprocal.start(RecipState.initial(3), 0.0, [(1, 20.0)], none, s)
    state, onsets = arc_reciprocal.start(state, 0.05, [(1, 20.0)], none, s)
    assert onsets == ((0, 1, 20.0),)
    assert state.offsets(0.05)[0] == 0.005


def test_recip_off_or_zero_relax_starts_nothing() -> None:
    none = np.zeros(3, dtype=bool)
    for s in (recip(enabled=False), recip(relax=0.0)):
        state, onsets = arc_reciprocal.start(RecipState.initial(3), 0.0, [(0, 20.0)], none, s)
        assert onsets == () and state.offsets(0.0).tolist() == [0.0, 0.0, 0.0]


def test_recip_map_validation() -> None:
    with pytest.raises(ValueError, match="rows for 3 muscles"):
        RecipSettings.from_rows(((1,),), 3)
    with pytest.raises(ValueError, match="outside 0..2"):
        RecipSettings.from_rows(((1,), (5,), ()), 3)
    assert not RecipSettings.from_rows(((0,), (), ()), 3).antagonists.any()  # self is ignored


def test_state_never_mutated() -> None:
    s = GolgiSettings(enabled=True, threshold=10.0, gain=0.0, relax=0.01, recovery=0.1)
    st = GolgiState.initial(2)
    arc_golgi.step(st, 0.0, np.array([50.0, 50.0]), s)
    assert st.amplitude.tolist() == [0.0, 0.0] and st.t_start.tolist() == [-math.inf, -math.inf]
