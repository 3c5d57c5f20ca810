"""``ReplayDriver`` (built-in name ``replay``): a recorded run played back as a robot.

It reads the sensor streams of a recording the project wrote and returns, for control tick
k, the frame recorded at tick ``first + k``; the plant's clock (realtime or lockstep) does
the pacing, so limb processes can be run against data from a real robot. Commands do not
move anything: the driver keeps every reference the plant writes and, on ``close``, saves
them next to what was recorded at the same tick (``replay_commands.npz``), so a user can
compare what the reflex would have done with what the robot was told.

Sources:

* ``trace.npz`` of ``musclenet scenario`` (``nodes/scenario/trace.py``): ``{limb}/seq``, ``tension``,
  ``length``, ``joint_angle``, ``applied`` per limb;
* a Rerun ``.rrd`` of ``musclenet record``: entities ``{robot}/{limb}/sensors/{tension,length,
  ref_length,joint_angle}`` on the ``tick`` timeline (one row of all muscles per tick; older
  recordings with one sub-entity per muscle are read too, muscles ordered by number).

Options (``--set key=value``): ``file`` (required), ``loop`` (1: start over at the end; 0,
default: hold the last frame), ``describe`` (whose limb description to serve: ``auto``
(default: the MuJoCo robot's if the shapes are Musashi's, else ``recorded``), ``recorded``
(generic names, limits from the data), or any driver name / ``module:Class``), ``out``
(where to write the commands; default ``replay_commands.npz`` next to ``file``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from musclenet.plant.driver import (
    DescribedDriver,
    DriverError,
    FloatArray,
    LimbDescription,
    LimbState,
    RobotDescription,
)

FIELDS = ("tension", "length", "joint_angle", "applied")
#: .rrd entity leaf -> recording field
RRD_FIELDS = {"tension": "tension", "length": "length", "joint_angle": "joint_angle", "ref_length": "applied"}


@dataclass(frozen=True)
class RecordedLimb:
    """One limb's frames: row i is tick ``seq[i]`` (sorted, unique)."""

    seq: np.ndarray  # int64
    tension: FloatArray  # (rows, n)
    length: FloatArray  # (rows, n)
    joint_angle: FloatArray  # (rows, m)
    applied: FloatArray  # (rows, n) reference the plant applied

    def __post_init__(self) -> None:
        rows = len(self.seq)
        n = self.tension.shape[1] if self.tension.ndim == 2 else -1
        if rows == 0:
            raise DriverError("no frames recorded")
        for name in FIELDS:
            arr = getattr(self, name)
            if arr.ndim != 2 or arr.shape[0] != rows:
                raise DriverError(f"{name} has shape {arr.shape}, expected ({rows}, ...)")
            if name != "joint_angle" and arr.shape[1] != n:
                raise DriverError(f"{name} has {arr.shape[1]} muscles, tension has {n}")

    def row(self, tick: int) -> int:
        """The row of the newest frame recorded at or before ``tick``."""
        return max(0, int(np.searchsorted(self.seq, tick, side="right")) - 1)


@dataclass(frozen=True)
class Recording:
    """Every recorded limb and the rate the run was ticked at."""

    control_hz: float
    limbs: dict[str, RecordedLimb]
    source: str = ""

    @property
    def first(self) -> int:
        return min(int(lb.seq[0]) for lb in self.limbs.values())

    @property
    def last(self) -> int:
        return max(int(lb.seq[-1]) for lb in self.limbs.values())


Arrays = dict[str, np.ndarray]
Rows = tuple[np.ndarray, np.ndarray, np.ndarray]  # (ticks, sim times, values (rows, width))


def _unique_sorted(seq: np.ndarray, arrays: Arrays) -> tuple[np.ndarray, Arrays]:
    seq = np.asarray(seq, dtype=np.int64)
    order = np.argsort(seq, kind="stable")
    seq = seq[order]
    keep = np.concatenate([seq[1:] != seq[:-1], [True]]) if len(seq) else np.zeros(0, bool)  # last wins
    return seq[keep], {k: np.asarray(v, dtype=np.float64)[order][keep] for k, v in arrays.items()}


def _rate(seq: np.ndarray, t: np.ndarray) -> float:
    ds, dt = np.diff(seq), np.diff(t)
    ok = (ds > 0) & (dt > 0)
    if not ok.any():
        raise DriverError("cannot tell the control rate: fewer than two distinct ticks")
    return float(np.median(ds[ok] / dt[ok]))


