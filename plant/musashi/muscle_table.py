"""Load and validate the muscle table (``muscles.toml``): the muscles of one arm as data.

Both arms share the table. Numbers are 1-based muscle numbers (#1..#10 as in the paper);
helpers convert the ``inhibits``/``antagonists`` number lists to 0-based indices in table order,
which is the muscle order of every per-limb array in the system.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

TABLE_PATH = Path(__file__).with_name("muscles.toml")
DOF_SUFFIXES = ("S_p", "S_r", "S_y", "E_p", "E_y")


class MuscleTableError(ValueError):
    """The muscle table is malformed; the message says which muscle and field."""


@dataclass(frozen=True)
class Muscle:
    """One row of the table; ``joints`` are limb-less DOF suffixes such as ``"E_p"``."""

    number: int
    name: str
    origin: str
    insertion: str
    joints: tuple[str, ...]
    directions: tuple[int, ...]  # +1/-1 per entry of joints: sign of the torque it produces
    inhibits: tuple[int, ...]  # muscle numbers
    antagonists: tuple[int, ...]  # muscle numbers

    def tendon_name(self, limb_prefix: str) -> str:
        """The MJCF tendon name, e.g. ``left_m09_biceps_brachii`` for prefix ``left``."""
        return f"{limb_prefix}_m{self.number:02d}_{self.name}"


@dataclass(frozen=True)
class MuscleTable:
    """All muscles of one arm, in table order."""

    muscles: tuple[Muscle, ...]

    @property
    def numbers(self) -> tuple[int, ...]:
        return tuple(m.number for m in self.muscles)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    def index_of(self, number: int) -> int:
        """0-based position of muscle ``#number`` in table order."""
        for i, m in enumerate(self.muscles):
            if m.number == number:
                return i
        raise KeyError(f"no muscle #{number}; table has {self.numbers}")

    def by_number(self, number: int) -> Muscle:
        return self.muscles[self.index_of(number)]

    def inhibition_indices(self) -> tuple[tuple[int, ...], ...]:
        """Per muscle (table order), the 0-based indices of the muscles it inhibits."""
        return tuple(tuple(self.index_of(n) for n in m.inhibits) for m in self.muscles)

    def antagonist_indices(self) -> tuple[tuple[int, ...], ...]:
        """Per muscle (table order), the 0-based indices of its antagonists."""
        return tuple(tuple(self.index_of(n) for n in m.antagonists) for m in self.muscles)


def _str(row: dict[str, object], key: str, where: str) -> str:
    v = row.get(key)
    if not isinstance(v, str) or not v:
        raise MuscleTableError(f"{where}: '{key}' must be a non-empty string, got {v!r}")
    return v


def _int_list(row: dict[str, object], key: str, where: str) -> tuple[int, ...]:
    v = row.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool)
                                          for x in v):
        raise MuscleTableError(f"{where}: '{key}' must be a list of integers, got {v!r}")
    return tuple(v)


def _parse_row(row: object, k: int) -> Muscle:
    if not isinstance(row, dict):
        raise MuscleTableError(f"muscle entry {k}: expected a table, got {type(row).__name__}")
    number = row.get("number")
    if not isinstance(number, int) or isinstance(number, bool) or number < 1:
        raise MuscleTableError(f"muscle entry {k}: 'number' must be a positive integer")
    where = f"muscle #{number}"
    joints = row.get("joints")
    if not isinstance(joints, list) or not joints or not all(isinstance(j, str) for j in joints):
        raise MuscleTableError(f"{where}: 'joints' must be a non-empty list of DOF names")
    bad = [j for j in joints if j not in DOF_SUFFIXES]
    if bad:
        raise MuscleTableError(f"{where}: unknown joints {bad}; allowed {DOF_SUFFIXES}")
    directions = _int_list(row, "directions", where)
    if len(directions) != len(joints) or any(d not in (-1, 1) for d in directions):
        raise MuscleTableError(f"{where}: 'directions' must be +1/-1, one per joint")
    return Muscle(
        number=number,
        name=_str(row, "name", where),
        origin=_str(row, "origin", where),
        insertion=_str(row, "insertion", where),
        joints=tuple(joints),
        directions=directions,
        inhibits=_int_list(row, "inhibits", where),
        antagonists=_int_list(row, "antagonists", where),
    )


def validate(table: MuscleTable) -> None:
    """Cross-row checks: unique numbers/names, references to existing muscles, no self refs."""
    numbers = table.numbers
    if len(set(numbers)) != len(numbers):
        raise MuscleTableError(f"duplicate muscle numbers in {numbers}")
    if len(set(table.names)) != len(table.names):
        raise MuscleTableError(f"duplicate muscle names in {table.names}")
    for m in table.muscles:
        for key in ("inhibits", "antagonists"):
            refs: tuple[int, ...] = getattr(m, key)
            unknown = [n for n in refs if n not in numbers]
            if unknown:
                raise MuscleTableError(f"muscle #{m.number}: '{key}' names unknown {unknown}")
            if m.number in refs:
                raise MuscleTableError(f"muscle #{m.number}: '{key}' lists itself")
            if len(set(refs)) != len(refs):
                raise MuscleTableError(f"muscle #{m.number}: '{key}' has duplicates")
        for n in m.antagonists:
            if m.number not in table.by_number(n).antagonists:
                raise MuscleTableError(
                    f"antagonists must be symmetric: #{m.number} lists #{n} but not vice versa"
                )


def parse(text: str) -> MuscleTable:
    """Parse and validate TOML text (raises MuscleTableError with the offending field)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MuscleTableError(f"muscle table is not valid TOML: {exc}") from exc
    rows = data.get("muscle")
    if not isinstance(rows, list) or not rows:
        raise MuscleTableError("muscle table needs at least one [[muscle]] entry")
    table = MuscleTable(tuple(_parse_row(r, k) for k, r in enumerate(rows)))
    validate(table)
    return table


def load(path: Path | str = TABLE_PATH) -> MuscleTable:
    """Load the table from ``path`` (default: the packaged ``muscles.toml``)."""
    return parse(Path(path).read_text())
