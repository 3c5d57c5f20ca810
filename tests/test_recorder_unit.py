"""The recorder's message -> column-buffer logic, without Zenoh."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import recorder_fixtures as fx
import rerun as rr
from rerun.chunk import RrdReader

from musclenet.nodes.record.arm_view import ArmView
from musclenet.nodes.record.blueprint import default_blueprint, panels_for
from musclenet.nodes.record.rerun_log import RecordLogger, message_count
from musclenet.nodes.record.stream_stats import StreamStats
from musclenet.protocol import codec
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import NodeEvent, ReflexParams
from musclenet.protocol.runtime.goodbye import GOODBYE

ROOT, ROBOT = "musclenet", "musashi"
SENSORS = f"{ROOT}/{ROBOT}/left_arm/sensors"
COMMAND = f"{ROOT}/{ROBOT}/left_arm/command"


def make_logger() -> RecordLogger:
    logger = RecordLogger(ROOT, ROBOT)
    logger.set_plant_info(fx.plant_info())
    return logger


def test_garbage_is_protocol_error() -> None:
    for g in fx.GARBAGE:
        with pytest.raises(ProtocolError):
            codec.decode(g)


def test_frames_fill_columns_and_delta_f() -> None:
    logger = make_logger()
    for seq in range(5):
        logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", seq)))
    tension = logger.scalars[f"{ROBOT}/left_arm/sensors/tension"]
    assert len(tension) == 5 and tension.extract == {}
    (times, ticks, matrix), = tension.segments()
    assert ticks == [0, 1, 2, 3, 4]
    assert times == pytest.approx([0, 0.002, 0.004, 0.006, 0.008])
    assert matrix.shape == (5, 10)
    length = logger.scalars[f"{ROBOT}/left_arm/sensors/length"]
    assert length.extract == {8: "m9", 9: "m10"}
    joints = logger.scalars[f"{ROBOT}/left_arm/sensors/joint_angle"]
    assert joints.extract == {3: "E_p"}
    delta = logger.scalars[f"{ROBOT}/left_arm/sensors/delta_f"]
    assert len(delta) == 4  # the first frame has no predecessor
    expected = fx.frame("left_arm", 1).tension - fx.frame("left_arm", 0).tension
    np.testing.assert_allclose(delta.rows[0], expected)
    c_prime = logger.scalars[f"{ROBOT}/left_arm/params/c_prime"]
    assert [float(r[0]) for r in c_prime.rows] == [15.0] * 4
    s = logger.stats.streams[SENSORS]
    assert (s.received, s.decoded, s.malformed, s.seq_gaps, s.logged) == (5, 5, 0, 0, 0)


def test_seq_gaps_and_missing() -> None:
    logger = make_logger()
    for seq in (0, 1, 2, 5, 6, 10, 10, 11):
        logger.ingest(COMMAND, codec.encode(fx.command("left_arm", seq)))
    s = logger.stats.streams[COMMAND]
    assert s.seq_gaps == 2
    assert s.seq_missing == 2 + 3
    assert s.seq_backwards == 0 and s.rejected == 1  # the repeated 10 is refused, not logged
    assert s.first_seq == 0 and s.as_dict()["first_seq"] == 0 and "last_seq" not in s.as_dict()
    ref = logger.scalars[f"{ROBOT}/left_arm/command/ref_length"]
    assert len(ref) == 7 and ref.extract[8] == "m9"


def test_delta_f_skips_across_a_gap() -> None:
    logger = make_logger()
    for seq in (0, 1, 4, 5):
        logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", seq)))
    assert logger.scalars[f"{ROBOT}/left_arm/sensors/delta_f"].ticks == [1, 5]


def test_malformed_counted_and_reported() -> None:
    seen: list[tuple[StreamStats, ProtocolError]] = []
    logger = RecordLogger(ROOT, ROBOT, on_malformed=lambda s, e: seen.append((s, e)))
    for g in fx.GARBAGE:
        assert logger.ingest(SENSORS, g) is None
    logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", 0)))
    s = logger.stats.streams[SENSORS]
    assert (s.received, s.decoded, s.malformed) == (len(fx.GARBAGE) + 1, 1, len(fx.GARBAGE))
    assert len(seen) == len(fx.GARBAGE) and s.last_error
    assert message_count(logger.stats, "SensorFrame") == 1


def test_reflex_params_and_events() -> None:
    logger = make_logger()
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/params_set",
                  codec.encode(ReflexParams(limb="left_arm", c_prime=22.0)))
    for seq in range(3):
        logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", seq)))
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/reflex", codec.encode(fx.reflex("left_arm", 2)))
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/events",
                  codec.encode(NodeEvent(node="limb/left_arm", kind="watchdog", text="hold", level="warn",
                                         seq=2, t=0.004)))
    assert [float(r[0]) for r in logger.scalars[f"{ROBOT}/left_arm/params/c_prime"].rows] == [22.0, 22.0]
    text = logger.texts[f"{ROBOT}/left_arm/reflex"]
    assert text.levels == ["INFO"] and "#9 biceps" in text.texts[0] and "C′=22" in text.texts[0]
    assert logger.scalars[f"{ROBOT}/left_arm/reflex/marker"].ticks == [2]
    ev = logger.texts[f"{ROBOT}/left_arm/events"]
    assert ev.levels == ["WARN"] and ev.ticks == [2]


def test_liveliness_lines() -> None:
    logger = RecordLogger(ROOT, ROBOT)
    logger.liveliness(f"{ROOT}/{ROBOT}/alive/limb/left_arm", True)
    logger.liveliness(f"{ROOT}/{ROBOT}/alive/limb/left_arm", False)
    buf = logger.texts[f"{ROBOT}/alive/limb/left_arm"]
    assert buf.texts == ["up: limb/left_arm", "down (went away without a goodbye): limb/left_arm"]
    assert buf.levels == ["INFO", "WARN"]


def test_a_node_that_said_goodbye_goes_down_at_info() -> None:
    """A deliberate stop (NodeEvent node_stopping before the token goes) is news, not a fault;
    the next departure without a goodbye is a WARN again."""
    logger = RecordLogger(ROOT, ROBOT)
    token = f"{ROOT}/{ROBOT}/alive/limb/left_arm"
    logger.liveliness(token, True)
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/events",
                  codec.encode(NodeEvent(node="limb/left_arm", kind=GOODBYE, text="stopping (by SIGINT)")))
    logger.liveliness(token, False)
    logger.liveliness(token, True)
    logger.liveliness(token, False)
    buf = logger.texts[f"{ROBOT}/alive/limb/left_arm"]
    assert buf.levels == ["INFO", "INFO", "INFO", "WARN"]
    assert buf.texts[1] == "down (stopped): limb/left_arm"


def test_flush_writes_entities_and_counts_logged(tmp_path: Path) -> None:
    logger = make_logger()
    for seq in range(50):
        logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", seq)))
        logger.ingest(COMMAND, codec.encode(fx.command("left_arm", seq)))
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/base", codec.encode(fx.base("left_arm", 0)))
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/reflex", codec.encode(fx.reflex("left_arm", 10)))
    path = tmp_path / "unit.rrd"
    rec = rr.RecordingStream("musclenet-test")
    rec.set_sinks(rr.FileSink(str(path)))
    rec.send_blueprint(default_blueprint(ROBOT, logger.plant_info))
    assert logger.flush(rec) > 0
    assert logger.pending_rows() == 0
    rec.flush(timeout_sec=10)
    rec.disconnect()
    assert logger.stats.streams[SENSORS].logged == 50
    assert logger.stats.streams[COMMAND].logged == 50
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    base = f"/{ROBOT}/left_arm"
    for entity in ("sensors/tension", "sensors/delta_f", "sensors/length", "sensors/length/m9",
                   "sensors/joint_angle", "sensors/joint_angle/E_p", "sensors/ref_length/m10",
                   "command/ref_length/m10", "base/ref_length/m9", "params/c_prime", "reflex",
                   "reflex/marker"):
        assert f"{base}/{entity}" in rows, (entity, sorted(rows))
    assert f"/{ROBOT}/plant/info" in rows


def test_blueprint_panels_follow_plant_info() -> None:
    (left, right) = panels_for(fx.plant_info())
    assert left.elbow == "E_p" and left.muscles == ("m9", "m10")
    assert right.limb == "right_arm"
    assert default_blueprint(ROBOT) is not None


def test_arm_view_bodies_and_tendons(tmp_path: Path) -> None:
    model = tmp_path / "arms.xml"
    model.write_text(fx.arms_xml())
    view, warnings = ArmView.load(fx.plant_info(), ROBOT, model, rate_hz=30.0)
    assert view is not None, warnings
    assert warnings == []
    logs = view.update("left_arm", fx.frame("left_arm", 0))
    paths = [p for p, _ in logs]
    bodies = [f"{ROBOT}/arms/bodies/{view.model.body(b).name}" for b in range(1, view.model.nbody)]
    assert paths == bodies + [f"{ROBOT}/arms/tendons"]  # posed from the joint angles: no BodyPoses
    assert view.update("right_arm", fx.frame("right_arm", 1)) == []  # within 1/30 s of sim time
    assert view.update("left_arm", fx.frame("left_arm", 20))  # 0.04 s later
    assert set(view.tendon_owner.values()) == {("left_arm", 8), ("right_arm", 8)}


def test_arm_view_degrades(tmp_path: Path) -> None:
    view, warnings = ArmView.load(fx.plant_info(), ROBOT, tmp_path / "missing.xml")
    assert view is None and "no model" in warnings[0]
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint name='x'/><geom size='0.1'/></body></worldbody></mujoco>")
    view, warnings = ArmView.load(fx.plant_info(), ROBOT, bad)
    assert view is None and any("not in bad.xml" in w for w in warnings)
