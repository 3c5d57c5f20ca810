"""A mock robot whose ``write`` blocks once (tests of the plant's stall handling).

``--set stall_at=T`` (sim s) and ``--set stall_s=S`` (wall s; ``inf``: forever, ignoring every
stop) make the write at sim time T sleep S seconds: what a hung hardware call or a frozen
wait inside the loop looks like from outside.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping

from musclenet.plant.drivers.mock import MockDriver


class StallDriver(MockDriver):
    stall_at = math.inf
    stall_s = 0.0

    @classmethod
    def from_options(cls, options: Mapping[str, str]) -> StallDriver:
        opts = dict(options)
        stall_at, stall_s = float(opts.pop("stall_at", "inf")), float(opts.pop("stall_s", "0"))
        driver = super().from_options(opts)
        assert isinstance(driver, StallDriver)
        driver.stall_at, driver.stall_s = stall_at, stall_s
        return driver

    def write(self, t, dt, commands):  # type: ignore[no-untyped-def]
        if t >= self.stall_at:
            self.stall_at = math.inf
            if math.isinf(self.stall_s):
                threading.Event().wait()  # never returns: only the loop monitor can end this
            time.sleep(self.stall_s)
            # for the tests to wait on: the plant's tick_overrun event is at most one a second,
            # so on a loaded machine an earlier late tick can take the stall's report
            print(f"[stall_driver] stalled {self.stall_s:g} s at t={t:.3f}", flush=True)
        return super().write(t, dt, commands)


class ShortfallDriver(MockDriver):
    """A mock whose motors fall 1 mm short of every reference: ``write`` returns what it
    applied, which is not what it was asked (tests that the plant reports the former)."""

    SHORTFALL_M = 0.001

    def write(self, t, dt, commands):  # type: ignore[no-untyped-def]
        applied = super().write(t, dt, commands)
        return {limb: ref - self.SHORTFALL_M for limb, ref in applied.items()}