def load_trace(path: Path) -> Recording:
    """A scenario ``trace.npz``."""
    with np.load(path) as data:
        names = sorted({k.partition("/")[0] for k in data.files if "/" in k})
        limbs, rates = {}, []
        for limb in names:
            need = [f"{limb}/{f}" for f in ("seq", "t", *FIELDS)]
            missing = [k for k in need if k not in data.files]
            if missing:
                raise DriverError(f"{path}: not a musclenet trace (missing {missing})")
            if len(data[f"{limb}/seq"]) == 0:
                continue
            columns = {f: data[f"{limb}/{f}"] for f in (*FIELDS, "t")}
            seq, arrays = _unique_sorted(data[f"{limb}/seq"], columns)
            rates.append(_rate(seq, arrays.pop("t")))
            limbs[limb] = RecordedLimb(seq=seq, **arrays)
    if not limbs:
        raise DriverError(f"{path}: no sensor frames in this trace")
    return Recording(control_hz=float(np.median(rates)), limbs=limbs, source=str(path))


def load_rrd(path: Path) -> Recording:
    """A ``musclenet record`` ``.rrd`` (sensor entities on the ``tick`` timeline)."""
    from rerun.chunk import RrdReader  # rerun is heavy: only for .rrd files

    whole: dict[tuple[str, str], list[Rows]] = {}
    split: dict[tuple[str, str], dict[str, list[Rows]]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        parts = str(chunk.entity_path).strip("/").split("/")
        if len(parts) not in (4, 5) or parts[2] != "sensors" or parts[3] not in RRD_FIELDS:
            continue
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        if "tick" not in cols or "Scalars:scalars" not in cols or "sim_time" not in cols:
            continue
        tick = batch.column("tick").to_numpy(zero_copy_only=False).astype(np.int64)
        t = batch.column("sim_time").cast("int64").to_numpy(zero_copy_only=False) * 1e-9
        values = batch.column("Scalars:scalars").to_pylist()
        key = (parts[1], RRD_FIELDS[parts[3]])
        if len(parts) == 4:
            widths = {len(v) for v in values if v is not None}
            if len(widths) != 1:
                continue
            rows = np.array([v for v in values if v is not None], dtype=np.float64)
            keep = np.array([v is not None for v in values])
            whole.setdefault(key, []).append((tick[keep], t[keep], rows))
        else:
            col = np.array([v[0] if v else np.nan for v in values], dtype=np.float64)[:, None]
            split.setdefault(key, {}).setdefault(parts[4], []).append((tick, t, col))
    for key, subs in split.items():  # recordings with one entity per muscle / joint
        if key in whole:
            continue
        names = list(subs)
        if key[1] != "joint_angle":
            if not all(n[1:].isdigit() and n[0] == "m" for n in names):
                continue
            names.sort(key=lambda n: int(n[1:]))
        parts_ = [_concat(subs[n]) for n in names]
        common = parts_[0][0]
        if any(not np.array_equal(p[0], common) for p in parts_):
            raise DriverError(f"{path}: {key[0]} {key[1]} sub-entities cover different ticks")
        whole[key] = [(common, parts_[0][1], np.hstack([p[2] for p in parts_]))]
    limbs, rates = {}, []
    for limb in sorted({k[0] for k in whole}):
        got = {f: _concat(whole[(limb, f)]) for f in FIELDS if (limb, f) in whole}
        if len(got) != len(FIELDS):
            raise DriverError(f"{path}: limb {limb} lacks {sorted(set(FIELDS) - set(got))} sensor entities")
        ticks = got["tension"][0]
        for f, (tk, _, _) in got.items():
            if not np.array_equal(tk, ticks):
                raise DriverError(f"{path}: {limb} {f} covers other ticks than tension")
        rates.append(_rate(ticks, got["tension"][1]))
        limbs[limb] = RecordedLimb(seq=ticks, **{f: v[2] for f, v in got.items()})
    if not limbs:
        raise DriverError(f"{path}: no sensor frames found (entities {{robot}}/{{limb}}/sensors/...)")
    return Recording(control_hz=float(np.median(rates)), limbs=limbs, source=str(path))


def _concat(parts: list[Rows]) -> Rows:
    tick = np.concatenate([p[0] for p in parts])
    t = np.concatenate([p[1] for p in parts])
    rows = np.vstack([p[2] for p in parts])
    seq, arrays = _unique_sorted(tick, {"t": t, "rows": rows})
    return seq, arrays["t"], arrays["rows"]


def load(path: Path | str) -> Recording:
    """A recording by file type: ``.npz`` (scenario trace) or ``.rrd`` (Rerun); a run folder
    is read through its ``trace.npz``."""
    p = Path(path)
    if p.is_dir():
        p = p / "trace.npz"
    if not p.is_file():
        raise DriverError(f"replay: no recording at {p}")
    if p.suffix == ".npz":
        return load_trace(p)
    if p.suffix == ".rrd":
        return load_rrd(p)
    raise DriverError(f"replay: {p} is neither a trace .npz nor a Rerun .rrd")


def recorded_description(rec: Recording) -> RobotDescription:
    """A description made from the data alone: generic names, limits around what was recorded."""
    limbs = []
    for name, lb in rec.limbs.items():
        n, m = lb.tension.shape[1], lb.joint_angle.shape[1]
        lengths = np.vstack([lb.length, lb.applied])
        rate = np.abs(np.diff(lb.applied, axis=0)).max(initial=0.0) * rec.control_hz
        limbs.append(LimbDescription(
            name=name, muscle_names=tuple(f"m{i + 1}" for i in range(n)),
            muscle_numbers=tuple(range(1, n + 1)),
            joint_names=tuple(f"j{i + 1}" for i in range(m)),
            joint_lower=tuple(float(x) - 0.1 for x in lb.joint_angle.min(axis=0)),
            joint_upper=tuple(float(x) + 0.1 for x in lb.joint_angle.max(axis=0)),
            length_min=tuple(float(x) - 0.05 for x in lengths.min(axis=0)),
            length_max=tuple(float(x) + 0.05 for x in lengths.max(axis=0)),
            max_length_rate=max(0.12, 1.5 * float(rate)),
            max_tension=max(1.0, 2.0 * float(lb.tension.max()))))
    return RobotDescription(robot="replay", limbs=tuple(limbs), control_hz=rec.control_hz,
                            physics_hz=rec.control_hz)


def _description(rec: Recording, how: str) -> RobotDescription:
    if how == "recorded":
        return recorded_description(rec)
    if how == "auto":
        musashi = all(name in ("left_arm", "right_arm") and lb.tension.shape[1] == 10
                      and lb.joint_angle.shape[1] == 5 for name, lb in rec.limbs.items())
        if not musashi:
            return recorded_description(rec)
        how = "mujoco"
    from musclenet.plant.registry import DriverSpecError, make_driver

    try:
        source = make_driver(how, {}).describe()
    except (DriverSpecError, ValueError, DriverError) as exc:
        raise DriverError(f"replay: describe={how!r}: {exc}") from exc
    limbs = []
    for name, lb in rec.limbs.items():
        try:
            limb = source.limb(name)
        except KeyError as exc:
            raise DriverError(f"replay: describe={how!r} has no limb {name!r} (recorded: "
                              f"{sorted(rec.limbs)})") from exc
        if (limb.n_muscles, limb.n_joints) != (lb.tension.shape[1], lb.joint_angle.shape[1]):
            raise DriverError(f"replay: {name} was recorded with {lb.tension.shape[1]} muscles and "
                              f"{lb.joint_angle.shape[1]} joints, describe={how!r} has {limb.n_muscles} "
                              f"and {limb.n_joints}")
        limbs.append(limb)
    return RobotDescription(robot=source.robot, limbs=tuple(limbs),  # it stands in for that robot
                            control_hz=rec.control_hz, physics_hz=rec.control_hz,
                            extra={"described_by": how})


@dataclass
class _Log:
    seq: list[int] = field(default_factory=list)
    ref: list[FloatArray] = field(default_factory=list)


class ReplayDriver(DescribedDriver):
    """Plays ``recording`` back tick by tick; keeps the references written (see module docstring)."""

    def __init__(self, recording: Recording, *, loop: bool = False, describe: str = "auto",
                 out: Path | None = None) -> None:
        self.rec = recording
        self.loop = loop
        self.out = out
        self._desc = _description(recording, describe)
        self._desc = RobotDescription(robot=self._desc.robot, limbs=self._desc.limbs,
                                      control_hz=self._desc.control_hz, physics_hz=self._desc.physics_hz,
                                      extra={**self._desc.extra, "replay_of": recording.source,
                                             "ticks": recording.last - recording.first + 1})
        self._first, self._span = recording.first, recording.last - recording.first + 1
        self._lo = {lb.name: np.asarray(lb.length_min) for lb in self._desc.limbs}
        self._hi = {lb.name: np.asarray(lb.length_max) for lb in self._desc.limbs}
        self._ref = {name: np.clip(lb.applied[0], self._lo[name], self._hi[name])
                     for name, lb in recording.limbs.items()}
        self._logs = {name: _Log() for name in recording.limbs}
        self._active = False
        self.finished = False  # the recording ran out (loop=0): the last frame is held

    @classmethod
    def from_options(cls, options: Mapping[str, str]) -> ReplayDriver:
        """``file=PATH`` (required), ``loop=0|1``, ``describe=auto|recorded|DRIVER``, ``out=PATH``;
        ``control_hz`` must equal the recorded rate; ``seed`` and ``physics_hz`` are ignored."""
        opts = dict(options)
        unknown = set(opts) - {"file", "loop", "describe", "out", "control_hz", "seed", "physics_hz"}
        if unknown:
            raise ValueError(f"ReplayDriver: unknown option(s) {sorted(unknown)}; "
                             "use file=, loop=, describe=, out=")
        if not opts.get("file"):
            raise ValueError("ReplayDriver needs --set file=PATH (a trace.npz, a .rrd or a run folder)")
        if opts.get("loop", "0") not in ("0", "1"):
            raise ValueError(f"ReplayDriver: loop must be 0 or 1, got {opts['loop']!r}")
        rec = load(opts["file"])
        if "control_hz" in opts and not math.isclose(float(opts["control_hz"]), rec.control_hz, rel_tol=1e-6):
            raise ValueError(f"ReplayDriver: {opts['file']} was recorded at {rec.control_hz:g} Hz, "
                             f"not {float(opts['control_hz']):g} Hz (drop --control-hz)")
        out = Path(opts["out"]) if opts.get("out") else None
        return cls(rec, loop=opts.get("loop") == "1", describe=opts.get("describe", "auto"), out=out)

    # -- Driver -----------------------------------------------------------------------------
    def close(self) -> None:
        self._active = False
        if any(log.seq for log in self._logs.values()):
            self.save_commands(self.commands_path)

    def _tick(self, t: float) -> int:
        return int(round(t * self.rec.control_hz))

    def read(self, t: float, dt: float) -> dict[str, LimbState]:
        if not self._active:
            raise DriverError("ReplayDriver is not active")
        k = self._tick(t)
        if self.loop:
            k %= self._span
        elif k >= self._span and not self.finished:
            self.finished = True
            print(f"[replay] {self.rec.source}: recording ended at tick {self._span - 1}; holding its "
                  "last frame", flush=True)
        out = {}
        for name, lb in self.rec.limbs.items():
            i = lb.row(self._first + k)
            out[name] = LimbState(tension=lb.tension[i].copy(), length=lb.length[i].copy(),
                                  joint_angle=lb.joint_angle[i].copy())
        return out

    def write(self, t: float, dt: float, commands: dict[str, FloatArray]) -> dict[str, FloatArray]:
        if not self._active:
            raise DriverError("ReplayDriver is not active")
        checked = {}
        for name, cmd in commands.items():
            if name not in self._ref:
                raise DriverError(f"unknown limb {name!r}; recorded {sorted(self._ref)}")
            arr = np.asarray(cmd, dtype=np.float64)
            if arr.shape != self._ref[name].shape or not np.isfinite(arr).all():
                raise DriverError(f"{name}: need {self._ref[name].size} finite lengths, "
                                  f"got shape {arr.shape}")
            checked[name] = np.clip(arr, self._lo[name], self._hi[name])
        k = self._tick(t)
        for name, arr in checked.items():
            self._ref[name] = arr
            if dt > 0:  # not the plant's initial write(0, 0, {})
                self._logs[name].seq.append(k)
                self._logs[name].ref.append(arr.copy())
        return {name: ref.copy() for name, ref in self._ref.items()}

    # -- what the reflex did ----------------------------------------------------------------
    @property
    def commands_path(self) -> Path:
        if self.out is not None:
            return self.out
        src = Path(self.rec.source)
        return src.with_name("replay_commands.npz")

    def commands(self, limb: str) -> tuple[np.ndarray, FloatArray]:
        """(ticks, references (rows, n)) the plant wrote for ``limb`` so far."""
        log = self._logs[limb]
        n = self._ref[limb].size
        return np.asarray(log.seq, dtype=np.int64), (np.vstack(log.ref) if log.ref else np.zeros((0, n)))

    def save_commands(self, path: Path) -> Path:
        """Write ``{limb}/seq``, ``t``, ``ref_length`` (what the plant wrote at plant tick seq) and
        ``recorded_seq``, ``recorded_applied`` (what the recording applied at the same tick)."""
        arrays: dict[str, np.ndarray] = {}
        for name, lb in self.rec.limbs.items():
            seq, ref = self.commands(name)
            ticks = seq % self._span if self.loop else seq
            rows = np.array([lb.row(self._first + int(k)) for k in ticks], dtype=np.int64)
            arrays[f"{name}/seq"] = seq
            arrays[f"{name}/t"] = seq / self.rec.control_hz
            arrays[f"{name}/ref_length"] = ref
            arrays[f"{name}/recorded_seq"] = lb.seq[rows] if len(rows) else np.zeros(0, np.int64)
            arrays[f"{name}/recorded_applied"] = (lb.applied[rows] if len(rows)
                                                  else np.zeros((0, ref.shape[1])))
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **arrays)
        print(f"[replay] wrote the commands of {len(arrays) // 5} limb(s) to {path}", flush=True)
        return path
