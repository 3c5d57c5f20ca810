"""The conformance probe's plumbing: one session that pumps frames, answers them,
registers as a lockstep controller and collects the plant's events. The checks themselves are
``probe_checks.Probe``; the verdicts, pure functions in ``checks.py``.
"""
from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import zenoh

from musclenet.plant.conformance.checks import CheckResult, failed, skipped
from musclenet.protocol import keys
from musclenet.protocol.codec import decode_as, encode
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import LimbInfo, MuscleCommand, NodeEvent, NodeInfo, PlantInfo, SensorFrame
from musclenet.protocol.runtime.node import MSGPACK, NodeRuntime

NODE_KIND = "conformance"
NODE_NAME = "conformance"


#: The watchdog assumed for a plant that does not tell (PlantInfo.watchdog_s = 0): `plant`'s default.
DEFAULT_WATCHDOG_S = 0.1


class ProbeArgumentError(ValueError):
    """The probe was asked for something this plant does not have (e.g. a ``--limb`` it lacks)."""


@dataclass(frozen=True)
class ProbeConfig:
    """What the probe does and how much slack it gives (seconds are wall time)."""

    limb: str | None = None  # limb for the active checks (default: the plant's first)
    skip: frozenset[str] = frozenset()
    wait_s: float = 10.0  # how long to wait for the plant to answer its info query
    window_s: float = 1.0  # passive observation window (rate, shape, seq)
    rate_tolerance: float = 0.05  # fraction of control_hz
    step_m: float = 0.005  # how far to shorten one muscle
    settle_s: float = 0.3  # sim seconds to let the robot respond after the reference arrived
    #: the plant's --watchdog; None: take PlantInfo.watchdog_s (DEFAULT_WATCHDOG_S if the plant
    #: does not tell). check_plant_process passes it to the plant it starts.
    watchdog_s: float | None = None
    margin_s: float = 0.25  # extra time allowed for the watchdog_hold event
    pause_s: float = 0.2  # lockstep: how long to withhold an answer (must be < the plant's deadline)


@dataclass(frozen=True)
class Frame:
    """A received sensor frame and when it arrived (time.monotonic())."""

    key: str
    msg: SensorFrame
    recv: float



