"""What forged input can do to a recording (issue 20): the recorder's timeline and caps."""
from __future__ import annotations

from dataclasses import replace

import recorder_fixtures as fx

from musclenet.nodes.record.record_limits import MAX_COUNTERS_PER_KEY, MAX_TIMELINE_S, UNKNOWN_KEY_MESSAGES
from musclenet.nodes.record.rerun_log import RecordLogger
from musclenet.protocol import codec
from musclenet.protocol.messages import NodeEvent, NodeStatus, PlantInfo

ROOT, ROBOT = "musclenet", "musashi"
SENSORS = f"{ROOT}/{ROBOT}/left_arm/sensors"


def make_logger() -> RecordLogger:
    logger = RecordLogger(ROOT, ROBOT)
    logger.set_plant_info(fx.plant_info())
    return logger


def test_a_far_future_frame_neither_moves_the_timeline_nor_stops_the_genuine_stream() -> None:
    logger = make_logger()
    for seq in range(3):
        logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", seq)))
    logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", 17334)))  # t agrees with its seq
    logger.ingest(SENSORS, codec.encode(replace(fx.frame("left_arm", 3), t=1e300)))
    for seq in range(3, 6):
        logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", seq)))
    assert logger.scalars[f"{ROBOT}/left_arm/sensors/tension"].ticks == [0, 1, 2, 3, 4, 5]
    assert logger.now_tick == 5 and logger.now_t < 0.02
    s = logger.stats.streams[SENSORS]
    assert s.rejected == 2 and s.seq_gaps == 0


def test_body_must_match_key_and_name_a_declared_limb() -> None:
    logger = make_logger()
    logger.ingest(SENSORS, codec.encode(fx.frame("right_arm", 0)))
    ghost = f"{ROOT}/{ROBOT}/ghost/sensors"
    logger.ingest(ghost, codec.encode(fx.frame("ghost", 0)))
    assert logger.stats.streams[SENSORS].rejected == 1
    assert logger.stats.streams[ghost].rejected == 1
    assert not logger.scalars


def test_times_without_a_tick_stay_on_the_timeline() -> None:
    logger = make_logger()
    logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", 7)))
    ev = NodeEvent(node="limb/left_arm", kind="x", text="forged", seq=3, t=1e300)
    st = NodeStatus(node="plant/plant", stamp_ns=0, t=-1e200, counters={"a": 1.0})
    logger.ingest(f"{ROOT}/{ROBOT}/left_arm/events", codec.encode(ev))
    logger.ingest(f"{ROOT}/{ROBOT}/plant/status", codec.encode(st))
    times = [t for b in (*logger.texts.values(), *logger.scalars.values()) for t in b.times]
    assert times and all(abs(t) <= MAX_TIMELINE_S for t in times)


def test_an_unknown_key_and_a_status_flood_are_capped() -> None:
    logger = make_logger()
    made_up = f"{ROOT}/{ROBOT}/zz-unknown/events"
    for i in range(3 * UNKNOWN_KEY_MESSAGES):
        logger.ingest(made_up, codec.encode(NodeEvent(node="x", kind="x", text=str(i))))
    assert len(logger.texts[f"{ROBOT}/zz-unknown/events"]) == UNKNOWN_KEY_MESSAGES
    assert logger.stats.streams[made_up].capped == 2 * UNKNOWN_KEY_MESSAGES
    status = NodeStatus(node="plant/plant", stamp_ns=0, t=0.0,
                        counters={f"c{i}": 1.0 for i in range(1000)})
    logger.ingest(f"{ROOT}/{ROBOT}/plant/status", codec.encode(status))
    assert sum(1 for p in logger.scalars if p.startswith(f"{ROBOT}/plant/status/")) == MAX_COUNTERS_PER_KEY


def test_a_put_plant_info_is_not_adopted() -> None:
    logger = make_logger()
    forged = PlantInfo(robot="musashi", limbs=(fx.limb_info("ghost"),), control_hz=1.0, physics_hz=1.0)
    logger.ingest(f"{ROOT}/{ROBOT}/plant/info", codec.encode(forged))
    assert [lb.name for lb in logger.plant_info.limbs] == ["left_arm", "right_arm"]
    logger.ingest(SENSORS, codec.encode(fx.frame("left_arm", 0)))
    assert logger.stats.streams[SENSORS].rejected == 0
