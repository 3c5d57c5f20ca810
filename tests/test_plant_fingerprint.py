"""The fixed-seed driver fingerprint: the same code gives the same bits, a change shows where."""
from __future__ import annotations

import numpy as np

from musclenet.plant.musashi import fingerprint


def test_a_run_repeats_bit_for_bit_and_a_sensor_change_shows_only_in_the_sensors(tmp_path) -> None:
    a = fingerprint.record(ticks=300)  # includes the first impact (tick 250)
    b = fingerprint.record(ticks=300)
    same, lines = fingerprint.compare(a, b)
    assert same and all(line.endswith("identical") for line in lines)
    noisier = fingerprint.record({"tension_noise": "0.6"}, ticks=300)
    same, lines = fingerprint.compare(a, noisier)
    assert not same
    changed = {line.split()[0] for line in lines if not line.endswith("identical")}
    assert changed == {"tension"}  # load-cell noise is read, it does not act on the arm
    assert a["qpos"].shape == (300, noisier["qpos"].shape[1]) and np.ptp(a["qpos"][:, 3]) > 1e-3


def test_the_command_line_compares_files(tmp_path) -> None:
    run = fingerprint.record(ticks=20)
    np.savez(tmp_path / "a.npz", **run)
    np.savez(tmp_path / "b.npz", **run)
    run["f"] = run["f"] + 1e-12
    np.savez(tmp_path / "c.npz", **run)
    assert fingerprint.main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "b.npz")]) == 0
    assert fingerprint.main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "c.npz")]) == 1
    assert fingerprint.main(["bogus"]) == 2
    assert fingerprint.main(["run", str(tmp_path / "d.npz"), "tension_noise"]) == 2  # not key=value
    assert not (tmp_path / "d.npz").exists()
