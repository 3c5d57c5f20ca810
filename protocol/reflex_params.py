"""``ReflexParams``, the reflex parameters of one limb, with everything said about each field
once: its wire kind, unit, valid range, command-line help and tuning range live in the field's
metadata (``param``). The limb's flags (``nodes/limb/arc_options.py``), the ranges checked
here and ``musclenet tune``'s search space are derived from it (``tunable``, ``FLAG_FIELDS``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from musclenet.protocol.errors import SchemaError
from musclenet.protocol.message_base import _REQUIRED, Message, _finite, wire

TRIGGERS = ("tension", "velocity")

#: Longest transmission delay an arc may have (s); the paper's arcs have none, nerves 10-50 ms.
MAX_DELAY = 0.1


def param(default: float, unit: str, help: str, *, arc: str = "", lo: float | None = None,  # noqa: A002
          lo_open: bool = False, hi: float | None = None,
          search: tuple[float, float, bool] | None = None) -> Any:
    """A float ``ReflexParams`` field: its default, SI ``unit``, the ``musclenet limb`` flag's
    ``help``, the ``arc`` it belongs to, its valid range [``lo`` (excluded if ``lo_open``),
    ``hi``] when checked generically, and ``search`` = (low, high, log scale) for the tuner."""
    meta = {"wire": "float", "unit": unit, "help": help, "arc": arc, "lo": lo, "lo_open": lo_open,
            "hi": hi, "search": search}
    assert default is not _REQUIRED
    return field(default=default, metadata=meta)


@dataclass(frozen=True, eq=False)
class ReflexParams(Message):
    """The stretch-reflex parameters of one limb (SI units).

    ``c_prime``: tension-jump threshold C' (N per sample). ``dl_stretch``: contraction (m).
    ``dt_loose``: loosening time (s). ``retrigger``: a muscle already in reflex may trigger
    again (restarting its contraction). ``trigger``: "tension" (Δf > C') or "velocity"
    (Δl > c_velocity, m per sample). ``inhibition``: per muscle index, the indices inhibited
    while it reflexes; empty = use the limb's default map. ``apply_seq``: the tick from which
    a ``params_set`` takes effect (-1: the next frame the limb receives).

    Since schema 1.1, the further reflex arcs (``nodes/reflex/arcs.py``; all off by default, so a
    1.0 sender's parameters behave as before). ``enabled`` and the fields above are the
    stretch arc's. Delays (``*_delay``, s, 0 … ``MAX_DELAY``): the arc acts on the sensor
    frame from t − delay. Golgi tendon reflex (``golgi``): while a muscle's tension exceeds
    ``golgi_threshold`` (N) its reference is lengthened by ``golgi_gain`` m per N over the
    threshold, at most ``golgi_relax`` m (``golgi_gain`` = 0: by ``golgi_relax`` at once),
    returning to 0 linearly over ``golgi_recovery`` s; with ``golgi_inhibits_stretch`` the
    muscle's stretch reflex is released and blocked while it lasts. Reciprocal innervation
    (``reciprocal``): a stretch reflex of muscle i lengthens its antagonists by
    ``recip_relax`` m at once, returning to 0 linearly over ``recip_time`` s.
    """

    TYPE: ClassVar[str] = "ReflexParams"
    limb: str = wire("name")
    c_prime: float = param(15.0, "N", "tension-jump threshold C' in N per sample (default 15)",
                           arc="stretch", search=(8.0, 30.0, False))
    dl_stretch: float = param(0.010, "m", "reflex contraction in m (default 0.010 = the paper's 10 mm)",
                              arc="stretch", search=(0.002, 0.030, False))
    dt_loose: float = param(0.5, "s", "loosening time in s (default 0.5)", arc="stretch",
                            search=(0.1, 5.0, True))
    enabled: bool = wire("bool", True)
    retrigger: bool = wire("bool", False)
    trigger: str = wire("name", "tension")
    c_velocity: float = param(0.002, "m", "velocity trigger threshold in m per sample (default 0.002)")
    inhibition: tuple[tuple[int, ...], ...] = wire("int[][]", ())
    apply_seq: int = wire("int", -1)
    # -- schema 1.1: the further arcs (nodes/reflex/arcs.py) --------------------------------------
    stretch_delay: float = param(0.0, "s", "stretch arc transmission delay in s (0 … 0.1; default 0)",
                                 arc="delays", lo=0.0, hi=MAX_DELAY, search=(0.0, 0.05, False))
    golgi: bool = wire("bool", False)
    golgi_threshold: float = param(150.0, "N", "Golgi: tension threshold in N (default 150)", arc="golgi",
                                   lo=0.0, lo_open=True, hi=10_000.0, search=(80.0, 300.0, False))
    golgi_gain: float = param(1e-4, "m per N (is it in mm?)", "Golgi: relaxation in m per N over the "
                              "threshold (default 1e-4; 0: fixed --golgi-relax)", arc="golgi", lo=0.0,
                              hi=1e-3, search=(0.0, 5e-4, False))
    golgi_relax: float = param(0.010, "m (is it in mm?)", "Golgi: largest (or fixed) relaxation in m "
                               "(default 0.010)", arc="golgi", lo=0.0, hi=0.1)
    golgi_recovery: float = param(0.5, "s", "Golgi: recovery time in s (default 0.5)", arc="golgi",
                                  lo=0.0, lo_open=True, hi=60.0, search=(0.05, 1.0, True))
    golgi_delay: float = param(0.0, "s", "Golgi: transmission delay in s (0 … 0.1; default 0)",
                               arc="delays", lo=0.0, hi=MAX_DELAY, search=(0.0, 0.05, False))
    golgi_inhibits_stretch: bool = wire("bool", True)
    reciprocal: bool = wire("bool", False)
    recip_relax: float = param(0.005, "m (is it in mm?)", "reciprocal: antagonist relaxation in m "
                               "(default 0.005)", arc="reciprocal", lo=0.0, hi=0.1,
                               search=(0.0, 0.010, False))
    recip_time: float = param(0.5, "s", "reciprocal: return time in s (default 0.5)", arc="reciprocal",
                              lo=0.0, lo_open=True, hi=60.0, search=(0.1, 1.0, True))
    recip_delay: float = param(0.0, "s", "reciprocal: extra delay after the stretch trigger in s "
                               "(default 0)", arc="delays", lo=0.0, hi=MAX_DELAY, search=(0.0, 0.05, False))

    def __post_init__(self) -> None:
        for name in ("c_prime", "dl_stretch", "dt_loose", "c_velocity", *ARC_FLOAT_RANGES):
            _finite(getattr(self, name), name)
        for name, (lo, lo_open, hi, unit) in ARC_FLOAT_RANGES.items():
            value = getattr(self, name)
            if value < lo or (lo_open and value == lo) or value > hi:
                low = f"> {lo:g}" if lo_open else f">= {lo:g}"
                raise SchemaError(f"{name} must be {low} and <= {hi:g} {unit}, got {value}")
        if self.c_prime <= 0:
            raise SchemaError(f"c_prime must be > 0 N, got {self.c_prime}")
        if self.dl_stretch < 0:
            raise SchemaError(f"dl_stretch must be >= 0 m, got {self.dl_stretch}")
        if self.dl_stretch > 0.1:
            raise SchemaError(f"dl_stretch must be <= 0.1 m (is it in mm?), got {self.dl_stretch}")
        if self.dt_loose <= 0:
            raise SchemaError(f"dt_loose must be > 0 s, got {self.dt_loose}")
        if self.c_velocity <= 0:
            raise SchemaError(f"c_velocity must be > 0 m, got {self.c_velocity}")
        if self.trigger not in TRIGGERS:
            raise SchemaError(f"trigger must be one of {TRIGGERS}, not {self.trigger!r}")
        self._seq_or_none("apply_seq")
        object.__setattr__(self, "inhibition", tuple(tuple(int(i) for i in row) for row in self.inhibition))
        n = len(self.inhibition)
        for row in self.inhibition:
            if any(i < 0 or i >= n for i in row):
                raise SchemaError(f"inhibition indices must be in 0..{n - 1}, got {row}")


def _meta(key: str) -> dict[str, Any]:
    return {f.name: f.metadata[key] for f in fields(ReflexParams) if key in f.metadata}


#: float fields with a ``musclenet limb`` flag (``--`` + the name with ``-``): name -> help
FLAG_FIELDS: dict[str, str] = _meta("help")
#: generically checked ranges: name -> (lowest, lowest excluded?, highest, unit)
ARC_FLOAT_RANGES: dict[str, tuple[float, bool, float, str]] = {
    name: (m["lo"], m["lo_open"], m["hi"], m["unit"])
    for f in fields(ReflexParams) if (m := f.metadata).get("hi") is not None for name in [f.name]}


def flag_of(name: str) -> str:
    """The ``musclenet limb`` flag of a ReflexParams float field: ``c_prime`` -> ``--c-prime``."""
    return "--" + name.replace("_", "-")


def tunable(arc: str) -> dict[str, tuple[float, float, bool]]:
    """``musclenet tune``'s default search ranges (low, high, log) of one arc's fields
    (``stretch``, ``golgi``, ``reciprocal``, ``delays``)."""
    return {f.name: f.metadata["search"] for f in fields(ReflexParams)
            if f.metadata.get("arc") == arc and f.metadata.get("search") is not None}
