"""``musclenet scenario FILE``: play a scenario into the network and keep the numbers.

The node waits for the plant (and for the limbs and posture node the scenario addresses),
sends every timed request at once — disturbances to the plant, targets to the posture node,
parameter changes to the limbs, each stamped with its sim time — then declares its
liveliness token (a plant started with ``--wait-for scenario`` begins ticking only then).
While the run goes on it traces every sensor frame, command, base, reflex and node event
that passes ``StreamFilter`` (key and body agree, a declared limb, the tick's time, the
stream's order: a forged or replayed copy is counted as ``dropped_observed`` and left out).
The trace is the window of ticks 0 .. N-1, N = duration × control rate (per-tick messages
of later ticks are left out: a plant told ``--duration`` stops at N anyway). When it holds
the whole window (every limb's frames, and each commanding limb's command, up to tick N-1),
or the plant goes away, it writes ``trace.npz``, ``events.json`` and ``summary.json`` into
``--out`` and exits 0. ``Player`` is the node's logic; ``play`` drives it on the network, the
composed runner (``nodes/launch/compose.py``) in process. The run's end
never waits on a value one message can forge: besides those two, ``--max-wall`` (default
derived from the duration) ends it with exit code 4 and the trace so far.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TypeVar

from musclenet.nodes.scenario.scenario_file import Scenario, ScenarioError
from musclenet.nodes.scenario.summary import format_summary, summarize
from musclenet.nodes.scenario.trace import Trace
from musclenet.protocol import keys
from musclenet.protocol.codec import decode_as
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.message_base import Message
from musclenet.protocol.messages import (
    BaseReference,
    MuscleCommand,
    NodeInfo,
    PlantInfo,
    ReflexEvent,
    ReflexParams,
    SensorFrame,
)
from musclenet.protocol.runtime.inbox import Received, decode_received
from musclenet.protocol.runtime.node import NodeRuntime
from musclenet.protocol.runtime.priority import (
    add_observer_priority_argument,
    finish_here,
    yield_cpu_to_control_loop,
)
from musclenet.protocol.runtime.transport import Transport
from musclenet.protocol.session import NetworkOptions, add_network_arguments, network_options
from musclenet.protocol.stream_filter import StreamFilter

OBSERVED = (keys.SENSORS, keys.COMMAND, keys.BASE, keys.REFLEX, keys.EVENTS)
#: the per-tick messages: traced only for the scenario's ticks 0 .. N-1
PER_TICK = (SensorFrame, MuscleCommand, BaseReference, ReflexEvent)
#: exit code of a scenario that hit its wall-clock bound before the sim reached its duration
EXIT_WALL_LIMIT = 4
#: after the last frame: how long the commands and bases answering it may take to arrive
#: (they come from other processes than the frame, so they may come after it)
ANSWER_GRACE_S = 0.1


def default_max_wall(duration: float) -> float:
    """Wall seconds a run of ``duration`` sim seconds may take: 30 s + 20 × the duration.

    Lockstep runs at about real time or faster on the project's 2-core machine; 20× leaves
    room for a loaded machine and for deadline misses (a frozen controller costs
    ``--deadline`` per tick until ``--miss-limit``). 0 (run until the plant stops): no bound.
    """
    return 30.0 + 20.0 * duration if duration > 0 else float("inf")


M = TypeVar("M", bound=Message)


def _wait_query(rt: NodeRuntime, key: str, what: str, timeout: float,
                expect: type[M] | None = None) -> M | bytes | None:
    """The first reply to ``key`` within ``timeout`` s (None: stopped or none came).

    With ``expect`` the reply is decoded as that message; a reply that does not decode (a
    faulty or forged peer) is counted and reported as bad input and the wait goes on, so one
    malformed reply cannot end the scenario."""
    deadline = time.monotonic() + timeout
    announced = False
    while not rt.stop and time.monotonic() < deadline:
        for payload in rt.query(key, timeout=1.0):
            if expect is None:
                return payload
            try:
                return decode_as(payload, expect)
            except ProtocolError as exc:
                rt.bad_input(f"{expect.__name__}_reply", key, exc)
        if not announced:
            print(f"[scenario] waiting for {what} ({key})", flush=True)
            announced = True
        rt.stop.wait(0.05)
    return None


class Player:
    """One scenario played into the network and traced: ``prepare`` (find the nodes, send the
    requests, announce), ``take`` per observed message, ``finish`` (write the files).

    ``play`` drives it on the network; the composed runner calls ``take`` as the handler of
    the observed inboxes and ``finish`` after the plant's last tick.
    """

    def __init__(self, rt: NodeRuntime, scenario: Scenario, out: Path) -> None:
        self.rt, self.scenario, self.out = rt, scenario, out
        root, robot = rt.opts.root, rt.opts.robot
        self.inboxes = [rt.inbox(f"{root}/{robot}/*/{stream}") for stream in OBSERVED]
        self.plant_tokens = rt.liveliness_inbox(f"{root}/{robot}/{keys.ALIVE}/{keys.PLANT}/**")
        self.trace = Trace()
        self.base_params: dict[str, ReflexParams] = {}

    def prepare(self, wait_timeout: float, settle_s: float = 0.1) -> int | None:
        """Wait for the plant (and the limbs and posture node addressed), send every request,
        announce; None when done, else the exit code (0: stopped, 1: a node never came)."""
        rt, scenario = self.rt, self.scenario
        plant = _wait_query(rt, rt.key(keys.PLANT, keys.INFO), "the plant", wait_timeout, PlantInfo)
        if plant is None:
            return 0 if rt.stop else 1
        self.plant = plant
        for limb in sorted({p.limb for p in scenario.params}):
            got = _wait_query(rt, rt.key(limb, keys.PARAMS), f"limb {limb}", wait_timeout,
                              ReflexParams)
            if got is None:
                return 0 if rt.stop else 1
            self.base_params[limb] = got
        if scenario.targets and _wait_query(rt, rt.key("posture", keys.INFO), "the posture node",
                                            wait_timeout) is None:
            return 0 if rt.stop else 1
        time.sleep(settle_s)  # let subscriptions of freshly found nodes settle on this session
        for target in scenario.targets:
            rt.publish(rt.key(target.limb, keys.TARGET), target)
        for dist in scenario.disturbances:
            rt.publish(rt.key(keys.PLANT, keys.DISTURBANCE), dist)
        for timed in scenario.params:
            msg = timed.message(plant.control_hz, self.base_params.get(timed.limb))
            self.base_params[timed.limb] = msg
            rt.publish(rt.key(timed.limb, keys.PARAMS_SET), msg)
        print(f"[scenario] {scenario.name}: sent {len(scenario.targets)} target(s), "
              f"{len(scenario.disturbances)} disturbance(s), {len(scenario.params)} parameter change(s)",
              flush=True)
        rt.announce()
        self.checks = StreamFilter(plant)
        self.n_ticks = end_tick(scenario.duration, plant.control_hz) if scenario.duration > 0 else 2**62
        self.t_last = {lb.name: -1.0 for lb in plant.limbs}
        return None

    def take(self, rx: Received) -> None:
        """Trace one observed message, if it passes the stream filter (else count it)."""
        try:
            msg = decode_received(rx)
        except ProtocolError as exc:
            self.rt.bad_input("observed", rx.key, exc)
            return
        why = self.checks.check(rx.key, msg, time.monotonic())
        if why is not None:
            self.rt.bad_input("observed", rx.key, why)
            return
        if isinstance(msg, PER_TICK) and msg.seq >= self.n_ticks:
            return  # after the window (a plant not told the duration ticks on)
        self.trace.add(msg, rx.key)
        if isinstance(msg, SensorFrame):  # a declared limb's, in order: see StreamFilter
            self.t_last[msg.limb] = max(self.t_last[msg.limb], msg.t)

    def take_all(self) -> bool:
        got = False
        for inbox in self.inboxes:
            for rx in inbox.drain():
                got = True
                self.take(rx)
        return got

    def complete(self) -> bool:
        """Whether the trace holds the whole window: every limb's frames up to the last tick
        (ticks 0 .. N-1, N = duration × control rate) and, for every limb that commanded,
        its command for that tick. A lockstep plant told the duration stops at N."""
        if self.scenario.duration <= 0:
            return False
        last = self.n_ticks - 1
        t_end = last / self.plant.control_hz - 0.5 / self.plant.control_hz
        if min(self.t_last.values()) < t_end:
            return False
        return all(not lt.cmd_seq or max(lt.cmd_seq) >= last for lt in self.trace.limbs.values())

    def finish(self) -> None:
        """Write ``trace.npz``, ``events.json`` and ``summary.json``; print the summary."""
        scenario, trace, out = self.scenario, self.trace, self.out
        trace.save(out)
        by_limb = {name: lt.arrays("x") for name, lt in trace.limbs.items()}
        by_limb = {name: {k.partition("/")[2]: v for k, v in arr.items()} for name, arr in by_limb.items()}
        first = min((d.t_apply for d in scenario.disturbances), default=None)
        stop = scenario.duration if scenario.duration > 0 else None
        summary = summarize(by_limb, {"reflexes": trace.reflexes}, self.plant, first, stop)
        (out / "summary.json").write_text(json.dumps({"scenario": scenario.name, "limbs": summary},
                                                     indent=1))
        c_prime = next(iter(self.base_params.values())).c_prime if self.base_params else 15.0
        print(format_summary(summary, c_prime), flush=True)
        if trace.capped:
            print(f"[scenario] trace: {trace.capped} event(s) beyond the per-key cap not kept", flush=True)


def end_tick(duration: float, control_hz: float) -> int:
    """The tick a run of ``duration`` sim seconds ends at (the plant's ``--duration`` rule):
    ticks 0 .. N-1 run, N does not."""
    return round(duration * control_hz)


def play(rt: NodeRuntime, scenario: Scenario, out: Path, wait_timeout: float,
         max_wall: float | None = None) -> int:
    """The whole node on the network: returns the exit code."""
    player = Player(rt, scenario, out)
    code = player.prepare(wait_timeout)
    if code is not None:
        return code
    limit = default_max_wall(scenario.duration) if max_wall is None else max_wall
    wall_end = time.monotonic() + (limit if limit > 0 else float("inf"))
    code = 0
    while not rt.stop:
        got = player.take_all()
        if player.complete():
            time.sleep(ANSWER_GRACE_S)  # the last tick's reflex events may still be on their way
            player.take_all()
            break
        if time.monotonic() >= wall_end:
            rt.event("wall_limit", f"the sim reached t={min(player.t_last.values()):.3f} s of "
                     f"{scenario.duration:g} s in the {limit:g} s wall-clock bound (--max-wall); "
                     "stopping with the trace so far", "error")
            code = EXIT_WALL_LIMIT
            break
        if any(rx.payload == b"DELETE" for rx in player.plant_tokens.drain()):
            print("[scenario] the plant went away", flush=True)
            time.sleep(0.1)
            player.take_all()
            break
        if not got:
            rt.stop.wait(0.005)
    finish_here()  # the window is over: writing the trace must not starve
    player.finish()
    return code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_observer_priority_argument(parser)
    parser.add_argument("file", type=Path, help="scenario TOML file")
    parser.add_argument("--out", type=Path, default=Path("runs/scenario"),
                        help="directory for trace.npz, events.json, summary.json")
    parser.add_argument("--wait-timeout", type=float, default=60.0,
                        help="seconds to wait for the plant, limbs and posture node (default 60)")
    parser.add_argument("--max-wall", type=float, default=None, metavar="S",
                        help="end the run after S wall seconds even if the sim has not reached the "
                             "duration (exit code 4; default 30 + 20 × duration; 0: no bound)")
    add_network_arguments(parser)


def run(args: argparse.Namespace) -> int:
    yield_cpu_to_control_loop(args.nice)
    try:
        scenario = Scenario.from_file(args.file)
    except ScenarioError as exc:
        print(f"musclenet scenario: {exc}", flush=True)
        return 2
    with runtime(network_options(args)) as rt:
        rt.stop.install()
        return play(rt, scenario, args.out, args.wait_timeout, args.max_wall)


def runtime(opts: NetworkOptions, transport: Transport | None = None) -> NodeRuntime:
    """The scenario's node shell (its info answers nothing: the plant owes it nothing)."""
    return NodeRuntime(opts, "scenario", "scenario", transport=transport,
                       info=lambda: NodeInfo(kind="scenario", name="scenario"))
