"""``musclenet conformance``: check a running plant from the outside, over Zenoh.

Whatever implements the plant (``musclenet plant`` with any driver, or a program in another
language speaking docs/protocol.md) is treated as a black box: this node only queries,
subscribes and publishes what the protocol defines. The checks and what each verifies are
``conformance_checks.NETWORK_CHECKS``; the verdicts themselves are pure functions in
``plant/conformance/checks.py``.

Active checks move one muscle of one limb (``--limb``) by a few millimetres (``--step``)
within its limits and put it back; on a real robot, keep that limb free to move. Run the
plant alone: a limb process commanding the same limb would fight the probe.

In lockstep the probe registers as a controller (liveliness token
``{root}/{robot}/alive/conformance/conformance`` plus an ``info`` queryable answering
``command:<limb>`` every tick) and undeclares both for the watchdog check.

``check_plant_process`` starts ``musclenet plant --driver ...`` on loopback, runs the checks
against it and stops it: the pytest form for a Python driver.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import zenoh

from musclenet.plant.conformance import checks as cc
from musclenet.plant.conformance.checks import CheckResult, failed, passed, skipped
from musclenet.protocol import keys
from musclenet.protocol.codec import decode_as, encode
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import LimbInfo, MuscleCommand, NodeEvent, NodeInfo, PlantInfo, SensorFrame
from musclenet.protocol.runtime.children import free_port, node_argv, stop_child
from musclenet.protocol.runtime.node import MSGPACK, NodeRuntime
from musclenet.protocol.session import NetworkOptions, add_network_arguments, network_options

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


class Probe:
    """The network side of the checks: one session, run once with ``run()``."""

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

    def check_plant_info(self) -> list[CheckResult]:
        key = self.rt.key(keys.PLANT, keys.INFO)
        deadline = time.monotonic() + self.cfg.wait_s
        payloads: list[bytes] = []
        while not payloads and time.monotonic() < deadline and not self.rt.stop:
            payloads = self.rt.query(key, timeout=1.0)
            if not payloads:
                time.sleep(0.1)
        if not payloads:
            return [failed("plant_info", f"no reply on {key} within {self.cfg.wait_s:g} s, "
                                         + self._other_plants())]
        try:
            info = decode_as(payloads[0], PlantInfo)
        except ProtocolError as exc:
            return [failed("plant_info", f"reply on {key} is not a valid PlantInfo: {exc}")]
        issues = cc.plant_info_issues(info, robot=self.rt.opts.robot)
        if len(payloads) > 1:
            issues.append(f"{len(payloads)} replies (more than one plant on this robot?)")
        if issues:
            return [cc.from_issues("plant_info", issues, "")]
        names = [lb.name for lb in info.limbs]
        if self.cfg.limb is not None and self.cfg.limb not in names:
            raise ProbeArgumentError(f"--limb {self.cfg.limb!r} is not a limb of this plant; it has {names}")
        self._check_timing_arguments(info)
        self.info = info
        self.limb = info.limb(self.cfg.limb) if self.cfg.limb else info.limbs[0]
        limbs = ", ".join(f"{lb.name} ({lb.n_muscles}m/{lb.n_joints}j)" for lb in info.limbs)
        return [passed("plant_info", f"{info.robot} [{info.driver or '?'}] {info.clock} "
                                     f"{info.control_hz:g} Hz: {limbs}")]

    def _check_timing_arguments(self, info: PlantInfo) -> None:
        """Take the plant's watchdog from its PlantInfo; refuse probe settings that contradict it."""
        told, asked = info.watchdog_s, self.cfg.watchdog_s
        if asked is not None and told > 0 and abs(asked - told) > 1e-9:
            raise ProbeArgumentError(f"--watchdog {asked:g} s, but the plant says its watchdog is {told:g} s "
                                     "(PlantInfo.watchdog_s): drop --watchdog or pass the plant's")
        self.watchdog_s = asked if asked is not None else (told or DEFAULT_WATCHDOG_S)
        if info.clock == "lockstep" and 0 < info.deadline_s <= self.cfg.pause_s \
                and "lockstep" not in self.cfg.skip:
            raise ProbeArgumentError(f"--pause {self.cfg.pause_s:g} s is not below the plant's lockstep "
                                     f"deadline {info.deadline_s:g} s (PlantInfo.deadline_s): the plant "
                                     "would stop waiting; use a shorter --pause")

    def _other_plants(self) -> str:
        """Where plants do answer (any robot under this root), as advice for a probe that found none."""
        root, robot = self.rt.opts.root, self.rt.opts.robot
        assert self.rt.session is not None
        found: list[str] = []
        with contextlib.suppress(zenoh.ZError):
            for reply in self.rt.session.get(f"{root}/*/{keys.PLANT}/{keys.INFO}", timeout=1.0):
                if reply.ok is None:
                    continue
                segment = str(reply.ok.key_expr).split("/")[1]
                if "*" in segment:  # replied on the query's own key: trust what the info says
                    with contextlib.suppress(ProtocolError):
                        segment = decode_as(reply.ok.payload.to_bytes(), PlantInfo).robot
                if keys.is_name(segment) and segment not in found:
                    found.append(segment)
        if found:
            where = ", ".join(repr(r) for r in found)
            return (f"but a plant answers under robot {where} ({root}/{found[0]}/{keys.PLANT}/{keys.INFO}): "
                    f"use --robot {found[0]} (or start the plant with --robot {robot})")
        return (f"no plant answers under {root}/*/{keys.PLANT}/{keys.INFO} either: is it running, "
                "reachable at --connect, and under the same --root?")

    def check_liveliness(self) -> list[CheckResult]:
        assert self.rt.session is not None
        token = keys.liveliness_key(self.rt.opts.root, self.rt.opts.robot, keys.PLANT, keys.PLANT)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            replies = [r.ok for r in self.rt.session.liveliness().get(token, timeout=1.0) if r.ok is not None]
            if any(str(s.key_expr) == token for s in replies):
                return [passed("liveliness", token)]
            time.sleep(0.1)
        return [failed("liveliness", f"no liveliness token {token}")]

    def check_frames(self) -> list[CheckResult]:
        assert self.info is not None and self.limb is not None
        info = self.info
        lockstep = info.clock == "lockstep"
        if lockstep:  # a lockstep plant steps once per answer: register and answer as a controller
            self._start_commanding()
        else:
            self._frames(0.0)  # start the window fresh: frames queued while querying may be a backlog
        window: list[Frame] = []
        end = time.monotonic() + self.cfg.window_s
        while (remaining := end - time.monotonic()) > 0:
            got = self._frames(min(remaining, 0.05))
            window += got
            mine = self._mine(got)
            if lockstep and mine and mine[-1].msg.seq > self.answered_seq:
                self._answer(mine[-1].msg)
        by_limb: dict[str, list[Frame]] = {lb.name: [] for lb in info.limbs}
        shape: list[str] = list(self.bad_frames)
        for f in window:
            if f.msg.limb not in by_limb:
                shape.append(f"frame for unknown limb {f.msg.limb!r} on {f.key}")
                continue
            by_limb[f.msg.limb].append(f)
            if len(shape) < 10:
                shape += cc.frame_issues(f.key, f.msg, info.limb(f.msg.limb))
        shape += [f"no frames from {name} in {self.cfg.window_s:g} s"
                  for name, fs in by_limb.items() if not fs]
        counts = ", ".join(f"{name}: {len(fs)}" for name, fs in by_limb.items())
        out = [cc.from_issues("frame_shape", shape, f"frames {counts}")]
        seq: list[str] = []
        for name, fs in by_limb.items():
            seq += [f"{name}: {x}" for x in cc.seq_time_issues([f.msg for f in fs], info.control_hz)]
        out.append(cc.from_issues("seq_time", seq, "consecutive seq, t = seq / control_hz"))
        out.append(cc.states_plausibility("plausible_values", (
            (info.limb(name), f.msg) for name, fs in by_limb.items() for f in fs
            if f.msg.tension.shape == (info.limb(name).n_muscles,)
            and f.msg.joint_angle.shape == (info.limb(name).n_joints,))))
        if info.clock == "lockstep":
            out.append(skipped("frame_rate", "lockstep: paced by controllers, not the wall clock"))
        else:
            out.append(cc.rate_verdict([f.recv for f in by_limb[self.limb.name]], info.control_hz,
                                       self.cfg.rate_tolerance))
        return out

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

    def check_lockstep(self) -> list[CheckResult]:
        assert self.info is not None
        if self.info.clock != "lockstep":
            return [skipped("lockstep", f"the plant runs {self.info.clock}")]
        self._start_commanding()
        if self.registered_after is None:
            return [failed("lockstep", "no node_up event for this probe within 3 s of registering")]
        frame = self.pump(2.0, answer=False, until=bool)
        if not frame:
            return [failed("lockstep", "no frame after registering as a controller")]
        k = frame[-1].msg.seq
        during = self.pump(self.cfg.pause_s, answer=False)
        if during:
            return [failed("lockstep", f"the plant did not wait: {len(during)} frame(s) after seq {k} while "
                                       f"the answer was withheld {self.cfg.pause_s:g} s")]
        expect, n = k, 30
        for _ in range(n):
            self._answer(frame[-1].msg)
            frame = self.pump(2.0, answer=False, until=bool)
            if not frame:
                return [failed("lockstep", f"no frame after answering seq {expect}")]
            if [f.msg.seq for f in frame] != [expect + 1]:
                seqs = [f.msg.seq for f in frame]
                return [failed("lockstep", f"answering seq {expect} gave frames {seqs}, "
                                           f"expected exactly [{expect + 1}]")]
            expect += 1
            extra = self._mine(self._frames(0.0))
            if extra:
                return [failed("lockstep", f"extra frame(s) {[f.msg.seq for f in extra]} before answering "
                                           f"seq {expect}")]
        self._answer(frame[-1].msg)
        return [passed("lockstep", f"waited {self.cfg.pause_s:g} s for the withheld answer; {n} answers gave "
                                   f"{n} steps (seq {k + 1}..{expect})")]

    # -- commands ----------------------------------------------------------------------------
    def check_command(self) -> list[CheckResult]:
        assert self.info is not None and self.limb is not None
        self._start_commanding()
        assert self.target is not None
        lb, hz = self.limb, self.info.control_hz
        base = self.target.copy()
        i = cc.pick_muscle(lb, base, self.cfg.step_m)
        quiet = self.pump(5.0, until=lambda fs: len(fs) >= 10)
        target = base.copy()
        target[i] -= self.cfg.step_m
        self.target = target
        ticks_needed = int(np.ceil(self.cfg.step_m / lb.max_length_rate * hz)) + 3
        reached = self.pump(5.0, until=lambda fs: len(fs) > ticks_needed and bool(
            np.allclose(fs[-1].msg.ref_length, target, atol=1e-9)))
        settle_ticks = int(self.cfg.settle_s * hz)
        settled = self.pump(self.cfg.settle_s + 5.0, until=lambda fs: len(fs) >= settle_ticks)
        applied = self._applied_verdict(reached, base, target, i)
        response = cc.response_verdict("command_response", [f.msg for f in quiet],
                                       [f.msg for f in settled[-10:]], i, self.cfg.step_m)
        self.target = base  # put the muscle back
        self.pump(5.0, until=lambda fs: len(fs) > ticks_needed and bool(
            np.allclose(fs[-1].msg.ref_length, base, atol=1e-9)))
        return [applied, response]

    def _applied_verdict(self, frames: list[Frame], base: np.ndarray, target: np.ndarray,
                         i: int) -> CheckResult:
        assert self.limb is not None and self.info is not None
        if not frames:
            return failed("command_applied", "no frames while commanding")
        refs = np.array([f.msg.ref_length for f in frames])
        others = np.delete(refs, i, axis=1) - np.delete(base, i)
        max_step = self.limb.max_length_rate / self.info.control_hz
        steps = np.abs(np.diff(refs[:, i]))
        issues = []
        if not np.allclose(refs[-1], target, atol=1e-9):
            issues.append(f"ref_length[{i}] = {refs[-1, i]:.5f} m after {len(frames)} ticks, "
                          f"commanded {target[i]:.5f} m")
        if np.abs(others).max(initial=0.0) > 1e-9:
            issues.append(f"other muscles' ref_length moved by up to {np.abs(others).max():.3g} m")
        if steps.size and steps.max() > max_step * (1 + 1e-6) + 1e-12:
            issues.append(f"ref_length[{i}] moved {steps.max() * 1e3:.3f} mm in one tick, slew limit "
                          f"{max_step * 1e3:.3f} mm")
        ticks = int(np.argmax(np.isclose(refs[:, i], target[i], atol=1e-9)))
        return cc.from_issues("command_applied", issues,
                              f"muscle index {i} ({self.limb.muscle_names[i]}): "
                              f"-{self.cfg.step_m * 1e3:g} mm reached in {ticks} ticks, "
                              f"slew <= {max_step * 1e3:.3f} mm/tick")

    def check_invalid(self) -> list[CheckResult]:
        assert self.info is not None and self.limb is not None
        self._start_commanding()
        assert self.target is not None
        lb, base = self.limb, self.target.copy()
        hi = np.asarray(lb.length_max)
        wrong_shape = np.append(base, base[:1])
        out_of_range = base.copy()
        out_of_range[0] = hi[0] + max(0.01, 0.1 * (hi[0] - lb.length_min[0]))
        cases = (("wrong shape", wrong_shape), ("out of range", out_of_range))
        issues: list[str] = []
        frames: list[Frame] = []
        notes = []
        ready_at = time.monotonic()
        for what, ref in cases:
            frames += self.pump(max(0.0, ready_at - time.monotonic()))  # the plant rate-limits bad_input
            frames += self.pump(1.0, until=bool)
            if self.last is None:
                issues.append("no frames")
                break
            t0 = time.monotonic()
            self._send_invalid(ref)
            got, event = self._wait_event(t0, "bad_input", 1.5, answer=True)
            frames += got
            if event is None:
                issues.append(f"{what}: no bad_input event within 1.5 s")
            else:
                notes.append(f"{what} -> bad_input in {(event[0] - t0) * 1e3:.0f} ms")
                ready_at = event[0] + 1.1
        frames += self.pump(0.1)
        refs = np.array([f.msg.ref_length for f in frames if f.msg.ref_length.shape == base.shape])
        if len(refs) != len(frames):
            issues.append("a frame's ref_length changed shape")
        if refs.size and np.abs(refs - base).max() > 1e-9:
            issues.append(f"ref_length moved by up to {np.abs(refs - base).max():.3g} m (an invalid command "
                          "was applied?)")
        return [cc.from_issues("invalid_commands", issues,
                               "; ".join(notes) + f"; ref_length unchanged over {len(frames)} frames")]

    def check_watchdog(self) -> list[CheckResult]:
        assert self.info is not None and self.limb is not None
        self._start_commanding()
        assert self.target is not None
        name, base, lockstep = self.limb.name, self.target.copy(), self.info.clock == "lockstep"
        t_start = time.monotonic()
        self.pump(0.3)
        early = self._events_since(t_start, "watchdog_hold", name)
        t0 = self.last_answer
        t_answered = self.answered_seq / self.info.control_hz
        if lockstep:
            self._unregister()  # the plant stops waiting for us and runs on without commands
        limit = self.watchdog_s + self.cfg.margin_s
        frames, hold = self._wait_event(t0, "watchdog_hold", limit + 1.0, answer=False, limb=name)
        issues = [f"watchdog_hold while commanding (t = {early[0][1].t:.3f} s)"] if early else []
        if hold is None:
            return [failed("watchdog", f"no watchdog_hold for {name} within {limit + 1.0:g} s of the last "
                                       "command" + (f"; {issues[0]}" if issues else ""))]
        latency = hold[0] - t0
        sim_delay = hold[1].t - t_answered
        lo = 0.5 * self.watchdog_s
        # a lockstep plant may run its watchdog on sim time (it free-runs once we unregister)
        delays = (latency, sim_delay) if lockstep else (latency,)
        if not any(lo <= d <= limit for d in delays):
            issues.append(f"watchdog_hold {latency * 1e3:.0f} ms (wall)"
                          + (f", {sim_delay * 1e3:.0f} ms (sim)" if lockstep else "")
                          + f" after the last command; expected {lo * 1e3:.0f}..{limit * 1e3:.0f} ms")
        frames += self.pump(0.2, answer=False)
        refs = np.array([f.msg.ref_length for f in frames])
        if refs.size and np.abs(refs - base).max() > 1e-9:
            issues.append(f"ref_length moved by {np.abs(refs - base).max():.3g} m during the hold")
        sim = f" / {sim_delay * 1e3:.0f} ms sim" if lockstep else ""
        note = (f"hold {latency * 1e3:.0f} ms wall{sim} after the last command (limit {limit * 1e3:.0f} ms), "
                f"ref_length constant over {len(frames)} frames")
        if lockstep:
            note += "; resume not checked (lockstep, unregistered)"
        else:
            t1 = time.monotonic()
            _, resume = self._wait_event(t1, "watchdog_resume", 1.0, answer=True, limb=name)
            if resume is None:
                issues.append("no watchdog_resume within 1 s of commanding again")
            else:
                note += f"; resumed in {(resume[0] - t1) * 1e3:.0f} ms"
        return [cc.from_issues("watchdog", issues, note)]


