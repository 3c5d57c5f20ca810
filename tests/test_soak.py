"""A short soak: the realtime network beside a CPU burner keeps time and stops cleanly.

The long version is ``musclenet bench --soak 600`` (figures in docs/reliability.md). Here 15 s:
long enough for thousands of timed waits under load (the freeze of issue 14 came within ~20 s
on a busy machine), short enough for the suite.
"""
from __future__ import annotations

from pathlib import Path

from musclenet.nodes.lab.bench.soak import soak, soak_table


def test_a_short_soak_keeps_time_bounded_memory_and_stops_cleanly(tmp_path: Path) -> None:
    # a 30 s grace for the stop: the recorder (SCHED_IDLE) falls behind on a loaded machine
    # and must take its backlog before it finishes its file (seen: 400 MB of it in 15 s at
    # load ~25, killed after the 10 s grace); every process must still exit 0 on its own
    r = soak(15.0, burners=1, workdir=tmp_path, log=lambda _s: None, stop_grace_s=30.0)
    text = soak_table(r)
    assert r["clean_stop"], text
    print(f"soak stop took {r['stop_s']} s")  # the bench reports it; here only the clean exit
    assert r["stalls"] == 0, text
    assert r["tick_ratio"] > 0.95, text  # the realtime plant kept its clock
    assert r["disturbances_applied"] == r["impacts_sent"] > 0, text
    for name in ("plant", "left_arm", "right_arm", "posture"):
        m = r["memory_mb"][name]
        assert 0 < m["end"] < m["start"] + 50, (name, text)
