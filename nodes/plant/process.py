"""``musclenet plant``: a driver served on Zenoh.

Each control tick k (t = k / control_hz) the plant

1. reads every limb from the driver and publishes one ``SensorFrame`` per limb,
2. collects commands: in ``lockstep`` it waits until every registered controller answered
   tick k (or ``--deadline`` passes, which is counted and reported); in ``realtime`` it
   paces to the wall clock and keeps the newest valid command per limb,
3. applies due disturbances, gates the commands (shape, range, motor speed) and writes them.

A limb whose commands stop for longer than ``--watchdog`` is held at its last valid
reference (the driver keeps it) and a ``watchdog_hold`` event is published; a limb whose
process disappears (liveliness) is held at once (``controller_lost``). A limb that misses
``--miss-limit`` lockstep deadlines in a row is no longer waited for (``unresponsive``).
``--on-unresponsive`` says what then happens to the run: ``continue`` (default; event
``run_continues``) or ``stop`` (event ``run_stopping``, exit code 3). A limb that said
goodbye before its token went (``protocol/runtime/goodbye.py``) stopped on purpose: it is held too, at
INFO (``controller_stopped``), and the run goes on whatever the policy.

A command or base is taken only if its ``t`` is tick ``seq``'s time and its seq comes next
for its limb's stream without passing the plant's own tick (``StreamOrder`` with the tick as
horizon: nothing can answer a frame not yet published). Disturbance requests wait in a
``DisturbanceQueue`` (which refuses undeclared limbs, copies and floods).

A lockstep plant starts ticking once the ``--wait-for`` nodes are up or, without
``--wait-for``, once its first controller registered; until then it idles. Lockstep is for
simulation: real hardware does not wait for the network, so run it ``realtime``.

Every ``--poses-hz`` of sim time it also publishes ``BodyPoses`` on ``plant/poses`` if the
driver can give them (``Driver.body_poses``; for the recorder's 3D view). With ``--duration``
it stops ticking after that much sim time and exits, or with ``--then idle`` stays up until
stopped (event ``run_complete``), so every node of the run counts the same ticks.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field

import numpy as np

from musclenet.nodes.plant.controllers import ControllerRegistry
from musclenet.nodes.plant.disturbance_queue import DisturbanceQueue
from musclenet.nodes.plant.gate import CommandGate, CommandRejected
from musclenet.plant.driver import Disturbance, Driver, DriverError, RobotDescription, steps_per_tick
from musclenet.plant.registry import BUILTIN, DriverSpecError, make_driver, parse_sets
from musclenet.protocol import keys
from musclenet.protocol.codec import encode
from musclenet.protocol.messages import (
    BaseReference,
    BodyPoses,
    DisturbanceRequest,
    MuscleCommand,
    PlantInfo,
    SensorFrame,
)
from musclenet.protocol.runtime.inbox import ChannelInbox, Inbox, Received
from musclenet.protocol.runtime.loop_monitor import LoopMonitor
from musclenet.protocol.runtime.node import NodeRuntime
from musclenet.protocol.session import add_network_arguments, network_options
from musclenet.protocol.stream_order import StreamOrder, tick_time_agrees

CLOCKS = ("realtime", "lockstep")
UNRESPONSIVE_POLICIES = ("continue", "stop")
#: exit code of a plant that stopped the run because a controller failed (--on-unresponsive stop)
EXIT_CONTROLLER_FAILED = 3
#: a realtime tick whose period exceeds this many control periods is an overrun (an event)
OVERRUN_PERIODS = 10
#: the loop not ticking for this long is a stall, reported from the loop monitor's thread
STALL_S = 1.0
#: exit code of a plant whose driver raised DriverError while running
EXIT_DRIVER_FAILED = 5  # (4 is the loop monitor's EXIT_STUCK)


@dataclass
class PlantConfig:
    """How the plant runs its driver (everything but the network)."""

    clock: str = "realtime"
    deadline_s: float = 1.0  # lockstep: longest wait for one tick's answers
    miss_limit: int = 3  # lockstep: consecutive misses before a node stops being waited for
    watchdog_s: float = 0.1  # commands older than this put the limb on hold
    duration_s: float = 0.0  # sim seconds to run (0: until stopped)
    wait_for: tuple[str, ...] = ()  # node names that must be up before tick 0
    wait_timeout_s: float = 30.0
    on_unresponsive: str = "continue"  # a limb frozen/lost: keep running (held) or stop the run
    latency_log: str = ""  # write every taken command's timing here (.npz); "" = off, no cost
    poses_hz: float = 30.0  # BodyPoses per simulated second, if the driver knows them (0: off)
    then: str = "exit"  # at --duration: "exit", or "idle" (tick no more, stay up until stopped)


@dataclass
class LimbChannel:
    """The plant's per-limb bookkeeping."""

    name: str
    gate: CommandGate
    sensors_key: str
    target: np.ndarray  # newest valid reference (before slew limiting)
    got_command: bool = False
    held: bool = False
    base_seq: int = -1
    last_seq: int = -1  # seq of the newest command taken
    #: realtime watchdog: wall time of the first frame published after the newest command
    #: (None: none yet), from which the limb's silence counts
    silent_since: float | None = None
    commands: StreamOrder = field(default_factory=StreamOrder)  # order of its commands' seqs
    bases: StreamOrder = field(default_factory=StreamOrder)  # ... and of its bases'