class ProbeIO:
    """The network side of the checks: one session, run once with ``run()`` (the checks are
    ``Probe``'s methods)."""

    def __init__(self, rt: NodeRuntime, cfg: ProbeConfig) -> None:
        self.rt = rt
        self.cfg = cfg
        root, robot = rt.opts.root, rt.opts.robot
        self.frames_in = rt.inbox(f"{root}/{robot}/*/{keys.SENSORS}")
        self.events_in = rt.inbox(rt.key(keys.PLANT, keys.EVENTS))
        self.events: list[tuple[float, NodeEvent]] = []
        self.bad_frames: list[str] = []
        self.results: list[CheckResult] = []
        self.info: PlantInfo | None = None
        self.limb: LimbInfo | None = None
        self.target: np.ndarray | None = None
        self.last: Frame | None = None  # newest frame of the active limb
        self.last_answer = 0.0
        self.answered_seq = -1
        self._token: zenoh.LivelinessToken | None = None
        self._queryable: zenoh.Queryable | None = None
        self.registered_after: float | None = None  # lockstep: s from token to the plant's node_up
        self.watchdog_s = cfg.watchdog_s or DEFAULT_WATCHDOG_S  # set from PlantInfo by plant_info

    # -- plumbing ---------------------------------------------------------------------------
    def _take_events(self) -> None:
        for rx in self.events_in.drain():
            with contextlib.suppress(ProtocolError):
                self.events.append((time.monotonic(), decode_as(rx.payload, NodeEvent)))

    def _frames(self, timeout: float) -> list[Frame]:
        """Frames received within ``timeout`` (at least one if any came), decoded, in order."""
        out: list[Frame] = []
        first = self.frames_in.get(timeout=timeout)
        batch = [] if first is None else [first, *self.frames_in.drain()]
        for rx in batch:
            try:
                out.append(Frame(rx.key, decode_as(rx.payload, SensorFrame), rx.recv_ns * 1e-9))
            except ProtocolError as exc:
                self.bad_frames.append(f"undecodable frame on {rx.key}: {exc}")
        now_wall, now_mono = time.time(), time.monotonic()
        out = [replace(f, recv=now_mono - (now_wall - f.recv)) for f in out]  # wall -> monotonic
        self._take_events()
        return out

    def _mine(self, frames: list[Frame]) -> list[Frame]:
        assert self.limb is not None
        mine = [f for f in frames if f.msg.limb == self.limb.name]
        if mine:
            self.last = mine[-1]
        return mine

    def _send(self, payload: bytes) -> None:
        assert self.limb is not None
        self.rt.publisher(self.rt.key(self.limb.name, keys.COMMAND), realtime=True).put(payload)

    def _answer(self, frame: SensorFrame) -> None:
        """Answer ``frame`` with the current target."""
        assert self.target is not None
        cmd = MuscleCommand(limb=frame.limb, seq=frame.seq, t=frame.t, stamp_ns=time.time_ns(),
                            ref_length=self.target, frame_stamp_ns=frame.stamp_ns)
        self._send(encode(cmd))
        self.last_answer = time.monotonic()
        self.answered_seq = frame.seq

    def _send_invalid(self, ref: np.ndarray) -> None:
        """A command for the tick after the newest frame (the one a lockstep plant waits for)."""
        assert self.last is not None and self.info is not None
        seq = self.last.msg.seq + 1
        cmd = MuscleCommand(limb=self.last.msg.limb, seq=seq, t=seq / self.info.control_hz,
                            stamp_ns=time.time_ns(), ref_length=ref)
        self._send(encode(cmd))

    def pump(self, duration: float, answer: bool = True,
             until: Callable[[list[Frame]], bool] | None = None) -> list[Frame]:
        """Receive the active limb's frames for ``duration`` s, answering the newest of each batch.

        Stops early when ``until(frames so far)`` is true. Returns the limb's frames.
        """
        got: list[Frame] = []
        end = time.monotonic() + duration
        while (remaining := end - time.monotonic()) > 0:
            mine = self._mine(self._frames(min(remaining, 0.05)))
            got += mine
            if answer and mine and mine[-1].msg.seq > self.answered_seq:
                self._answer(mine[-1].msg)
            if until is not None and until(got):
                break
        return got

    def _events_since(self, t0: float, kind: str, limb: str | None = None) -> list[tuple[float, NodeEvent]]:
        return [(t, e) for t, e in self.events if t >= t0 and e.kind == kind
                and (limb is None or e.limb == limb)]

    def _wait_event(self, t0: float, kind: str, timeout: float, answer: bool,
                    limb: str | None = None) -> tuple[list[Frame], tuple[float, NodeEvent] | None]:
        frames = self.pump(timeout, answer=answer, until=lambda _: bool(self._events_since(t0, kind, limb)))
        hits = self._events_since(t0, kind, limb)
        return frames, (hits[0] if hits else None)

    # -- the checks -------------------------------------------------------------------------
    def run(self) -> list[CheckResult]:
        steps: list[tuple[tuple[str, ...], Callable[[], list[CheckResult]]]] = [
            (("plant_info",), self.check_plant_info),
            (("liveliness",), self.check_liveliness),
            (("frame_shape", "seq_time", "plausible_values", "frame_rate"), self.check_frames),
            (("lockstep",), self.check_lockstep),
            (("command_applied", "command_response"), self.check_command),
            (("invalid_commands",), self.check_invalid),
            (("watchdog",), self.check_watchdog),
        ]
        try:
            for names, step in steps:
                if all(n in self.cfg.skip for n in names):
                    self.results += [skipped(n, "--skip") for n in names]
                    continue
                if self.info is None and names != ("plant_info",):
                    self.results += [skipped(n, "needs plant_info") for n in names]
                    continue
                try:
                    got = step()
                except ProbeArgumentError:
                    raise  # the probe's own argument, not the plant, is wrong
                except Exception as exc:  # noqa: BLE001 - one broken check must not hide the others
                    got = [failed(n, f"probe error: {type(exc).__name__}: {exc}") for n in names]
                self.results += [skipped(r.name, "--skip") if r.name in self.cfg.skip else r for r in got]
        finally:
            self._unregister()
        return self.results

    # -- lockstep registration ---------------------------------------------------------------
    def _register(self) -> None:
        assert self.rt.session is not None and self.limb is not None
        node = NodeInfo(kind=NODE_KIND, name=NODE_NAME, answers=(f"{keys.COMMAND}:{self.limb.name}",),
                        period_ticks=1, version="conformance", pid=os.getpid())
        self._queryable = self.rt.session.declare_queryable(
            self.rt.key(NODE_NAME, keys.INFO), lambda q: q.reply(q.key_expr, encode(node), encoding=MSGPACK))
        self._token = self.rt.session.liveliness().declare_token(
            keys.liveliness_key(self.rt.opts.root, self.rt.opts.robot, NODE_KIND, NODE_NAME))

    def _unregister(self) -> None:
        for obj in (self._token, self._queryable):
            if obj is not None:
                with contextlib.suppress(zenoh.ZError):
                    obj.undeclare()
        self._token = self._queryable = None

    def _start_commanding(self) -> None:
        """Hold the active limb at the reference it reports (and register first, in lockstep)."""
        if self.target is not None:
            return
        assert self.info is not None and self.limb is not None
        if self.info.clock == "lockstep":
            newest = self._register_and_catch_up()
        else:
            got = self.pump(2.0, answer=False, until=bool)
            newest = got[-1] if got else None
        if newest is None:
            raise RuntimeError(f"no frames from {self.limb.name}")
        self.target = newest.msg.ref_length.copy()
        self._answer(newest.msg)
        self.pump(0.1)

    def _register_and_catch_up(self) -> Frame | None:
        """Lockstep: register, then skip the frames of the plant up to the tick it waits on.

        A lockstep plant without controllers idles before tick 0 (``musclenet plant``) or, if
        it already ran or is another implementation, may run as fast as it can; once it has
        registered us it stops after publishing the tick it waits for. Frames are skipped undecoded until
        none came for 50 ms (or 3 s passed); the newest of our limb is that tick.
        """
        assert self.limb is not None
        t0 = time.monotonic()
        self._register()
        me = f"{NODE_KIND}/{NODE_NAME}"
        newest = None
        quiet_since = time.monotonic()
        registered = False
        while time.monotonic() - t0 < 3.0:
            batch = self.frames_in.drain()
            mine = [rx for rx in batch if rx.key.endswith(f"/{self.limb.name}/{keys.SENSORS}")]
            if mine:
                newest = mine[-1]
            now = time.monotonic()
            if batch:
                quiet_since = now
            self._take_events()
            registered = registered or any(me in e.text for _, e in self._events_since(t0, "node_up"))
            if registered and newest is not None and now - quiet_since > 0.05:
                break
            time.sleep(0.002)
        self.registered_after = time.monotonic() - t0 if registered else None
        if newest is None:
            return None
        frame = Frame(newest.key, decode_as(newest.payload, SensorFrame), time.monotonic())
        self.last = frame
        return frame

