"""The arcs composed (nodes/reflex/arcs.py): exact sequences, priorities, delays, validation."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from musclenet.nodes.reflex import arcs
from musclenet.nodes.reflex import stretch as reflex
from musclenet.nodes.reflex.arcs import ArcEvent, ArcResult, ArcSettings, ArcState
from musclenet.protocol.errors import SchemaError
from musclenet.protocol.messages import ReflexParams, SensorFrame

DT = 0.002
DL = 0.010
# 3 muscles: 0 and 1 antagonists (0 also has 2); each inhibits the others' stretch reflex.
INHIBITION = ((1, 2), (0, 2), (0, 1))
ANTAGONISTS = ((1, 2), (0,), (0,))


def frame(k: int, tension: Sequence[float]) -> SensorFrame:
    n = len(tension)
    return SensorFrame(limb="left_arm", seq=k, t=k * DT, stamp_ns=0, tension=np.array(tension, dtype=float),
                       length=np.full(n, 0.2), joint_angle=np.zeros(2), ref_length=np.full(n, 0.2))


def settings(inhibition: tuple[tuple[int, ...], ...] = INHIBITION, **kw: object) -> ArcSettings:
    return ArcSettings.from_params(ReflexParams(limb="left_arm", **kw), 3, inhibition,  # type: ignore[arg-type]
                                   antagonists=ANTAGONISTS)


def run(frames: Sequence[SensorFrame], s: ArcSettings) -> list[ArcResult]:
    state = ArcState.initial(s.n_muscles)
    out = []
    for f in frames:
        r = arcs.step(state, f, s)
        out.append(r)
        state = r.state
    return out


def kinds(r: ArcResult) -> list[tuple[str, int]]:
    return [(e.kind, e.muscle_index) for e in r.events]


def test_defaults_are_exactly_the_stretch_reflex() -> None:
    rng = np.random.default_rng(3)
    seqs = [0, 1, 2, 3, 5, 6, 6, 7, 8, 9, 12, 13] + list(range(14, 400))
    frames = [frame(k, rng.normal(40.0, 12.0, 3)) for k in seqs]
    for kw in ({}, {"retrigger": True}, {"enabled": False}):
        s = settings(dt_loose=0.05, **kw)
        st_ref = reflex.ReflexState.initial(3)
        st = ArcState.initial(3)
        n_triggers = 0
        for f in frames:
            want = reflex.step(st_ref, f, s.stretch)
            got = arcs.step(st, f, s)
            st_ref, st = want.state, got.state
            assert np.array_equal(got.offsets, want.offsets)
            assert [(e.muscle_index, e.delta, e.contraction, e.inhibited) for e in got.events] == [
                (tr.muscle_index, tr.delta, tr.contraction, tr.inhibited) for tr in want.triggers]
            assert got.n_active == int(want.state.active(f.t).sum())
            n_triggers += len(want.triggers)
        assert kw == {"enabled": False} or n_triggers > 5


def test_stretch_delay_shifts_the_whole_arc_by_whole_ticks() -> None:
    tensions = [[20.0, 20.0, 20.0]] * 5 + [[40.0, 20.0, 20.0]] + [[40.0, 20.0, 20.0]] * 300
    frames = [frame(k, f) for k, f in enumerate(tensions)]
    plain, late = run(frames, settings()), run(frames, settings(stretch_delay=0.02))  # 10 ticks
    assert kinds(plain[5]) == [("stretch", 0)]
    assert [k for k, r in enumerate(late) if r.events] == [15]
    assert late[15].events == plain[5].events
    for k in range(10):
        assert late[k].offsets.tolist() == [0.0, 0.0, 0.0]
    for k in range(10, len(frames)):
        assert np.array_equal(late[k].offsets, plain[k - 10].offsets)
    assert late[15].offsets[0] == -DL


def test_golgi_alone_relaxes_and_reports() -> None:
    tensions = [[50.0, 50.0, 50.0]] * 3 + [[50.0, 180.0, 50.0]] * 2 + [[50.0, 50.0, 50.0]] * 300
    s = settings(enabled=False, golgi=True, golgi_threshold=150.0, golgi_gain=1e-4, golgi_relax=0.01,
                 golgi_recovery=0.1)
    res = run([frame(k, f) for k, f in enumerate(tensions)], s)
    assert res[3].events == (ArcEvent("golgi", 1, 30.0, -0.003, ()),)
    assert res[3].offsets == pytest.approx([0.0, 0.003, 0.0])
    assert res[3].golgi == pytest.approx([0.0, 0.003, 0.0]) and res[3].n_active == 1
    assert res[4 + 50].offsets.tolist() == [0.0, 0.0, 0.0]  # back to 0 at t_last + recovery
    assert res[4 + 49].offsets[1] > 0.0
    assert sum(len(r.events) for r in res) == 1


def test_golgi_releases_and_blocks_the_stretch_reflex_of_its_muscle() -> None:
    # muscle 0: a stretch trigger at tick 1 (+25 N), then tension over the Golgi threshold at 3.
    tensions = [[100.0, 20.0, 20.0], [125.0, 20.0, 20.0], [130.0, 20.0, 20.0], [200.0, 20.0, 20.0],
                [230.0, 20.0, 20.0]] + [[40.0, 20.0, 20.0]] * 10
    common = dict(golgi=True, golgi_threshold=150.0, golgi_gain=0.0, golgi_relax=0.004, golgi_recovery=0.01)
    res = run([frame(k, f) for k, f in enumerate(tensions)], settings(**common))  # type: ignore[arg-type]
    assert kinds(res[1]) == [("stretch", 0)] and res[1].offsets[0] == -DL
    assert kinds(res[3]) == [("golgi", 0)]
    assert res[3].stretch[0] == 0.0 and res[3].offsets[0] == 0.004  # released: stretch gone
    assert kinds(res[4]) == []  # +30 N would trigger, but Golgi blocks it
    after = res[4 + 5]  # Golgi recovered (10 ms = 5 ticks): no stretch offset comes back
    assert after.offsets.tolist() == [0.0, 0.0, 0.0] and after.n_active == 0

    res2 = run([frame(k, f) for k, f in enumerate(tensions)],
               settings(golgi_inhibits_stretch=False, **common))  # type: ignore[arg-type]
    assert res2[3].offsets[0] == pytest.approx(-DL * (1 - 2 * DT / 0.5) + 0.004)  # offsets add


def test_reciprocal_relaxes_the_antagonists_of_a_stretch_reflex() -> None:
    tensions = [[20.0, 20.0, 20.0], [40.0, 20.0, 20.0]] + [[40.0, 20.0, 20.0]] * 60
    s = settings(reciprocal=True, recip_relax=0.003, recip_time=0.1)
    res = run([frame(k, f) for k, f in enumerate(tensions)], s)
    assert kinds(res[1]) == [("stretch", 0), ("reciprocal", 1), ("reciprocal", 2)]
    assert res[1].events[1] == ArcEvent("reciprocal", 1, 20.0, -0.003, (0,))
    assert res[1].offsets.tolist() == [-DL, 0.003, 0.003] and res[1].n_active == 3
    assert res[1 + 25].recip == pytest.approx([0.0, 0.0015, 0.0015])
    assert res[1 + 50].recip.tolist() == [0.0, 0.0, 0.0]
    assert np.array_equal(res[30].offsets, res[30].stretch + res[30].golgi + res[30].recip)


def test_reciprocal_delay_adds_to_the_stretch_delay() -> None:
    tensions = [[20.0, 20.0, 20.0], [40.0, 20.0, 20.0]] + [[40.0, 20.0, 20.0]] * 30
    s = settings(reciprocal=True, recip_relax=0.003, recip_time=0.1, stretch_delay=0.004, recip_delay=0.01)
    res = run([frame(k, f) for k, f in enumerate(tensions)], s)
    assert [(k, kinds(r)) for k, r in enumerate(res) if r.events] == [
        (3, [("stretch", 0)]), (8, [("reciprocal", 1), ("reciprocal", 2)])]
    assert res[8].recip.tolist() == [0.0, 0.003, 0.003]


def test_reciprocal_spares_a_muscle_in_its_own_stretch_reflex() -> None:
    # 0 and 1 trigger on the same tick (no inhibition map): neither is relaxed; 2 is (antagonist of 0).
    tensions = [[20.0, 20.0, 20.0], [40.0, 40.0, 20.0]]
    s = settings(inhibition=((), (), ()), reciprocal=True, recip_relax=0.003)
    res = run([frame(k, f) for k, f in enumerate(tensions)], s)
    assert kinds(res[1]) == [("stretch", 0), ("stretch", 1), ("reciprocal", 2)]
    assert res[1].offsets.tolist() == [-DL, -DL, 0.003]


def test_golgi_delay_and_switching_it_off_mid_relaxation() -> None:
    tensions = [[200.0, 20.0, 20.0]] * 3 + [[20.0, 20.0, 20.0]] * 40
    on = settings(enabled=False, golgi=True, golgi_gain=0.0, golgi_relax=0.005, golgi_recovery=0.02,
                  golgi_delay=0.006)
    res = run([frame(k, f) for k, f in enumerate(tensions)], on)
    assert [k for k, r in enumerate(res) if r.events] == [3]
    assert res[2].offsets[0] == 0.0 and res[3].offsets[0] == 0.005 and res[5].offsets[0] == 0.005
    off = settings(enabled=False, golgi=False, golgi_gain=0.0, golgi_relax=0.005, golgi_recovery=0.02,
                   golgi_delay=0.006)
    state = res[5].state
    rs = []
    for k in range(6, 25):  # disabled: the relaxation recovers on its delayed clock, no step
        r = arcs.step(state, frame(k, tensions[k]), off)
        rs.append(r.offsets[0])
        state = r.state
    assert rs[0] == pytest.approx(0.005 * (1 - 1 / 10))
    assert rs[9] == 0.0 and all(b <= a for a, b in zip(rs, rs[1:], strict=False))
    assert len(state.golgi_line) == 0


def test_stale_frame_changes_nothing() -> None:
    s = settings(reciprocal=True)
    res = run([frame(0, [20.0] * 3), frame(1, [40.0, 20.0, 20.0])], s)
    again = arcs.step(res[1].state, frame(1, [90.0, 90.0, 90.0]), s)
    assert again.stale and again.events == () and again.state is res[1].state
    assert np.array_equal(again.offsets, res[1].offsets)


def test_reference_is_clipped_to_the_length_range() -> None:
    ref = arcs.reference(np.array([0.2, 0.2, 0.2]), np.array([-0.05, 0.0, 0.05]), (0.18, 0.1, 0.1),
                         (0.3, 0.3, 0.22))
    assert ref.tolist() == [0.18, 0.2, 0.22]


def test_reciprocal_needs_antagonists() -> None:
    with pytest.raises(ValueError, match="no antagonists"):
        ArcSettings.from_params(ReflexParams(limb="l", reciprocal=True), 3, antagonists=())


@pytest.mark.parametrize(("field", "value", "match"), [
    ("stretch_delay", 0.2, r"stretch_delay must be >= 0 and <= 0.1 s"),
    ("golgi_delay", -0.01, r"golgi_delay must be >= 0"),
    ("recip_delay", 1.0, r"recip_delay must be"),
    ("golgi_threshold", 0.0, r"golgi_threshold must be > 0"),
    ("golgi_gain", 0.01, r"golgi_gain must be .* m per N"),
    ("golgi_relax", 10.0, r"golgi_relax must be .*is it in mm"),
    ("golgi_recovery", 0.0, r"golgi_recovery must be > 0"),
    ("recip_relax", -0.001, r"recip_relax must be >= 0"),
    ("recip_time", 0.0, r"recip_time must be > 0"),
    ("recip_time", float("nan"), r"not finite"),
])
def test_out_of_range_arc_parameters_are_refused(field: str, value: float, match: str) -> None:
    with pytest.raises(SchemaError, match=match):
        ReflexParams(limb="left_arm", **{field: value})  # type: ignore[arg-type]


def test_new_fields_default_to_the_old_behaviour() -> None:
    p = ReflexParams(limb="left_arm")
    assert (p.golgi, p.reciprocal, p.stretch_delay, p.golgi_delay, p.recip_delay) == (False, False, 0, 0, 0)


def test_general_path_equals_the_fast_path_when_the_other_arcs_stay_quiet() -> None:
    rng = np.random.default_rng(5)
    frames = [frame(k, rng.normal(40.0, 12.0, 3)) for k in range(300)]
    plain = run(frames, settings(dt_loose=0.05))
    noisy = settings(dt_loose=0.05, golgi=True, golgi_threshold=10_000.0, reciprocal=True, recip_relax=0.0)
    assert not noisy.plain()
    busy = run(frames, noisy)
    for a, b in zip(plain, busy, strict=True):
        assert np.array_equal(a.offsets, b.offsets) and a.events == b.events and a.n_active == b.n_active


def test_back_to_the_fast_path_once_the_golgi_relaxation_is_over() -> None:
    tensions = [[200.0, 20.0, 20.0]] + [[20.0, 20.0, 20.0]] * 20
    s = settings(golgi=True, golgi_gain=0.0, golgi_recovery=0.01)
    res = run([frame(k, f) for k, f in enumerate(tensions)], s)
    assert not res[0].state.idle and res[5].state.idle  # 10 ms = 5 ticks
    off = settings(golgi=False)
    r = arcs.step(res[-1].state, frame(21, [60.0, 20.0, 20.0]), off)  # fast path: a stretch trigger
    assert kinds(r) == [("stretch", 0)] and r.offsets.tolist() == [-DL, 0.0, 0.0]
