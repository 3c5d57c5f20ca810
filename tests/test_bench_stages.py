"""bench_stages: every per-tick stage is timed in every mode (a tiny run)."""
from __future__ import annotations

from musclenet.nodes.lab.bench import stages as bench_stages


def test_every_stage_and_mode_is_timed(capsys) -> None:
    assert bench_stages.main(["-n", "3", "--gap-ms", "0.1"]) == 0
    out = capsys.readouterr().out
    names = [name for name, _ in bench_stages.stages()]
    assert len(names) == 12 and all(name in out for name in names)
    result = bench_stages.measure(3, 0.0001)
    assert set(result) == set(names)
    assert all(set(modes) == set(bench_stages.MODES) and all(v[1] > 0 for v in modes.values())
               for modes in result.values())