class TickTimes:
    """Wall time (s) of the last ``window`` ticks: the whole period and its phases.

    Phases: publishing the frames (with the previous tick's bookkeeping), collecting the
    answers (lockstep: the round trip through the controllers; realtime: the pacing), and
    gating + the driver's write/read. A fixed ring, so a plant that runs for hours does not
    grow (a list per tick grew by ~60 MB an hour per series at 500 Hz).
    """

    NAMES = ("period", "publish", "collect", "step")

    def __init__(self, window: int = 1 << 18) -> None:
        self._rows = np.zeros((window, len(self.NAMES)))
        self._n = 0

    def add(self, period: float, publish: float, collect: float, step: float) -> None:
        row = self._rows[self._n % len(self._rows)]
        row[0], row[1], row[2], row[3] = period, publish, collect, step
        self._n += 1

    def series(self, name: str) -> np.ndarray:
        """The kept values of one series, oldest first, without the run's first tick (it
        includes the start-up)."""
        w = len(self._rows)
        col = self._rows[:, self.NAMES.index(name)]
        if self._n <= w:
            return col[1:self._n].copy()
        start = self._n % w
        return np.concatenate((col[start:], col[:start]))


@dataclass
class TickStats:
    ticks: int = 0
    times: TickTimes = field(default_factory=TickTimes)
    deadline_misses: int = 0
    stale_commands: int = 0
    rejected_commands: int = 0
    applied_commands: int = 0
    disturbances: int = 0
    tick_overruns: int = 0  # realtime ticks longer than OVERRUN_PERIODS periods


