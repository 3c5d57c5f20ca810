"""The loop monitor: stalls reported once with their length, a stuck stop forced to end.

Unit tests drive ``check(now)`` with their own clock; the process tests serve a mock driver
whose write blocks (``tests/stall_driver.py``) with the real ``musclenet plant``.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest
from net_helpers import PY, Proc, free_port

from musclenet.nodes.plant.tick_stats import OverrunReports
from musclenet.protocol.runtime.loop_monitor import EXIT_STUCK, LoopMonitor

TESTS = Path(__file__).resolve().parent


class Log:
    def __init__(self) -> None:
        self.rows: list[tuple[str, str, dict[str, float]]] = []
        self.exits = 0

    def report(self, kind: str, _text: str, level: str, data: dict[str, float]) -> None:
        self.rows.append((kind, level, data))

    def kinds(self) -> list[str]:
        return [r[0] for r in self.rows]


def _monitor(log: Log, stop: list[bool]) -> LoopMonitor:
    def force() -> None:
        log.exits += 1

    return LoopMonitor(log.report, lambda: stop[0], stall_s=1.0, stop_grace_s=3.0, force_exit=force)


def test_a_stall_is_reported_once_then_its_end_with_its_length() -> None:
    log, stop = Log(), [False]
    mon = _monitor(log, stop)
    t0 = mon.last_beat
    mon.check(t0 + 0.9)
    assert log.rows == []  # within stall_s: nothing
    mon.check(t0 + 1.2)
    mon.check(t0 + 2.0)
    assert log.kinds() == ["loop_stalled"] and log.rows[0][1] == "error"
    assert log.rows[0][2]["gap_s"] == pytest.approx(1.2)
    mon.last_beat = t0 + 2.5  # the loop ticks again
    mon.check(t0 + 2.6)
    assert log.kinds() == ["loop_stalled", "loop_resumed"]
    assert log.rows[1][2]["stall_s"] == pytest.approx(2.5)
    assert mon.stalls == 1 and mon.longest_stall_s == pytest.approx(2.5)
    mon.check(t0 + 4.0)  # 1.5 s since the last beat: a second stall
    assert log.kinds()[-1] == "loop_stalled" and mon.stalls == 2
    assert log.exits == 0


def test_a_stop_the_loop_never_sees_forces_the_exit_after_the_grace() -> None:
    log, stop = Log(), [False]
    mon = _monitor(log, stop)
    t0 = mon.last_beat
    stop[0] = True
    mon.check(t0 + 0.1)  # the stop is seen here
    mon.check(t0 + 3.0)
    assert log.exits == 0  # not yet 3 s since the stop was seen
    mon.check(t0 + 3.2)
    assert log.kinds()[-1] == "stop_forced" and log.exits == 1


def test_a_loop_that_keeps_ticking_after_a_stop_is_not_forced() -> None:
    log, stop = Log(), [True]
    mon = _monitor(log, stop)
    t0 = mon.last_beat
    for k in range(1, 60):
        mon.last_beat = t0 + 0.1 * k  # a slow but live shutdown
        mon.check(t0 + 0.1 * k + 0.05)
    assert log.exits == 0 and "stop_forced" not in log.kinds()


def test_the_thread_reports_a_real_stall() -> None:
    log = Log()
    with LoopMonitor(log.report, lambda: False, stall_s=0.2, check_s=0.02) as mon:
        time.sleep(0.5)  # no beats
        assert "loop_stalled" in log.kinds()
        mon.beat()
        time.sleep(0.1)
    assert log.kinds()[:2] == ["loop_stalled", "loop_resumed"]


def _plant(*sets: str, clock: str = "realtime", port: int = 0, extra: tuple[str, ...] = ()) -> Proc:
    port = port or free_port()
    argv = [PY, "-m", "musclenet.nodes.cli", "plant", "--driver", "stall_driver:StallDriver",
            "--clock", clock, "--listen", f"tcp/127.0.0.1:{port}", *extra,
            *[a for s in sets for a in ("--set", s)]]
    env = {"PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    return Proc("plant", argv, env=env)


def test_the_plants_own_stall_does_not_hold_a_healthy_limb() -> None:
    """The watchdog counts a limb's silence from the first frame after its last command."""
    port = free_port()
    # watchdog 0.3 s, stall 0.9 s (3x, under the monitor's 1 s): a limb starved on a loaded
    # machine may well be silent for 0.2 s on its own (docs/reliability.md, the soak)
    plant = _plant("stall_at=1.0", "stall_s=0.9", port=port, extra=("--wait-for", "left_arm",
                                                                   "--watchdog", "0.3"))
    limb = Proc("limb", [PY, "-m", "musclenet.nodes.cli", "limb", "--limb", "left_arm", "--listen",
                         "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{port}"])
    try:
        plant.wait_line("[plant] running", 30)
        plant.wait_line("[stall_driver] stalled 0.9 s", 15)  # at tick 500: 3x the watchdog
        time.sleep(0.3)  # the watchdog had its chance to fire on the ticks after it
        assert "watchdog_hold" not in plant.output, plant.output
    finally:
        limb.stop()
        plant.stop()


