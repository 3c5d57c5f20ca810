"""Decoded musclenet messages -> Rerun column buffers, with per-stream counters.

``RecordLogger`` knows nothing of Zenoh: the recorder hands it ``(key, payload)`` pairs
(``ingest``) and liveliness changes, and calls ``flush(rec)`` every N messages or ~100 ms.
Entity paths mirror the Zenoh keys without the root segment::

    {robot}/{limb}/sensors/tension            one entity, one series per muscle
    {robot}/{limb}/sensors/delta_f            Δf between consecutive frames, per muscle
    {robot}/{limb}/params/c_prime             the threshold C′ (horizontal line, one row per Δf row)
    {robot}/{limb}/sensors/length             measured muscle lengths, one series per muscle
    {robot}/{limb}/sensors/ref_length         reference the plant applied (after its gate)
    {robot}/{limb}/base/ref_length            base reference length (BaseReference)
    {robot}/{limb}/command/ref_length         final reference length (MuscleCommand)
    {robot}/{limb}/command/n_active           muscles in reflex
    {robot}/{limb}/sensors/joint_angle        joint angles, one series per joint
    {robot}/{limb}/reflex                     TextLog per ReflexEvent
    {robot}/{limb}/reflex/marker              Δf of each reflex event, as points
    {robot}/{node}/events                     NodeEvent TextLog at its level
    {robot}/{node}/status/{counter}           NodeStatus counters
    {robot}/plant/disturbance                 DisturbanceRequest TextLog
    {robot}/alive/{kind}/{name}               liveliness up/down TextLog
    {robot}/{limb}/figure/...                 the figure panels' series (figure_series.py)
    {robot}/arms/...                          3D view (see arm_view.py), from SensorFrames
                                              and the plant's optional BodyPoses

The paper's figure signals are also sent alone, one entity each, so the blueprint can
show just them: ``.../length/m9`` and ``m10`` (under each of the four length entities; ``n``
is the muscle number from PlantInfo, #9 = biceps, or index + 1 until it is known) and
``.../joint_angle/{E-p joint name}``.

Untrusted input cannot bend the timeline or grow the logger without bound: see
``record_limits.py`` (forged and replayed copies are counted as ``rejected``, floods of new
keys or counters as ``capped``). A ``PlantInfo`` is adopted only from the plant's ``info``
query (the recorder asks it), never from a put, which anyone can make.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import rerun as rr

from musclenet.nodes.record.entity_names import (
    entity_part,
    figure_joints,
    figure_muscles,
    muscle_label,
)
from musclenet.nodes.record.figure_series import FIGURE, FigureRows, c_prime_style
from musclenet.nodes.record.record_limits import RecordLimits, timeline_time
from musclenet.nodes.record.rerun_buffers import FloatArray, ScalarBuffer, TextBuffer
from musclenet.nodes.record.stream_stats import RecorderStats, StreamStats
from musclenet.protocol import codec
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import (
    BaseReference,
    BodyPoses,
    DisturbanceRequest,
    LimbInfo,
    Message,
    MuscleCommand,
    NodeEvent,
    NodeStatus,
    PlantInfo,
    PostureTarget,
    ReflexEvent,
    ReflexParams,
    SensorFrame,
)
from musclenet.protocol.runtime.goodbye import GOODBYE

DEFAULT_C_PRIME = 15.0
_LEVELS = {"debug": "DEBUG", "info": "INFO", "warn": "WARN", "error": "ERROR"}
_PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189),
            (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


@dataclass
class _LimbState:
    """What the logger remembers about one limb between messages."""

    prev_seq: int = -1
    prev_tension: FloatArray | None = None
    base: FloatArray | None = None  # newest BaseReference.ref_length
    c_prime: float = DEFAULT_C_PRIME


@dataclass
class _Spatial:
    """One 3D archetype to ``rec.log`` at a given time (low rate, not batched)."""

    t: float
    tick: int
    path: str
    archetype: Any


#: A hook run on every decoded SensorFrame: (limb, frame) -> 3D logs to emit now.
FrameHook = Callable[[str, SensorFrame], list[tuple[str, Any]]]
#: A hook run on every decoded BodyPoses: poses -> 3D logs to emit now.
PoseHook = Callable[[BodyPoses], list[tuple[str, Any]]]


@dataclass
class RecordLogger:
    """Turns decoded messages into buffered Rerun rows and counts everything per key."""

    root: str
    robot: str
    default_c_prime: float = DEFAULT_C_PRIME
    frame_hook: FrameHook | None = None
    pose_hook: PoseHook | None = None
    on_malformed: Callable[[StreamStats, ProtocolError], None] | None = None
    stats: RecorderStats = field(default_factory=RecorderStats)
    plant_info: PlantInfo | None = None
    scalars: dict[str, ScalarBuffer] = field(default_factory=dict)
    texts: dict[str, TextBuffer] = field(default_factory=dict)
    now_t: float = 0.0
    now_tick: int = 0
    _limbs: dict[str, _LimbState] = field(default_factory=dict)
    _pending: dict[str, int] = field(default_factory=dict)  # key -> messages buffered, not sent
    _styled: set[str] = field(default_factory=set)
    _extract: dict[tuple[str, str, int], dict[int, str]] = field(default_factory=dict)
    _rows: dict[tuple[str, int], FigureRows] = field(default_factory=dict)
    _stopping: set[str] = field(default_factory=set)  # nodes that said goodbye
    _spatial: list[_Spatial] = field(default_factory=list)
    _statics: list[tuple[str, Any]] = field(default_factory=list)
    limits: RecordLimits = field(default_factory=RecordLimits)
    clock: Callable[[], float] = time.monotonic  # for the limits' seq order

    # ------------------------------------------------------------------ inputs
    def ingest(self, key: str, payload: bytes, msg: Message | None = None) -> Message | None:
        """Count, decode and buffer one sample; a malformed payload is counted and dropped.
        ``msg``: the message itself (a composed run's), taken instead of decoding ``payload``."""
        s = self.stats.stream(key)
        s.received += 1
        try:
            msg = codec.decode(payload) if msg is None else msg
        except ProtocolError as exc:
            s.malformed += 1
            s.last_error = f"{type(exc).__name__}: {exc}"
            if self.on_malformed is not None:
                self.on_malformed(s, exc)
            return None
        s.decoded += 1
        s.type = msg.TYPE
        self.handle(key, msg, s)
        return msg

    def handle(self, key: str, msg: Message, s: StreamStats | None = None) -> None:
        """Buffer the rows of one decoded message received on ``key``."""
        s = s or self.stats.stream(key)
        path = self.entity_of(key)
        seg = path.split("/")[1] if path.count("/") >= 1 else ""
        why = self.limits.refuse(key, seg, msg, s, s.logged + self._pending.get(key, 0), self.clock())
        if why is not None:
            if why and self.on_malformed is not None:
                self.on_malformed(s, ProtocolError(why))
            return
        if isinstance(msg, SensorFrame):
            s.track_seq(msg.seq)
            self._sensor_frame(path, seg, msg)
        elif isinstance(msg, MuscleCommand):
            s.track_seq(msg.seq)
            self._tick(msg.t, msg.seq)
            self._muscles(f"{path}/ref_length", seg, msg.t, msg.seq, msg.ref_length)
            self._scalar(f"{path}/n_active").append(msg.t, msg.seq, [float(msg.n_active)])
            rel = self._figure_rows(seg, len(msg.ref_length)).minus(msg.ref_length, self._limb(seg).base)
            if rel is not None:
                self._scalar(f"{path.rsplit('/', 1)[0]}/{FIGURE}/ref_mm").append(msg.t, msg.seq, rel)
        elif isinstance(msg, BaseReference):
            self._tick(msg.t, msg.seq)
            self._muscles(f"{path}/ref_length", seg, msg.t, max(msg.seq, 0), msg.ref_length)
            self._limb(seg).base = msg.ref_length
        elif isinstance(msg, ReflexEvent):
            self._reflex(path, seg, msg)
        elif isinstance(msg, NodeEvent):
            t, tick = (self._time(msg.t), msg.seq) if msg.seq >= 0 else (self.now_t, self.now_tick)
            if msg.kind == GOODBYE:
                self._stopping.add(msg.node)
            where = f" [{msg.limb}]" if msg.limb else ""
            self._text(path).append(t, tick, f"{msg.node}{where} {msg.kind}: {msg.text}",
                                    _LEVELS.get(msg.level, "INFO"))
        elif isinstance(msg, NodeStatus):
            for name, value in msg.counters.items():
                sub = f"{path}/{entity_part(name)}"
                if self.limits.counter_allowed(key, sub, s):
                    self._scalar(sub).append(self._time(msg.t or self.now_t), self.now_tick, [float(value)])
        elif isinstance(msg, DisturbanceRequest):
            t = self._time(msg.t_apply) if msg.t_apply > 0 else self.now_t
            params = ", ".join(f"{k}={v:g}" for k, v in sorted(msg.params.items()))
            self._text(path).append(t, self.now_tick,
                                    f"disturbance {msg.kind} {msg.limb or '-'} id={msg.id or '-'} {params}",
                                    "WARN")
        elif isinstance(msg, ReflexParams):
            self.set_params(msg)
            self._text(path).append(self.now_t, self.now_tick,
                                    f"params {msg.limb}: C′={msg.c_prime:g} N Δl={msg.dl_stretch * 1e3:g} mm "
                                    f"Δt={msg.dt_loose:g} s trigger={msg.trigger} enabled={msg.enabled}")
        elif isinstance(msg, PlantInfo):  # a put: logged, not adopted (see the module docstring)
            self._text(path).append(self.now_t, self.now_tick, f"PlantInfo put for {msg.robot!r} "
                                    "(not adopted: only the plant's info query is)", "WARN")
        elif isinstance(msg, BodyPoses):
            t = self._time(msg.t)
            self._tick(t, msg.seq)
            if self.pose_hook is not None:
                for p, archetype in self.pose_hook(msg):
                    self._spatial.append(_Spatial(t, msg.seq, p, archetype))
        elif isinstance(msg, PostureTarget):
            angles = ", ".join(f"{a:.3f}" for a in msg.joint_angle)
            self._text(path).append(self._time(msg.t_start or self.now_t), self.now_tick,
                                    f"target {msg.limb}: [{angles}] rad over {msg.duration:g} s")
        else:
            self._text(path).append(self.now_t, self.now_tick, f"{msg.TYPE}: {msg!r}"[:500], "DEBUG")
        self._pending[key] = self._pending.get(key, 0) + 1

    def liveliness(self, token_key: str, alive: bool) -> None:
        """Log a node coming up (``alive``) or going away, from a liveliness token change."""
        s = self.stats.stream(token_key)
        s.type = "liveliness"
        s.received += 1
        s.decoded += 1
        parts = token_key.split("/")
        what = "/".join(parts[3:]) or token_key
        if alive and len(parts) == 5:
            self.limits.node_up(parts[3], parts[4])
        clean = what in self._stopping  # it said goodbye: a deliberate stop (goodbye.py)
        self._stopping.discard(what)
        text = "up" if alive else "down (stopped)" if clean else "down (went away without a goodbye)"
        self._text(self.entity_of(token_key)).append(
            self.now_t, self.now_tick, f"{text}: {what}", "INFO" if alive or clean else "WARN")
        self._pending[token_key] = self._pending.get(token_key, 0) + 1

    def note(self, path: str, text: str, level: str = "INFO") -> None:
        """A log line of the recorder's own (not counted as a received message)."""
        self._text(path).append(self.now_t, self.now_tick, text, level)

    def set_plant_info(self, info: PlantInfo) -> None:
        """Adopt the robot's description: muscle/joint names for entities and series."""
        self.plant_info = info
        self.limits.checks.set_plant(info)
        self._extract.clear()
        self._rows.clear()
        self._styled.clear()  # re-log series names with the real muscle names
        lines = [f"# {info.robot}", f"control {info.control_hz:g} Hz, physics {info.physics_hz:g} Hz, "
                 f"clock {info.clock}, driver {info.driver or '-'}", ""]
        for limb in info.limbs:
            lines.append(f"## {limb.name}")
            lines.append("muscles: " + ", ".join(muscle_label(limb, i) for i in range(limb.n_muscles)))
            lines.append("joints: " + ", ".join(limb.joint_names))
            lines.append("")
        self._statics.append((f"{self.robot}/plant/info",
                              rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN)))

    def add_statics(self, items: list[tuple[str, Any]]) -> None:
        """Archetypes to log once, static, at the next flush (the 3D view's geometry)."""
        self._statics.extend(items)

    def set_params(self, params: ReflexParams) -> None:
        """Adopt a limb's reflex parameters (its C′ line)."""
        self._limb(params.limb).c_prime = params.c_prime

    def limb_info(self, name: str) -> LimbInfo | None:
        """The PlantInfo description of limb ``name``, if known."""
        if self.plant_info is None:
            return None
        for limb in self.plant_info.limbs:
            if limb.name == name:
                return limb
        return None

    def _time(self, t: float) -> float:
        """``t`` if the timeline can hold it, else the current sim time."""
        return timeline_time(t, self.now_t)

    def entity_of(self, key: str) -> str:
        """The entity path of a Zenoh key: the key without its root segment."""
        prefix = f"{self.root}/"
        return key[len(prefix):] if key.startswith(prefix) else key

    # ------------------------------------------------------------------ outputs
    def pending_rows(self) -> int:
        """Rows and lines waiting for the next flush."""
        return (sum(len(b) for b in self.scalars.values()) + sum(len(b) for b in self.texts.values())
                + len(self._spatial))

    def flush(self, rec: rr.RecordingStream) -> int:
        """Send everything buffered; count the messages as logged. Return rows sent."""
        for path, archetype in self._statics:
            rec.log(path, archetype, static=True)
        self._statics.clear()
        self._style(rec)
        sent = 0
        for buf in self.scalars.values():
            if len(buf):
                sent += buf.send(rec)
        for tbuf in self.texts.values():
            if len(tbuf):
                sent += tbuf.send(rec)
        for item in self._spatial:
            rec.set_time("sim_time", duration=item.t)
            rec.set_time("tick", sequence=item.tick)
            rec.log(item.path, item.archetype)
            sent += 1
        self._spatial.clear()
        for key, n in self._pending.items():
            self.stats.stream(key).logged += n
        self._pending.clear()
        return sent

    # ------------------------------------------------------------------ internals
    def _limb(self, name: str) -> _LimbState:
        st = self._limbs.get(name)
        if st is None:
            st = self._limbs[name] = _LimbState(c_prime=self.default_c_prime)
        return st

    def _tick(self, t: float, seq: int) -> None:
        if t >= self.now_t:
            self.now_t, self.now_tick = t, seq

    def _scalar(self, path: str, extract: dict[int, str] | None = None) -> ScalarBuffer:
        buf = self.scalars.get(path)
        if buf is None:
            buf = self.scalars[path] = ScalarBuffer(path, dict(extract or {}))
        elif extract is not None and buf.extract != extract:
            buf.extract = dict(extract)
        return buf

    def _figure(self, limb: str, kind: str, n: int) -> dict[int, str]:
        """The (cached) figure columns of ``limb`` for ``kind`` "muscle" or "joint"."""
        k = (limb, kind, n)
        cols = self._extract.get(k)
        if cols is None:
            info = self.limb_info(limb)
            cols = self._extract[k] = (figure_muscles if kind == "muscle" else figure_joints)(info, n)
        return cols

    def _figure_rows(self, limb: str, n: int) -> FigureRows:
        """The (cached) figure columns #9/#10 of ``limb`` with their labels."""
        rows = self._rows.get((limb, n))
        if rows is None:
            info = self.limb_info(limb)
            idx = list(figure_muscles(info, n))
            rows = self._rows[(limb, n)] = FigureRows(idx, [muscle_label(info, i) for i in idx], n)
        return rows

    def _text(self, path: str) -> TextBuffer:
        buf = self.texts.get(path)
        if buf is None:
            buf = self.texts[path] = TextBuffer(path)
        return buf

    def _muscles(self, path: str, limb: str, t: float, tick: int, values: FloatArray) -> None:
        self._scalar(path, self._figure(limb, "muscle", len(values))).append(t, tick, values)

    def _sensor_frame(self, path: str, limb: str, f: SensorFrame) -> None:
        self._tick(f.t, f.seq)
        self._scalar(f"{path}/tension").append(f.t, f.seq, f.tension)
        self._muscles(f"{path}/length", limb, f.t, f.seq, f.length)
        if len(f.ref_length):
            self._muscles(f"{path}/ref_length", limb, f.t, f.seq, f.ref_length)
        joints = self._figure(limb, "joint", len(f.joint_angle))
        self._scalar(f"{path}/joint_angle", joints).append(f.t, f.seq, f.joint_angle)
        st = self._limb(limb)
        root = path.rsplit("/", 1)[0]
        rows = self._figure_rows(limb, len(f.tension))
        self._scalar(f"{root}/{FIGURE}/tension").append(f.t, f.seq, rows.with_max_of_others(f.tension))
        rel = rows.minus(f.length, st.base)
        if rel is not None:
            self._scalar(f"{root}/{FIGURE}/length_mm").append(f.t, f.seq, rel)
        prev = st.prev_tension
        if prev is not None and f.seq == st.prev_seq + 1 and len(prev) == len(f.tension):
            delta = f.tension - prev
            self._scalar(f"{path}/delta_f").append(f.t, f.seq, delta)
            self._scalar(f"{root}/{FIGURE}/delta_f").append(f.t, f.seq, rows.with_max_of_others(delta))
            self._scalar(f"{root}/params/c_prime").append(f.t, f.seq, [st.c_prime])
        st.prev_seq, st.prev_tension = f.seq, f.tension
        if self.frame_hook is not None:
            for p, archetype in self.frame_hook(limb, f):
                self._spatial.append(_Spatial(f.t, f.seq, p, archetype))

    def _reflex(self, path: str, limb: str, e: ReflexEvent) -> None:
        info = self.limb_info(limb)
        c_prime = self._limb(limb).c_prime
        inhibited = f", inhibits {list(e.inhibited)}" if e.inhibited else ""
        self._text(path).append(
            e.t, e.seq,
            f"{e.kind} reflex {muscle_label(info, e.muscle_index)}: Δf={e.delta_f:.4g} "
            f"(C′={c_prime:g}), contraction {e.contraction * 1e3:.1f} mm{inhibited}", "INFO")
        self._scalar(f"{path}/marker").append(e.t, e.seq, [e.delta_f])

    def _style(self, rec: rr.RecordingStream) -> None:
        """Log static series names/colors for entities that appeared since the last flush."""
        for path, buf in self.scalars.items():
            if path in self._styled or not len(buf):
                continue
            self._styled.add(path)
            parts = path.split("/")
            limb = self.limb_info(parts[1]) if len(parts) > 1 else None
            leaf = "/".join(parts[2:])
            width = len(buf.rows[-1])
            suffix = {"sensors/length": " l", "base/ref_length": " l_ref base",
                      "command/ref_length": " l_ref", "sensors/ref_length": " l_ref applied",
                      "sensors/tension": "", "sensors/delta_f": ""}.get(leaf)
            if suffix is not None:  # per-muscle entities
                colors = [_shade(_PALETTE[i % 10], leaf) for i in range(width)]
                rec.log(path, rr.SeriesLines(names=[muscle_label(limb, i) + suffix for i in range(width)],
                                             colors=colors), static=True)
                for i, sub in buf.extract.items():
                    rec.log(f"{path}/{sub}", rr.SeriesLines(names=[muscle_label(limb, i) + suffix],
                                                            colors=[colors[i]] if i < width else None),
                            static=True)
            elif leaf == "sensors/joint_angle":
                names = [limb.joint_names[i] if limb is not None and i < limb.n_joints else f"j{i}"
                         for i in range(width)]
                rec.log(path, rr.SeriesLines(names=names, colors=[_PALETTE[i % 10] for i in range(width)]),
                        static=True)
                for i, sub in buf.extract.items():
                    if i < width:
                        rec.log(f"{path}/{sub}", rr.SeriesLines(names=[names[i]], colors=[_PALETTE[i % 10]]),
                                static=True)
            elif leaf.startswith(f"{FIGURE}/") and len(parts) > 1:
                prev = self._limb(parts[1]).prev_tension
                rows = self._figure_rows(parts[1], 10 if prev is None else len(prev))
                rec.log(path, rows.style(leaf.split("/", 1)[1], width), static=True)
            elif leaf == "params/c_prime":
                rec.log(path, c_prime_style(), static=True)
            elif leaf == "reflex/marker":
                rec.log(path, rr.SeriesPoints(names=["reflex"], colors=[(220, 0, 0)], markers=["cross"],
                                              marker_sizes=[6.0]), static=True)


def _shade(rgb: tuple[int, int, int], leaf: str) -> tuple[int, int, int]:
    """Measured length in the muscle's color, the final reference lighter, the base lighter still."""
    mix = {"command/ref_length": 0.45, "sensors/ref_length": 0.3,
           "base/ref_length": 0.7}.get(leaf, 0.0)
    return tuple(int(c + (255 - c) * mix) for c in rgb)  # type: ignore[return-value]


def message_count(stats: RecorderStats, type_name: str) -> int:
    """How many decoded messages of ``type_name`` were received over all keys (tests, reports)."""
    return sum(s.decoded for s in stats.streams.values() if s.type == type_name)