class Plant:
    """The plant loop around one driver. ``run()`` returns the process exit code."""

    def __init__(self, driver: Driver, rt: NodeRuntime, config: PlantConfig) -> None:
        self.driver = driver
        self.rt = rt
        self.cfg = config
        self.desc: RobotDescription = driver.describe()
        self.dt = 1.0 / self.desc.control_hz
        self.stats = TickStats()
        self.limbs: dict[str, LimbChannel] = {}
        self._disturbances = DisturbanceQueue(lb.name for lb in self.desc.limbs)
        self.exit_code = 0
        #: --latency-log: one (limb index, seq, frame_stamp_ns, recv_ns, take_ns, n_active) per
        #: taken command; None when off (the only cost then is one ``is not None`` per command)
        self._latency: list[tuple[int, int, int, int, int, int]] | None = \
            [] if config.latency_log else None
        self._limb_index: dict[str, int] = {}
        self.loop_wall_s = 0.0
        self.loop_cpu_s = 0.0
        self._last_overrun_report = -1e9
        self.monitor: LoopMonitor | None = None
        #: BodyPoses every this many ticks (0: never; also 0 once the driver has none to give)
        self._poses_every = max(1, round(self.desc.control_hz / config.poses_hz)) \
            if config.poses_hz > 0 else 0

    def info(self) -> PlantInfo:
        """``robot`` is the key segment served under (``--robot``); the driver's own name for the
        robot, when different, is in ``driver``."""
        driver = type(self.driver).__name__
        if self.desc.robot != self.rt.opts.robot:
            driver += f" (robot {self.desc.robot})"
        lockstep = self.cfg.clock == "lockstep"
        return PlantInfo(robot=self.rt.opts.robot, limbs=self.desc.limbs, control_hz=self.desc.control_hz,
                         physics_hz=self.desc.physics_hz, clock=self.cfg.clock, driver=driver,
                         watchdog_s=self.cfg.watchdog_s, deadline_s=self.cfg.deadline_s if lockstep else 0.0)

    def _announce_keys(self) -> None:
        """Say where the robot is served, and warn when that is not the driver's name for it."""
        prefix = f"{self.rt.opts.root}/{self.rt.opts.robot}"
        print(f"[plant] serving {type(self.driver).__name__} under {prefix}/ (info: {prefix}/{keys.PLANT}/"
              f"{keys.INFO}; other nodes need --robot {self.rt.opts.robot})", flush=True)
        if self.desc.robot != self.rt.opts.robot:
            print(f"[plant] warning: the driver calls its robot {self.desc.robot!r}, but it is served as "
                  f"{self.rt.opts.robot!r} (--robot): start the other nodes and `musclenet conformance` "
                  f"with --robot {self.rt.opts.robot}, or this plant with --robot {self.desc.robot}",
                  flush=True)

    def _wait_for_first_controller(self) -> bool:
        """Lockstep without ``--wait-for``: idle until a controller registers (tick 0 waits for it).

        Without one a lockstep plant would step as fast as it can, a full core for nothing.
        Returns False if stopped while waiting. Polls the registry every 50 ms.
        """
        print("[plant] lockstep: waiting for a first controller (a node whose info answers "
              "command:<limb> or base:<limb>) before tick 0", flush=True)
        while not self.rt.stop:
            self._poll_registry()
            if self._owed(0):
                return True
            self.rt.stop.wait(0.05)
        return False

    # -- setup ------------------------------------------------------------------------------
    def _setup(self, first: dict[str, np.ndarray]) -> None:
        for limb in self.desc.limbs:
            self._limb_index[limb.name] = len(self._limb_index)
            ref = np.asarray(first[limb.name], dtype=np.float64)
            self.limbs[limb.name] = LimbChannel(
                name=limb.name, gate=CommandGate(limb, self.dt, ref.copy()),
                sensors_key=self.rt.key(limb.name, keys.SENSORS), target=ref.copy())
            # Realtime: a frozen subscriber (a SIGSTOPped limb) must not stall the tick loop on a
            # full socket, and a frame nobody could take in time is worthless anyway (newest
            # wins): DROP. Lockstep keeps BLOCK: no frame may be lost there, and a frozen
            # controller is caught by the tick deadline.
            self.rt.publisher(self.limbs[limb.name].sensors_key, realtime=True,
                              drop=self.cfg.clock == "realtime")
        assert self.rt.session is not None
        robot = f"{self.rt.opts.root}/{self.rt.opts.robot}"
        commands, bases = f"{robot}/*/{keys.COMMAND}", f"{robot}/*/{keys.BASE}"
        if self.cfg.clock == "lockstep":
            # The main loop blocks on the commands' channel itself (one thread wake-up less per
            # command); a base, which comes every few ticks, wakes that wait from its callback.
            self.answers: ChannelInbox | Inbox = self.rt.channel_inbox(
                commands, wake_key=f"{robot}/{keys.PLANT}/{keys.COMMAND}")
            self.bases: Inbox | None = self.rt.inbox(bases, wakes=self.answers)
        else:
            # Realtime waits with exact timeouts (the tick deadline): both in one callback queue.
            self.answers, self.bases = self.rt.inbox(commands, bases), None
        self.requests = self.rt.inbox(self.rt.key(keys.PLANT, keys.DISTURBANCE))
        self.registry = ControllerRegistry(self.rt.session, self.rt.opts.root, self.rt.opts.robot)
        self.registry.start()

    def _wait_for_nodes(self) -> bool:
        if not self.cfg.wait_for:
            return True
        deadline = time.monotonic() + self.cfg.wait_timeout_s
        missing = set(self.cfg.wait_for)
        print(f"[plant] waiting for {sorted(missing)}", flush=True)
        while missing and not self.rt.stop:
            self._poll_registry()
            missing = {n for n in self.cfg.wait_for if n not in self.registry.nodes}
            if time.monotonic() > deadline:
                self.rt.event("wait_timeout", f"nodes not up after {self.cfg.wait_timeout_s:.0f} s: "
                              f"{sorted(missing)}", "error")
                return False
            self.rt.stop.wait(0.01)
        return not self.rt.stop

    def _poll_registry(self, seq: int = -1, t: float = 0.0) -> None:
        for change in self.registry.poll():
            if change.info is None and change.clean:  # a deliberate stop: news, not a fault
                self.rt.event("node_down", f"{change.kind}/{change.name} stopped", seq=seq, t=t)
                if change.name in self.limbs:
                    self._hold(self.limbs[change.name], "controller_stopped", seq, t, level="info")
            elif change.info is None:
                self.rt.event("node_down", f"{change.kind}/{change.name} went away", "warn", seq=seq, t=t)
                if change.name in self.limbs:
                    self.limbs[change.name].commands.reset()  # a new process starts a new chain
                    self._hold(self.limbs[change.name], "controller_lost", seq, t)
                    self._controller_failed(f"{change.kind}/{change.name} went away", seq, t)
            else:
                text = f"{change.kind}/{change.name} up, answers {list(change.info.answers)} " \
                       f"every {change.info.period_ticks} tick(s)"
                self.rt.event("node_up", text + (f" ({change.error})" if change.error else ""),
                              seq=seq, t=t)

    def _controller_failed(self, what: str, seq: int, t: float) -> None:
        """Apply --on-unresponsive: say whether the run goes on, and stop it if it must not."""
        if self.cfg.on_unresponsive == "stop":
            if self.exit_code == 0:
                self.exit_code = EXIT_CONTROLLER_FAILED
                self.rt.event("run_stopping", f"{what}: stopping the run (--on-unresponsive stop)",
                              "error", seq=seq, t=t)
            self.rt.stop.set()
        else:
            self.rt.event("run_continues", f"{what}: the run goes on, its limb held "
                          "(--on-unresponsive continue)", "warn", seq=seq, t=t)

    # -- per tick ---------------------------------------------------------------------------
    def _hold(self, ch: LimbChannel, why: str, seq: int, t: float, level: str = "warn") -> None:
        if not ch.held:
            ch.held = True
            ch.target = ch.gate.applied.copy()
            self.rt.event(why, f"{ch.name} held at its last valid reference", level, seq=seq, t=t,
                          limb=ch.name)

    def _take_command(self, rx: Received, seq: int, t: float, lockstep: bool) -> MuscleCommand | None:
        take_ns = time.time_ns() if self._latency is not None else 0
        try:
            parsed = keys.parse_key(rx.key)
        except ValueError as exc:
            self.rt.bad_input("command", rx.key, exc, seq=seq, t=t)
            return None
        ch = self.limbs.get(parsed.limb)
        if ch is None:
            self.rt.bad_input("command", rx.key, f"no limb {parsed.limb!r}", seq=seq, t=t)
            return None
        cmd = self.rt.decode_or_count(rx, MuscleCommand, "command")
        if cmd is None:
            return None
        try:
            ref = ch.gate.check(cmd)
        except CommandRejected as exc:
            self.stats.rejected_commands += 1
            self.rt.bad_input("command", rx.key, exc, seq=seq, t=t)
            return None
        if not tick_time_agrees(cmd.seq, cmd.t, self.desc.control_hz):
            self.rt.bad_input("command", rx.key, f"t {cmd.t!r} is not tick {cmd.seq}'s time", seq=seq, t=t)
            return None
        if not ch.commands.check(cmd.seq, time.monotonic(), horizon=seq).accepted \
                or (lockstep and cmd.seq != seq) or cmd.seq <= ch.last_seq:
            self.stats.stale_commands += 1
            self.rt.counters["stale_commands"] += 1
            return None
        ch.last_seq = cmd.seq
        ch.target = ref
        ch.silent_since = None
        ch.got_command = True
        if ch.held:
            ch.held = False
            self.rt.event("watchdog_resume", f"{ch.name} commanded again", seq=seq, t=t, limb=ch.name)
            if lockstep:  # answering the current tick again: wait for it again
                for node in self.registry.owners(("command", ch.name)):
                    if not node.responsive:
                        node.responsive, node.misses = True, 0
                        self.rt.event("responsive", f"{node.info.kind}/{node.info.name} answers "
                                      "again; waited for again", seq=seq, t=t, limb=ch.name)
        self.stats.applied_commands += 1
        if self._latency is not None:
            self._latency.append((self._limb_index[ch.name], cmd.seq, cmd.frame_stamp_ns, rx.recv_ns,
                                  take_ns, cmd.n_active))
        return cmd

    def _take_base(self, rx: Received, seq: int, t: float) -> BaseReference | None:
        base = self.rt.decode_or_count(rx, BaseReference, "base")
        if base is None:
            return None
        ch = self.limbs.get(base.limb)
        if ch is None or not rx.key.endswith(f"/{base.limb}/{keys.BASE}"):
            self.rt.bad_input("base", rx.key, f"base for {base.limb!r} on the wrong key", seq=seq, t=t)
            return None
        if not tick_time_agrees(base.seq, base.t, self.desc.control_hz):
            self.rt.bad_input("base", rx.key, f"t {base.t!r} is not tick {base.seq}'s time", seq=seq, t=t)
            return None
        verdict = ch.bases.check(base.seq, time.monotonic(), horizon=seq)
        if not verdict.accepted:
            self.rt.bad_input("base", rx.key, f"{verdict.value} seq {base.seq} (tick {seq})", seq=seq, t=t)
            return None
        ch.base_seq = base.seq
        return base

    def _take_answer(self, rx: Received, seq: int, t: float, lockstep: bool) -> tuple[str, str] | None:
        """Take a command or base; return the (stream, limb) answer it gives for tick ``seq``."""
        if rx.key.endswith(f"/{keys.BASE}"):
            base = self._take_base(rx, seq, t)
            return ("base", base.limb) if base is not None and base.seq == seq else None
        cmd = self._take_command(rx, seq, t, lockstep=lockstep)
        return ("command", cmd.limb) if cmd is not None else None

    def _owed(self, seq: int) -> set[tuple[str, str]]:
        """Answers due for tick ``seq`` that this plant can receive (others are ignored)."""
        return {a for a in self.registry.owed(seq)
                if a[0] in ("command", "base") and a[1] in self.limbs}

    def _collect_lockstep(self, seq: int, t: float) -> None:
        self._poll_registry(seq, t)  # a controller that joined while nobody was owed owes this tick
        due = self._owed(seq)
        deadline = time.monotonic() + self.cfg.deadline_s
        while due and not self.rt.stop:
            self._beat()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._missed(seq, t, due)
                break
            rx = self.answers.get(timeout=min(remaining, 0.05))
            ready = [] if rx is None else [rx]
            ready += self.answers.drain()
            if self.bases is not None:
                ready += self.bases.drain()
            for more in ready:
                due.discard(self._take_answer(more, seq, t, lockstep=True))  # type: ignore[arg-type]
            self._poll_registry(seq, t)
            due &= self._owed(seq)  # nodes that went away owe nothing
        for node in self.registry.nodes.values():
            if node.owes(seq) and not (node.owes(seq) & due):
                node.misses = 0

    def _missed(self, seq: int, t: float, due: set[tuple[str, str]]) -> None:
        self.stats.deadline_misses += 1
        self.rt.counters["deadline_misses"] += 1
        for answer in due:
            for node in self.registry.owners(answer):
                node.misses += 1
                if node.responsive and node.misses >= self.cfg.miss_limit:
                    node.responsive = False
                    self.rt.event("unresponsive", f"{node.info.kind}/{node.info.name} missed "
                                  f"{node.misses} deadlines; no longer waited for", "error", seq=seq, t=t)
                    self._controller_failed(f"{node.info.kind}/{node.info.name} unresponsive", seq, t)
        self.rt.event("deadline_miss", f"tick {seq}: no answer within {self.cfg.deadline_s} s from "
                      f"{sorted(':'.join(a) for a in due)}", "warn", seq=seq, t=t, echo=False)

    def _collect_realtime(self, seq: int, t: float, wall_deadline: float) -> None:
        while not self.rt.stop:
            self._beat()
            remaining = wall_deadline - time.monotonic()
            if remaining <= 0:  # late (a slow driver): take what came, without waiting
                for rx in self.answers.drain():
                    self._take_answer(rx, seq, t, lockstep=False)
                break
            rx = self.answers.get(timeout=remaining)
            if rx is not None:
                self._take_answer(rx, seq, t, lockstep=False)
        self._poll_registry(seq, t)

    def _beat(self) -> None:
        if self.monitor is not None:
            self.monitor.beat()

    def _watchdog(self, seq: int, t: float) -> None:
        # on the plant's clock: sim time in lockstep (a tick whose answers took long in wall
        # time must not change the run); in realtime the wall time since the first frame
        # published after the limb's newest command: a plant that was itself late (load, a
        # stall) gave the limb nothing to answer meanwhile, and that is not the limb's silence
        lockstep = self.cfg.clock == "lockstep"
        now = time.monotonic()
        for ch in self.limbs.values():
            if not ch.got_command or ch.held:
                continue
            if lockstep:
                silent = (seq - ch.last_seq) * self.dt
            else:
                silent = 0.0 if ch.silent_since is None else now - ch.silent_since
            if silent > self.cfg.watchdog_s:
                self._hold(ch, "watchdog_hold", seq, t)
                if not lockstep:  # lockstep decides by its deadlines
                    self._controller_failed(f"{ch.name} sent no command for {silent:.3f} s", seq, t)

    def _apply_disturbances(self, seq: int, t: float) -> None:
        for rx in self.requests.drain():
            req = self.rt.decode_or_count(rx, DisturbanceRequest, "disturbance")
            why = None if req is None else self._disturbances.offer(req)
            if why is not None:
                self.rt.bad_input("disturbance", rx.key, why, seq=seq, t=t)
        for req in self._disturbances.due(t):
            try:
                self.driver.disturb(Disturbance(kind=req.kind, limb=req.limb, params=dict(req.params)))
            except (DriverError, ValueError, KeyError) as exc:
                self.rt.event("disturbance_refused", f"{req.kind} {req.id}: {exc}", "error", seq=seq, t=t,
                              limb=req.limb)
                continue
            self.stats.disturbances += 1
            self.rt.event("disturbance", f"{req.kind} {req.id} on {req.limb or 'robot'} "
                          f"{json.dumps(req.params, sort_keys=True)}", seq=seq, t=t, limb=req.limb,
                          data=dict(req.params))

    def _publish_frames(self, seq: int, t: float, states: dict) -> None:
        for name, ch in self.limbs.items():
            s = states[name]
            # stamped per limb, just before it is encoded and put: latency is measured from here
            frame = SensorFrame(limb=name, seq=seq, t=t, stamp_ns=time.time_ns(), tension=s.tension,
                                length=s.length, joint_angle=s.joint_angle,
                                ref_length=ch.gate.applied, base_seq=ch.base_seq)
            self.rt.publish(ch.sensors_key, frame, realtime=True)
        published = time.monotonic()
        for ch in self.limbs.values():
            if ch.silent_since is None:
                ch.silent_since = published

    def _publish_poses(self, seq: int, t: float) -> None:
        """BodyPoses of the state just published as frames, every ``_poses_every`` ticks.

        For viewers only: DROP (a stalled viewer never holds the tick loop) at normal priority.
        """
        if not self._poses_every or seq % self._poses_every:
            return
        poses = self.driver.body_poses()
        if poses is None:
            self._poses_every = 0
            return
        key = self.rt.key(keys.PLANT, keys.POSES)
        self.rt.publisher(key, drop=True).put(encode(BodyPoses(
            seq=seq, t=t, stamp_ns=time.time_ns(), bodies=poses.names,
            pos=poses.pos.reshape(-1), quat=poses.quat.reshape(-1))))

    # -- main loop --------------------------------------------------------------------------
    def run(self) -> int:
        lockstep = self.cfg.clock == "lockstep"
        self.driver.configure()
        self.driver.activate()
        try:
            first = self.driver.read(0.0, 0.0)
            refs0 = self.driver.write(0.0, 0.0, {})
            self._setup({name: refs0.get(name, np.asarray(self.desc.limb(name).length_max)) for name in
                         (lb.name for lb in self.desc.limbs)})
            self.rt.announce()
            self._announce_keys()
            if not self._wait_for_nodes():
                return 0 if self.rt.stop else 1  # stopped while waiting is a clean stop
            if lockstep and not self.cfg.wait_for and not self._wait_for_first_controller():
                return 0
            print(f"[plant] running {self.cfg.clock} at {self.desc.control_hz:g} Hz control, "
                  f"{self.desc.physics_hz:g} Hz physics, limbs {list(self.limbs)} on "
                  f"{self.rt.opts.root}/{self.rt.opts.robot}", flush=True)
            seq, states = 0, first
            wall0 = time.monotonic()
            cpu0 = time.process_time()
            last_wall = wall0
            n_ticks = round(self.cfg.duration_s * self.desc.control_hz) if self.cfg.duration_s > 0 else -1
            self.monitor = LoopMonitor(self._monitor_report, lambda: bool(self.rt.stop), stall_s=STALL_S)
            self.monitor.start()
            while not self.rt.stop and seq != n_ticks:
                self._beat()
                t = seq * self.dt
                self._publish_frames(seq, t, states)
                self._publish_poses(seq, t)
                published = time.monotonic()
                if lockstep:
                    self._collect_lockstep(seq, t)
                else:
                    self._collect_realtime(seq, t, wall0 + (seq + 1) * self.dt)
                collected = time.monotonic()
                self._watchdog(seq, t)
                self._apply_disturbances(seq, t)
                commands = {name: ch.gate.slew(ch.target) for name, ch in self.limbs.items()}
                self.driver.write(t, self.dt, commands)
                states = self.driver.read(t + self.dt, self.dt)
                now = time.monotonic()
                self.stats.times.add(now - last_wall, published - last_wall, collected - published,
                                     now - collected)
                if not lockstep and now - last_wall > OVERRUN_PERIODS * self.dt:
                    self._overrun(seq, t, now - last_wall)
                last_wall = now
                seq += 1
                self.stats.ticks = seq
                self.rt.maybe_status(t)
            self.monitor.close()
            self.loop_wall_s = time.monotonic() - wall0
            self.loop_cpu_s = time.process_time() - cpu0  # every thread of the process
            if seq == n_ticks and self.cfg.then == "idle":
                self._idle(seq)
            self.rt.event("plant_stopped", f"stopped after {seq} ticks ({seq * self.dt:.3f} s sim, "
                          f"{time.monotonic() - wall0:.2f} s wall)" +
                          (f" by {self.rt.stop.signal_name}" if self.rt.stop.signal_name else ""))
            self.rt.maybe_status(seq * self.dt, force=True)
            return self.exit_code
        except DriverError as exc:  # the robot failed (e.g. a bus timeout): stop cleanly, say why
            self.rt.event("driver_error", f"{type(exc).__name__}: {exc}; stopping after {self.stats.ticks} "
                          "ticks", "error", t=self.stats.ticks * self.dt)
            self.exit_code = EXIT_DRIVER_FAILED
            return self.exit_code
        finally:
            if self.monitor is not None:
                self.monitor.close()
            self.driver.deactivate()
            self.driver.close()
            if hasattr(self, "registry"):
                self.registry.stop()
            self._report()
            self._write_latency_log()

    def _monitor_report(self, kind: str, text: str, level: str, data: dict[str, float]) -> None:
        """The loop monitor's reports, from its thread: events like any other."""
        self.rt.event(kind, text, level, seq=self.stats.ticks, t=self.stats.ticks * self.dt, data=data)

    def _overrun(self, seq: int, t: float, period: float) -> None:
        """A realtime tick far longer than its period: counted; an event at most once a second."""
        self.stats.tick_overruns += 1
        self.rt.counters["tick_overruns"] += 1
        now = time.monotonic()
        if now - self._last_overrun_report >= 1.0:
            self._last_overrun_report = now
            self.rt.event("tick_overrun", f"tick {seq} took {period * 1e3:.1f} ms (period "
                          f"{self.dt * 1e3:g} ms; {self.stats.tick_overruns} overruns so far)", "warn",
                          seq=seq, t=t, data={"duration_s": round(period, 6),
                                              "count": float(self.stats.tick_overruns)})

    def _idle(self, seq: int) -> None:
        """``--then idle``: the run's ticks are done; stay up (token, info) until stopped, so
        every node of the run counts the same ``seq`` ticks and nobody sees the plant vanish."""
        self.rt.event("run_complete", f"{seq} ticks ({seq * self.dt:.3f} s sim) done; idle until "
                      "stopped", seq=seq, t=seq * self.dt)
        while not self.rt.stop:
            self._poll_registry(seq, seq * self.dt)
            self.rt.maybe_status(seq * self.dt)
            self.rt.stop.wait(0.05)

    def _write_latency_log(self) -> None:
        if self._latency is None:
            return
        rows = np.asarray(self._latency, dtype=np.int64).reshape(-1, 6)
        np.savez(self.cfg.latency_log, limbs=np.asarray(list(self.limbs)), limb=rows[:, 0], seq=rows[:, 1],
                 frame_stamp_ns=rows[:, 2], recv_ns=rows[:, 3], take_ns=rows[:, 4], n_active=rows[:, 5])
        print(f"[plant] latency log: {len(rows)} commands -> {self.cfg.latency_log}", flush=True)

    def _report(self) -> None:
        periods = self.stats.times.series("period") * 1e6
        summary = {
            "ticks": self.stats.ticks,
            "sim_time_s": self.stats.ticks * self.dt,
            "loop_wall_s": round(self.loop_wall_s, 4),
            "loop_cpu_s": round(self.loop_cpu_s, 4),
            "deadline_misses": self.stats.deadline_misses,
            "stale_commands": self.stats.stale_commands,
            "rejected_commands": self.stats.rejected_commands,
            "applied_commands": self.stats.applied_commands,
            "disturbances": self.stats.disturbances,
            "tick_overruns": self.stats.tick_overruns,
            "stalls": self.monitor.stalls if self.monitor is not None else 0,
            "dropped": {k: v for k, v in self.rt.counters.items() if k.startswith("dropped_")},
        }
        if periods.size:
            summary["tick_period_us"] = {q: round(float(np.percentile(periods, p)), 1)
                                         for q, p in (("p50", 50), ("p99", 99), ("max", 100))}
            # publish includes the previous tick's bookkeeping; realtime's collect is the pacing
            summary["tick_phase_us"] = {
                name: {"p50": round(float(np.percentile(v, 50)) * 1e6, 1),
                       "mean": round(float(np.mean(v)) * 1e6, 1)}
                for name in TickTimes.NAMES[1:] if (v := self.stats.times.series(name)).size}
        print(f"[plant] summary {json.dumps(summary)}", flush=True)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--driver", default="mujoco",
                        help="driver: a built-in (" + ", ".join(BUILTIN) + "; default mujoco) or "
                             "'package.module:Class' (installed, or found in the working directory); "
                             "see docs/drivers.md")
    parser.add_argument("--clock", choices=CLOCKS, default="realtime",
                        help="realtime: paced to the wall clock (hardware); lockstep: step when every "
                             "registered controller answered the tick, from the first controller's "
                             "registration (or --wait-for) on (simulation; default: realtime)")
    parser.add_argument("--control-hz", type=float, default=None,
                        help="control (sensor frame / command) rate; default: the driver's (500 Hz)")
    parser.add_argument("--physics-hz", type=float, default=None,
                        help="physics step rate for simulated drivers; default: the driver's")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the driver (default 0)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="driver option (repeatable), e.g. --set tension_noise=0.2")
    parser.add_argument("--deadline", type=float, default=1.0,
                        help="lockstep: seconds to wait for a tick's answers (default 1.0)")
    parser.add_argument("--miss-limit", type=int, default=3,
                        help="lockstep: consecutive missed deadlines before a node is no longer "
                             "waited for (unresponsive; default 3)")
    parser.add_argument("--watchdog", type=float, default=0.1,
                        help="hold a limb whose commands stopped for this many s (default 0.1)")
    parser.add_argument("--on-unresponsive", choices=UNRESPONSIVE_POLICIES, default="continue",
                        help="when a limb is unresponsive (lockstep: --miss-limit deadlines; "
                             "realtime: the watchdog) or its process is gone: hold it and go on "
                             f"(default), or stop the run with exit code {EXIT_CONTROLLER_FAILED}")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop after this many simulated seconds (default: run until stopped)")
    parser.add_argument("--then", choices=("exit", "idle"), default="exit",
                        help="when --duration is reached: exit (default), or idle: tick no more "
                             "but stay up until stopped (the demo: every node then counts the "
                             "same ticks)")
    parser.add_argument("--wait-for", default="",
                        help="comma-separated node names that must be up before tick 0 (lockstep "
                             "without it: the first controller that registers)")
    parser.add_argument("--wait-timeout", type=float, default=30.0,
                        help="seconds to wait for --wait-for nodes (default 30)")
    parser.add_argument("--poses-hz", type=float, default=30.0, metavar="HZ",
                        help="BodyPoses (every body's world pose, for the recorder's 3D view) per "
                             "simulated second, if the driver knows them; 0: off (default 30)")
    parser.add_argument("--latency-log", default="", metavar="FILE",
                        help="write each taken command's frame stamp and receive times to FILE "
                             "(.npz; for `musclenet bench`; default: off)")
    add_network_arguments(parser)