@pytest.mark.skipif(sys.platform != "linux", reason="signals and process groups as on Linux")
def test_a_plant_whose_driver_hangs_for_good_reports_it_and_still_stops() -> None:
    plant = _plant("stall_at=0.2", "stall_s=inf")
    try:
        plant.wait_line("[plant] running", 30)
        line = plant.wait_line("loop_stalled", 10)
        assert "error" in line
        t0 = time.monotonic()
        plant.signal(signal.SIGINT)
        rc = plant.wait(15)
        assert rc == EXIT_STUCK, plant.output
        assert time.monotonic() - t0 < 8.0
        assert "stop_forced" in plant.output
    finally:
        plant.stop()


def test_a_plant_that_stalls_once_reports_the_stall_and_its_end_then_goes_on() -> None:
    plant = _plant("stall_at=0.2", "stall_s=1.5")
    try:
        plant.wait_line("[plant] running", 30)
        assert "error" in plant.wait_line("loop_stalled", 10)
        assert "1." in plant.wait_line("loop_resumed", 10)  # a stall of about 1.5 s
        assert "tick_overrun" in plant.output
        plant.signal(signal.SIGINT)
        assert plant.wait(15) == 0, plant.output
        summary = plant.wait_line("[plant] summary", 1)
        assert '"stalls": 1' in summary and '"tick_overruns": ' in summary
    finally:
        plant.stop()


def test_frames_report_what_the_driver_applied_not_what_the_plant_sent() -> None:
    """``Driver.write`` returns what was applied; the frames' ref_length is that."""
    from net_helpers import Collector, key
    from stall_driver import ShortfallDriver

    from musclenet.plant.drivers.mock import MockConfig
    from musclenet.protocol.messages import SensorFrame
    from musclenet.protocol.runtime.children import free_port as port_of
    from musclenet.protocol.session import NetworkOptions, open_session

    port = port_of()
    argv = [PY, "-m", "musclenet.nodes.cli", "plant", "--driver", "stall_driver:ShortfallDriver",
            "--clock", "realtime", "--listen", f"tcp/127.0.0.1:{port}"]
    env = {"PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    plant = Proc("plant", argv, env=env)
    try:
        plant.wait_line("[plant] running", 30)
        with open_session(NetworkOptions(connect=(f"tcp/127.0.0.1:{port}",))) as s:
            sensors = Collector(s, key("left_arm", "sensors"))
            deadline = time.monotonic() + 10
            while len(sensors.messages(SensorFrame)) < 3 and time.monotonic() < deadline:
                time.sleep(0.05)
            frames = sensors.messages(SensorFrame)
            assert frames, plant.output
            # the plant holds what write(0, 0, {}) returned (rest - 1 mm) and sends it every
            # tick; the driver applies 1 mm less again, and that is what the frames report
            sent = MockConfig().rest_length - ShortfallDriver.SHORTFALL_M
            assert all(abs(v - (sent - ShortfallDriver.SHORTFALL_M)) < 1e-12
                       for v in frames[-1].ref_length), frames[-1].ref_length
    finally:
        plant.stop()


def test_an_overrun_longer_than_any_reported_is_never_rate_limited() -> None:
    reports = OverrunReports(interval=1.0)
    assert reports.should_report(10.0, 0.031)
    assert not reports.should_report(10.01, 0.025)  # within the second and not the worst
    assert reports.should_report(10.02, 0.6)  # the 0.6 s stall right after: still an event
    assert not reports.should_report(10.7, 0.5)
    assert reports.should_report(11.1, 0.022)  # a second after the last event
