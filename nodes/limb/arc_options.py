"""Command-line flags of the further reflex arcs (``musclenet limb``; fields of ReflexParams).

Kept out of ``nodes/limb/node.py`` so the limb's own code stays about the process. Every flag maps
to one ``ReflexParams`` field (``docs/protocol.md`` §6.6 gives units, defaults and ranges);
a flag left out keeps the value from the defaults or the ``--params`` TOML file.
"""
from __future__ import annotations

import argparse
from typing import Any

#: (flag, ReflexParams field, help). Values are SI: s, N, m, m per N.
ARC_FLOAT_FLAGS: tuple[tuple[str, str, str], ...] = (
    ("--stretch-delay", "stretch_delay", "stretch arc transmission delay in s (0 … 0.1; default 0)"),
    ("--golgi-threshold", "golgi_threshold", "Golgi: tension threshold in N (default 150)"),
    ("--golgi-gain", "golgi_gain", "Golgi: relaxation in m per N over the threshold (default 1e-4; "
                                   "0: fixed --golgi-relax)"),
    ("--golgi-relax", "golgi_relax", "Golgi: largest (or fixed) relaxation in m (default 0.010)"),
    ("--golgi-recovery", "golgi_recovery", "Golgi: recovery time in s (default 0.5)"),
    ("--golgi-delay", "golgi_delay", "Golgi: transmission delay in s (0 … 0.1; default 0)"),
    ("--recip-relax", "recip_relax", "reciprocal: antagonist relaxation in m (default 0.005)"),
    ("--recip-time", "recip_time", "reciprocal: return time in s (default 0.5)"),
    ("--recip-delay", "recip_delay", "reciprocal: extra delay after the stretch trigger in s (default 0)"),
)


def add_arc_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("further reflex arcs (all off by default)")
    group.add_argument("--golgi", action="store_true", default=None,
                       help="Golgi tendon reflex: relax a muscle whose tension exceeds the threshold")
    group.add_argument("--reciprocal", action="store_true", default=None,
                       help="reciprocal innervation: a stretch reflex relaxes the muscle's antagonists")
    group.add_argument("--golgi-allows-stretch", action="store_true", default=None,
                       help="Golgi does not release/block the muscle's stretch reflex (offsets just add)")
    for flag, name, help_ in ARC_FLOAT_FLAGS:
        group.add_argument(flag, type=float, default=None, dest=name, help=help_)


def arc_values(args: argparse.Namespace) -> dict[str, Any]:
    """The ReflexParams fields the arc flags set (only those given)."""
    out: dict[str, Any] = {}
    if getattr(args, "golgi", None):
        out["golgi"] = True
    if getattr(args, "reciprocal", None):
        out["reciprocal"] = True
    if getattr(args, "golgi_allows_stretch", None):
        out["golgi_inhibits_stretch"] = False
    for _, name, _ in ARC_FLOAT_FLAGS:
        if getattr(args, name, None) is not None:
            out[name] = getattr(args, name)
    return out


#: ReflexParams float fields the experiment runner and the tuner may set, with their limb flags.
FLOAT_FLAGS: dict[str, str] = {"c_prime": "--c-prime", "dl_stretch": "--dl-stretch", "dt_loose": "--dt-loose",
                               "c_velocity": "--c-velocity",
                               **{name: flag for flag, name, _ in ARC_FLOAT_FLAGS}}


def limb_flags(values: dict[str, Any]) -> list[str]:
    """``musclenet limb`` flags that set these ReflexParams fields (the inverse of ``arc_values``).

    Floats become ``--flag value``; the switches ``golgi``/``reciprocal`` (True),
    ``golgi_inhibits_stretch`` (False) and ``enabled`` (False) become their flags.
    """
    out: list[str] = []
    for key, value in values.items():
        if key in FLOAT_FLAGS:
            out += [FLOAT_FLAGS[key], repr(float(value))]
        elif key in ("golgi", "reciprocal"):
            out += [f"--{key}"] if value else []
        elif key == "golgi_inhibits_stretch":
            out += [] if value else ["--golgi-allows-stretch"]
        elif key == "enabled":
            out += [] if value else ["--no-reflex"]
        else:
            raise ValueError(f"no limb flag for reflex parameter {key!r}")
    return out