def run(args: argparse.Namespace) -> int:
    options = parse_sets(args.set)
    options["seed"] = str(args.seed)
    for name in ("control_hz", "physics_hz"):
        if getattr(args, name) is not None:
            options[name] = str(getattr(args, name))
    try:
        if args.control_hz is not None and args.physics_hz is not None:
            steps_per_tick(args.control_hz, args.physics_hz)  # refuse e.g. 100 Hz physics for 500 Hz ticks
        driver = make_driver(args.driver, options)
    except (DriverSpecError, ValueError, DriverError) as exc:
        print(f"musclenet plant: {exc}", flush=True)
        return 2
    config = PlantConfig(clock=args.clock, deadline_s=args.deadline, watchdog_s=args.watchdog,
                         miss_limit=args.miss_limit, on_unresponsive=args.on_unresponsive,
                         duration_s=args.duration,
                         wait_for=tuple(n for n in args.wait_for.split(",") if n),
                         wait_timeout_s=args.wait_timeout, latency_log=args.latency_log,
                         poses_hz=args.poses_hz, then=args.then)
    opts = network_options(args)
    plant: Plant | None = None

    def info() -> PlantInfo:
        assert plant is not None
        return plant.info()

    with NodeRuntime(opts, keys.PLANT, keys.PLANT, info=info) as rt:
        rt.stop.install()
        plant = Plant(driver, rt, config)
        try:
            return plant.run()
        except DriverError as exc:  # configure() / activate() failed (errors while running are events)
            print(f"musclenet plant: the driver could not start: {type(exc).__name__}: {exc}", flush=True)
            return EXIT_DRIVER_FAILED
