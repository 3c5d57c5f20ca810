"""ReplayDriver: recorded frames back tick by tick, from trace.npz and from a recorder .rrd."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from musclenet.nodes.record.rerun_log import RecordLogger
from musclenet.nodes.scenario.trace import Trace
from musclenet.plant.driver import DriverError
from musclenet.plant.drivers.replay import ReplayDriver, load, load_rrd, load_trace
from musclenet.plant.registry import resolve
from musclenet.protocol.codec import encode
from musclenet.protocol.messages import SensorFrame

HZ = 500.0
SHAPES = {"elbow": (3, 1), "wrist": (2, 2)}  # limb -> (muscles, joints)
MISSING = {57}  # a tick the recording lost


def _frames() -> list[SensorFrame]:
    out = []
    for k in range(100):
        if k in MISSING:
            continue
        for limb, (n, m) in SHAPES.items():
            out.append(SensorFrame(limb=limb, seq=k, t=k / HZ, stamp_ns=0, tension=10.0 + k + np.arange(n),
                                   length=0.2 + 1e-4 * k + np.zeros(n), joint_angle=0.01 * k + np.arange(m),
                                   ref_length=np.full(n, 0.19)))
    return out


@pytest.fixture(scope="module")
def trace_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    trace = Trace()
    for f in _frames():
        trace.add(f)
    return trace.save(tmp_path_factory.mktemp("run"))


def test_builtin_name() -> None:
    assert resolve("replay") is ReplayDriver


def test_reads_the_recorded_frame_of_each_tick(trace_path: Path) -> None:
    out = str(trace_path.with_name("c.npz"))
    drv = ReplayDriver.from_options({"file": str(trace_path.parent), "out": out})
    desc = drv.describe()
    assert desc.control_hz == pytest.approx(HZ)
    assert {lb.name: (lb.n_muscles, lb.n_joints) for lb in desc.limbs} == SHAPES
    drv.activate()
    np.testing.assert_array_equal(drv.write(0.0, 0.0, {})["elbow"], np.full(3, 0.19))
    for k in (0, 1, 56, 57, 99):
        s = drv.read(k / HZ, 1 / HZ)
        want = k - 1 if k in MISSING else k  # a lost tick holds the previous frame
        np.testing.assert_array_equal(s["elbow"].tension, 10.0 + want + np.arange(3))
        np.testing.assert_array_equal(s["wrist"].joint_angle, 0.01 * want + np.arange(2))
    assert not drv.finished
    assert drv.read(150 / HZ, 1 / HZ)["elbow"].tension[0] == 10.0 + 99 and drv.finished
    looped = ReplayDriver(load(trace_path), loop=True)
    looped.activate()
    assert looped.read(103 / HZ, 1 / HZ)["elbow"].tension[0] == 10.0 + 3


def test_commands_are_kept_and_saved_next_to_what_was_recorded(trace_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "replay_commands.npz"
    drv = ReplayDriver(load_trace(trace_path), out=out)
    drv.activate()
    drv.write(0.0, 0.0, {})  # the plant's initial write is not a command
    for k in range(10):
        drv.write(k / HZ, 1 / HZ, {"elbow": np.full(3, 0.18 + 1e-3 * k)})
    with pytest.raises(DriverError, match="3 finite lengths"):
        drv.write(0.0, 1 / HZ, {"elbow": np.zeros(4)})
    seq, ref = drv.commands("elbow")
    np.testing.assert_array_equal(seq, np.arange(10))
    drv.close()
    with np.load(out) as data:
        np.testing.assert_allclose(data["elbow/ref_length"][:, 0], 0.18 + 1e-3 * np.arange(10))
        np.testing.assert_array_equal(data["elbow/recorded_applied"], np.full((10, 3), 0.19))
        assert data["wrist/seq"].size == 0


def test_rrd_gives_the_same_streams_as_the_trace(trace_path: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "recording.rrd"
    rec = rr.RecordingStream("musclenet-test")
    rec.set_sinks(rr.FileSink(str(rrd)))
    logger = RecordLogger("musclenet", "robot")
    for f in _frames():
        logger.ingest(f"musclenet/robot/{f.limb}/sensors", encode(f))
    logger.flush(rec)
    rec.flush()
    rec.disconnect()
    a, b = load_trace(trace_path), load_rrd(rrd)
    assert b.control_hz == pytest.approx(a.control_hz) and set(a.limbs) == set(b.limbs)
    for name in a.limbs:
        for field in ("seq", "tension", "length", "joint_angle", "applied"):
            np.testing.assert_allclose(getattr(b.limbs[name], field), getattr(a.limbs[name], field),
                                       err_msg=field)


def test_option_errors(trace_path: Path) -> None:
    with pytest.raises(ValueError, match="file=PATH"):
        ReplayDriver.from_options({})
    with pytest.raises(ValueError, match="unknown option"):
        ReplayDriver.from_options({"file": str(trace_path), "speed": "2"})
    with pytest.raises(ValueError, match="recorded at 500 Hz"):
        ReplayDriver.from_options({"file": str(trace_path), "control_hz": "1000"})
    with pytest.raises(DriverError, match="no limb 'elbow'"):
        ReplayDriver.from_options({"file": str(trace_path), "describe": "mock"})
    with pytest.raises(DriverError, match="no recording"):
        ReplayDriver.from_options({"file": str(trace_path.with_name("nothing.npz"))})