def run_checks(opts: NetworkOptions, cfg: ProbeConfig | None = None) -> list[CheckResult]:
    """Run every network check against the plant reachable through ``opts``.

    Raises ``ProbeArgumentError`` when ``cfg`` asks for something the plant lacks (``limb``).
    """
    with NodeRuntime(opts, NODE_KIND, NODE_NAME) as rt:
        return Probe(rt, cfg or ProbeConfig()).run()


# ---- pytest form: a plant process with a given driver ---------------------------------------
@dataclass(frozen=True)
class PlantRun:
    """How ``check_plant_process`` starts the plant."""

    driver: str  # built-in name or package.module:Class
    options: Mapping[str, str] = field(default_factory=dict)  # --set key=value
    clock: str = "realtime"
    extra_args: Sequence[str] = ()
    env: Mapping[str, str] = field(default_factory=dict)  # e.g. PYTHONPATH for an uninstalled driver
    cwd: Path | None = None
    robot: str = keys.DEFAULT_ROBOT


def check_plant_process(run: PlantRun, cfg: ProbeConfig | None = None,
                        stop_timeout: float = 10.0) -> list[CheckResult]:
    """Start ``musclenet plant`` with ``run.driver`` on a free loopback port, run the network checks
    against it, stop it with SIGINT (SIGKILL after ``stop_timeout``).

    The last result, ``plant_process``, passes if the plant exited 0 on SIGINT; when anything
    failed its detail carries the tail of the plant's output.
    """
    cfg = cfg or ProbeConfig(wait_s=30.0)
    port = free_port()
    argv = node_argv("plant", "--driver", run.driver, "--clock", run.clock, "--watchdog",
                     str(cfg.watchdog_s or DEFAULT_WATCHDOG_S), "--mode", "peer",
                     "--listen", f"tcp/127.0.0.1:{port}", "--robot", run.robot)
    for k, v in run.options.items():
        argv += ["--set", f"{k}={v}"]
    argv += list(run.extra_args)
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **run.env}
    with tempfile.TemporaryFile("w+") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=run.cwd,
                                start_new_session=True)
        try:
            opts = NetworkOptions(connect=(f"tcp/127.0.0.1:{port}",), robot=run.robot)
            results = run_checks(opts, cfg)
        finally:
            code = stop_child(proc, stop_timeout)
        log.seek(0)
        tail = log.read()[-3000:]
    ok = code == 0
    detail = f"exit {code} on SIGINT" if ok else f"exit {code} on SIGINT; output:\n{tail}"
    if ok and any(r.status == "FAIL" for r in results):
        detail += f"; plant output:\n{tail}"
    return [*results, CheckResult("plant_process", "PASS" if ok else "FAIL", detail)]


