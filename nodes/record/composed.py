"""The recording of a composed run: the bus's samples through the recorder's own logger.

In a composed run (``nodes/launch/compose.py``) no recorder process subscribes; the bus hands
every sample published under ``{root}/{robot}/`` to ``Tap.add`` (a node's message as itself,
``Delivered``, exactly what its bytes decode to; other samples as bytes), and ``Tap.write``
puts them through the same ``RecordLogger`` (decode where there are only bytes, per-stream
counters, rows, the 3D view) into the ``.rrd`` after the run, and writes
``recorder_stats.json`` beside it. Doing it after the tick loop instead of between ticks
costs the same CPU but keeps it off the lockstep loop (docs/performance.md has the figures).
"""
from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import rerun as rr

from musclenet.nodes.record.arm_view import ArmView
from musclenet.nodes.record.blueprint import default_blueprint
from musclenet.nodes.record.recorder import STATS_FILE
from musclenet.nodes.record.rerun_log import RecordLogger
from musclenet.protocol.messages import PlantInfo, ReflexParams
from musclenet.protocol.runtime.inbox import Delivered, Received

#: rows are sent to Rerun every this many samples (the recorder's default --flush-every)
FLUSH_EVERY = 2000


@dataclass
class Tap:
    """Every sample of one robot's keys, in publishing order, for the recording."""

    root: str
    robot: str
    samples: list[Received] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._prefix = f"{self.root}/{self.robot}/"

    def add(self, rx: Received) -> None:
        if rx.key.startswith(self._prefix):
            self.samples.append(rx)

    def write(self, out: Path, info: PlantInfo | None, params: list[ReflexParams],
              c_prime: float = 15.0, model: Path | None = None, view_hz: float = 30.0,
              no_3d: bool = False, recording_id: str | None = None) -> dict:
        """Write ``out`` (.rrd) and ``recorder_stats.json`` next to it; return the stats."""
        t0 = time.monotonic()
        out.parent.mkdir(parents=True, exist_ok=True)
        recording_id = recording_id or str(uuid.uuid4())
        rec = rr.RecordingStream("musclenet", recording_id=recording_id)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.set_sinks(rr.FileSink(str(out)))
        logger = RecordLogger(self.root, self.robot, default_c_prime=c_prime)
        rec.send_blueprint(default_blueprint(self.robot, info))
        if info is not None:
            logger.set_plant_info(info)
            view = None if no_3d else ArmView.load(info, self.robot, model, view_hz)[0]
            if view is not None:
                logger.frame_hook, logger.pose_hook = view.update, view.poses
                logger.add_statics(view.statics())
        for p in params:
            logger.set_params(p)
        for i, rx in enumerate(self.samples):
            if type(rx) is Delivered:
                logger.ingest(rx.key, b"", rx.message)
            else:
                logger.ingest(rx.key, rx.payload)
            if i % FLUSH_EVERY == FLUSH_EVERY - 1:
                logger.flush(rec)
        logger.flush(rec)
        rec.flush(timeout_sec=30.0)
        rec.disconnect()
        body = logger.stats.as_dict()
        body.update({"recording": str(out), "recording_id": recording_id, "samples": len(self.samples),
                     "composed": True, "write_s": round(time.monotonic() - t0, 3),
                     "plant_info": info is not None})
        (out.with_name(STATS_FILE)).write_text(json.dumps(body, indent=2) + "\n")
        return body
