"""The plant's tick-time ring: the summary's percentiles without growing per tick."""
from __future__ import annotations

import numpy as np

from musclenet.nodes.plant.tick_stats import TickTimes


def test_short_run_drops_the_first_tick() -> None:
    tt = TickTimes(window=8)
    for k in range(5):
        tt.add(k, 10 + k, 20 + k, 30 + k)
    np.testing.assert_array_equal(tt.series("period"), [1, 2, 3, 4])
    np.testing.assert_array_equal(tt.series("step"), [31, 32, 33, 34])


def test_long_run_keeps_the_last_window_in_order() -> None:
    tt = TickTimes(window=8)
    for k in range(21):
        tt.add(k, -k, 2 * k, 3 * k)
    np.testing.assert_array_equal(tt.series("period"), np.arange(13, 21))
    np.testing.assert_array_equal(tt.series("collect"), 2 * np.arange(13, 21))
    assert TickTimes().series("publish").size == 0
