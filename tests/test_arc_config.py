"""Configuring the arcs: limb flags, the [reflex] TOML table, the runner's flag builder."""
from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from musclenet.nodes.limb import node as limb
from musclenet.nodes.limb.arc_options import limb_flags
from musclenet.protocol.errors import SchemaError
from musclenet.protocol.messages import ReflexParams


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    limb.add_arguments(parser)
    return parser.parse_args(["--limb", "left_arm", *argv])


def test_no_flags_give_the_defaults() -> None:
    args = parse([])
    assert limb.load_params(None, "left_arm", args) == ReflexParams(limb="left_arm")


def test_flags_set_the_arc_fields() -> None:
    args = parse(["--golgi", "--golgi-threshold", "120", "--golgi-gain", "0", "--golgi-relax", "0.008",
                  "--golgi-recovery", "0.3", "--golgi-delay", "0.02", "--reciprocal", "--recip-relax",
                  "0.004", "--recip-time", "0.25", "--recip-delay", "0.01", "--stretch-delay", "0.03",
                  "--golgi-allows-stretch"])
    p = limb.load_params(None, "left_arm", args)
    assert (p.golgi, p.golgi_threshold, p.golgi_gain, p.golgi_relax, p.golgi_recovery, p.golgi_delay) == (
        True, 120.0, 0.0, 0.008, 0.3, 0.02)
    assert (p.reciprocal, p.recip_relax, p.recip_time, p.recip_delay, p.stretch_delay) == (
        True, 0.004, 0.25, 0.01, 0.03)
    assert p.golgi_inhibits_stretch is False


def test_toml_reflex_table_then_flags_win(tmp_path: Path) -> None:
    path = tmp_path / "best.toml"
    path.write_text("[reflex]\nc_prime = 12.0\ngolgi = true\ngolgi_threshold = 140\nrecip_relax = 0.002\n")
    p = limb.load_params(path, "left_arm", parse(["--golgi-threshold", "160"]))
    assert (p.c_prime, p.golgi, p.golgi_threshold, p.recip_relax) == (12.0, True, 160.0, 0.002)


def test_out_of_range_flag_is_a_clear_error() -> None:
    with pytest.raises(SchemaError, match="golgi_delay must be >= 0 and <= 0.1 s"):
        limb.load_params(None, "left_arm", parse(["--golgi-delay", "0.5"]))


def test_runner_flags_round_trip() -> None:
    values = {"c_prime": 12.0, "dl_stretch": 0.02, "golgi": True, "golgi_threshold": 130.0,
              "reciprocal": True, "recip_relax": 0.004, "golgi_inhibits_stretch": False,
              "stretch_delay": 0.02}
    p = limb.load_params(None, "left_arm", parse(limb_flags(values)))
    for key, value in values.items():
        assert getattr(p, key) == value, key
    assert limb_flags({"enabled": False, "golgi": False}) == ["--no-reflex"]
    with pytest.raises(ValueError, match="no limb flag"):
        limb_flags({"inhibition": ((1,),)})