# ---- the command -----------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = "checks:\n" + "\n".join(f"  {k:<17} {v}" for k, v in cc.NETWORK_CHECKS.items())
    d = ProbeConfig()
    parser.add_argument("--limb", default=None,
                        help="limb for the active checks (default: the plant's first)")
    parser.add_argument("--skip", action="append", default=[], choices=list(cc.NETWORK_CHECKS),
                        metavar="CHECK", help="skip a check (repeatable); see the list below")
    parser.add_argument("--wait", type=float, default=d.wait_s,
                        help=f"seconds to wait for the plant's info (default {d.wait_s:g})")
    parser.add_argument("--window", type=float, default=d.window_s,
                        help=f"seconds of frames for the rate/shape/seq checks (default {d.window_s:g})")
    parser.add_argument("--rate-tolerance", type=float, default=d.rate_tolerance,
                        help="allowed frame-rate error, fraction of control_hz "
                             f"(default {d.rate_tolerance:g})")
    parser.add_argument("--step", type=float, default=d.step_m,
                        help=f"m to shorten one muscle in the command checks (default {d.step_m:g})")
    parser.add_argument("--settle", type=float, default=d.settle_s,
                        help=f"sim seconds for the robot to respond (default {d.settle_s:g})")
    parser.add_argument("--watchdog", type=float, default=None,
                        help="the plant's --watchdog in s (default: what its PlantInfo.watchdog_s says, "
                             f"{DEFAULT_WATCHDOG_S:g} s if it does not tell)")
    parser.add_argument("--margin", type=float, default=d.margin_s,
                        help=f"extra s allowed for watchdog_hold (default {d.margin_s:g})")
    parser.add_argument("--pause", type=float, default=d.pause_s,
                        help=f"lockstep: s to withhold an answer; keep below the plant's --deadline "
                             f"(default {d.pause_s:g})")
    add_network_arguments(parser)


def run(args: argparse.Namespace) -> int:
    cfg = ProbeConfig(limb=args.limb, skip=frozenset(args.skip), wait_s=args.wait, window_s=args.window,
                      rate_tolerance=args.rate_tolerance, step_m=args.step, settle_s=args.settle,
                      watchdog_s=args.watchdog, margin_s=args.margin, pause_s=args.pause)
    if args.limb is not None:
        try:
            keys.validate_name(args.limb, "limb")
        except ProtocolError as exc:
            print(f"musclenet conformance: {exc}", flush=True)
            return 2
    opts = network_options(args)
    print(f"[conformance] checking the plant of {opts.root}/{opts.robot}", flush=True)
    try:
        results = run_checks(opts, cfg)
    except ProbeArgumentError as exc:
        print(f"musclenet conformance: {exc}", flush=True)
        return 2
    print(cc.format_table(results), flush=True)
    return 1 if any(r.status == "FAIL" for r in results) else 0
