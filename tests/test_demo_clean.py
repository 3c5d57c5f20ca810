"""A clean `musclenet demo` reads as one: no WARN or ERROR line anywhere in its recording or
its events (a shutdown is news, not a fault), the bodies are drawn, the recording was
compacted, and every node counts the same ticks."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rerun.chunk import RrdReader


def _text_logs(rrd: Path) -> list[tuple[str, str, str]]:
    """(entity, level, text) of every TextLog row in ``rrd``."""
    rows = []
    for chunk in RrdReader(rrd).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        text = next((n for n in names if n.endswith("TextLog:text")), None)
        level = next((n for n in names if n.endswith("TextLog:level")), None)
        if text is None:
            continue
        texts = batch.column(text).to_pylist()
        levels = batch.column(level).to_pylist() if level else [None] * len(texts)
        for t, lv in zip(texts, levels, strict=True):
            rows.append((chunk.entity_path, str((lv or ["INFO"])[0]), str(t[0])))
    return rows


def test_clean_demo_has_no_warning_and_draws_the_bodies(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "musclenet.nodes.cli", "demo", "--runs", str(tmp_path),
                           "--id", "clean"], capture_output=True, text=True, timeout=240, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    run = tmp_path / "clean"
    logs = _text_logs(run / "recording.rrd")
    assert any("down (stopped): limb/left_arm" in text for _, _, text in logs)  # the shutdown is there
    bad = [row for row in logs if row[1] in ("WARN", "ERROR", "CRITICAL")]
    assert bad == [], bad
    events = json.loads((run / "events.json").read_text())["events"]
    assert [e for e in events if e["level"] in ("warn", "error")] == []
    entities = {c.entity_path for c in RrdReader(run / "recording.rrd").stream().to_chunks()}
    for body in ("torso", "left_upper_arm", "left_ulna", "left_radius", "right_radius", "drop_bag"):
        assert f"/musashi/arms/bodies/{body}" in entities
    assert "compacted" in done.stdout
    # one count of the run: the plant's ticks = the limbs' frames = the recorder's = the scenario's
    summary = json.loads((run / "summary.json").read_text())["limbs"]
    ticks = summary["left_arm"]["frames"]
    assert ticks == summary["right_arm"]["frames"] == 2250  # 4.5 s at 500 Hz
    assert f"stopped after {ticks} ticks" in done.stdout
    streams = json.loads((run / "recorder_stats.json").read_text())["streams"]
    for limb in ("left_arm", "right_arm"):
        assert streams[f"musclenet/musashi/{limb}/sensors"]["received"] == ticks
        assert streams[f"musclenet/musashi/{limb}/command"]["received"] == ticks
