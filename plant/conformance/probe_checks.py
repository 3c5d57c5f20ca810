"""The network checks of a running plant, as methods of ``Probe`` (over ``ProbeIO``'s
plumbing). What each verifies: ``checks.NETWORK_CHECKS``.
"""
from __future__ import annotations

import contextlib
import time

import numpy as np
import zenoh

from musclenet.plant.conformance import checks as cc
from musclenet.plant.conformance.checks import CheckResult, failed, passed, skipped
from musclenet.plant.conformance.probe import DEFAULT_WATCHDOG_S, Frame, ProbeArgumentError, ProbeIO
from musclenet.protocol import keys
from musclenet.protocol.codec import decode_as
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import PlantInfo


class Probe(ProbeIO):
    """Every network check; ``run()`` runs them in order."""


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
