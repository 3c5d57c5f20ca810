"""Conformance checks for plants and drivers: pure verdicts, no Zenoh, no processes.

Two users:

* ``musclenet conformance`` (``nodes/conformance.py``) watches a running plant over Zenoh and
  feeds what it saw (PlantInfo, sensor frames, events) to the ``*_issues`` / ``*_verdict``
  functions here.
* A lab's pytest file calls ``check_driver(MyDriver)`` (or a factory) to exercise a Python
  driver directly through the ``Driver`` interface, then ``assert_passed(results)``::

      from musclenet.plant.conformance_checks import assert_passed, check_driver
      from my_lab.driver import MyDriver

      def test_my_driver_conforms() -> None:
          assert_passed(check_driver(MyDriver))

Every check returns a ``CheckResult`` (name, PASS/FAIL/SKIP, one-line detail); nothing here
raises for a non-conformant robot, only for misuse.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from musclenet.plant.driver import Driver, LimbDescription, LimbState, RobotDescription, steps_per_tick
from musclenet.plant.plausibility import readings_issues
from musclenet.protocol import codec, keys
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import LimbInfo, Message, PlantInfo, SensorFrame

Status = Literal["PASS", "FAIL", "SKIP"]

#: The network checks of ``musclenet conformance``, in the order they run, with what each
#: verifies (shown by ``--help`` and in docs/drivers.md).
NETWORK_CHECKS: dict[str, str] = {
    "plant_info": "{root}/{robot}/plant/info answers one valid PlantInfo",
    "liveliness": "token {root}/{robot}/alive/plant/plant is declared",
    "frame_shape": "every limb publishes SensorFrames whose arrays match its LimbInfo",
    "seq_time": "per limb seq rises by 1 each tick and t = seq / control_hz",
    "plausible_values": "frames are plausible for the LimbInfo: lengths in m near the declared range, "
                        "tensions in [0, max_tension] N, joint angles within the limits (rad)",
    "frame_rate": "realtime: frames arrive at control_hz within tolerance",
    "lockstep": "lockstep: the plant waits for a registered controller and steps once per answer",
    "command_applied": "a valid reference change on one muscle shows in ref_length, slew-limited",
    "command_response": "shortening that muscle lowers its length or raises its tension",
    "invalid_commands": "wrong-shape and out-of-range commands are not applied and get a bad_input event",
    "watchdog": "when commands stop, watchdog_hold arrives in time and ref_length stays constant",
}

#: The driver checks of ``check_driver``, in order.
DRIVER_CHECKS: dict[str, str] = {
    "describe": "describe() is a valid RobotDescription that survives the wire (PlantInfo round trip)",
    "lifecycle": "configure() and activate() succeed",
    "initial_write": "write(0, 0, {}) returns every limb's reference, n values within the limits",
    "read_shapes": "read() returns every limb with n tensions, n lengths, m joint angles, all finite",
    "plausible_values": "reads are plausible for the description: lengths in m near the declared range, "
                        "tensions in [0, max_tension] N, joint angles within the limits (rad)",
    "bad_write_refused": "a wrong-shape write raises DriverError/ValueError and changes nothing",
    "command_response": "a shortened reference on one muscle lowers its length or raises its tension",
    "missing_limb_keeps": "write() without a limb keeps that limb's reference",
    "deterministic": "two drivers from the factory give identical reads for identical writes",
    "shutdown": "deactivate() and close() succeed",
}


@dataclass(frozen=True)
class CheckResult:
    """One check's verdict."""

    name: str
    status: Status
    detail: str = ""

    @property
    def passed(self) -> bool:
        return self.status != "FAIL"


def passed(name: str, detail: str = "") -> CheckResult:
    return CheckResult(name, "PASS", detail)


def failed(name: str, detail: str) -> CheckResult:
    return CheckResult(name, "FAIL", detail)


def skipped(name: str, detail: str) -> CheckResult:
    return CheckResult(name, "SKIP", detail)


def from_issues(name: str, issues: Sequence[str], ok_detail: str) -> CheckResult:
    """PASS with ``ok_detail`` if there are no issues, else FAIL naming the first few."""
    if not issues:
        return passed(name, ok_detail)
    more = f" (+{len(issues) - 3} more)" if len(issues) > 3 else ""
    return failed(name, "; ".join(issues[:3]) + more)


def format_table(results: Iterable[CheckResult]) -> str:
    """A fixed-width pass/fail table, one row per check, and a totals line."""
    rows = list(results)
    width = max([len(r.name) for r in rows] + [5])
    lines = [f"{'check':<{width}}  result  detail", f"{'-' * width}  ------  ------"]
    lines += [f"{r.name:<{width}}  {r.status:<6}  {_clip(r.detail)}" for r in rows]
    counts = {s: sum(r.status == s for r in rows) for s in ("PASS", "FAIL", "SKIP")}
    lines.append(f"{counts['PASS']} passed, {counts['FAIL']} failed, {counts['SKIP']} skipped")
    return "\n".join(lines)


def _clip(text: str, limit: int = 200) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def assert_passed(results: Sequence[CheckResult]) -> None:
    """For pytest: raise AssertionError with the table if any check failed."""
    if any(r.status == "FAIL" for r in results):
        raise AssertionError("conformance failed:\n" + format_table(results))


# ---- verdicts on what a network probe saw ------------------------------------------------
def plant_info_issues(info: PlantInfo, robot: str | None = None) -> list[str]:
    """What is wrong with a decoded PlantInfo beyond what its constructor already refuses.

    ``robot``: the robot segment of the key the info answered on; ``info.robot`` must equal it
    (nodes find a robot by that segment, so a plant reports the one it serves under).
    """
    issues: list[str] = []
    if robot is not None and info.robot != robot:
        issues.append(f"PlantInfo.robot is {info.robot!r} but the plant answers under robot {robot!r}: "
                      f"PlantInfo.robot must be the robot segment of the plant's keys ({robot!r})")
    if not info.limbs:
        issues.append("no limbs")
    names = [lb.name for lb in info.limbs]
    if len(set(names)) != len(names):
        issues.append(f"duplicate limb names {names}")
    for limb in info.limbs:
        issues += [f"{limb.name}: {x}" for x in limb_issues(limb)]
    try:
        steps_per_tick(info.control_hz, info.physics_hz)
    except ValueError as exc:
        issues.append(str(exc))
    return issues


def limb_issues(limb: LimbInfo) -> list[str]:
    """Problems of one limb description that would break the other nodes."""
    issues: list[str] = []
    if not keys.is_name(limb.name):
        issues.append(f"limb name {limb.name!r} is not a key segment")
    elif limb.name in keys.RESERVED_SEGMENTS:
        issues.append(f"limb name {limb.name!r} is a reserved key segment")
    if limb.n_muscles == 0:
        issues.append("no muscles")
    if len(set(limb.muscle_names)) != limb.n_muscles:
        issues.append("duplicate muscle names")
    if len(set(limb.muscle_numbers)) != limb.n_muscles:
        issues.append("duplicate muscle numbers")
    if len(set(limb.joint_names)) != limb.n_joints:
        issues.append("duplicate joint names")
    narrow = [i for i, (a, b) in enumerate(zip(limb.length_min, limb.length_max, strict=True)) if b - a <= 0]
    if narrow:
        issues.append(f"muscles {narrow} have length_min == length_max (no room to command)")
    return issues


def frame_issues(key: str, frame: SensorFrame, limb: LimbInfo, tol: float = 1e-9) -> list[str]:
    """Shape and safety problems of one sensor frame of ``limb`` received on ``key``."""
    issues: list[str] = []
    if frame.limb != limb.name or not key.endswith(f"/{limb.name}/{keys.SENSORS}"):
        issues.append(f"frame for {frame.limb!r} on {key}")
    try:
        frame.expect_shape(limb.n_muscles, limb.n_joints)
    except ProtocolError as exc:
        issues.append(str(exc))
        return issues
    lo, hi = np.asarray(limb.length_min), np.asarray(limb.length_max)
    out = np.flatnonzero((frame.ref_length < lo - tol) | (frame.ref_length > hi + tol))
    if out.size:
        i = int(out[0])
        issues.append(f"seq {frame.seq}: ref_length[{i}] = {frame.ref_length[i]:.4f} m outside the limb's "
                      f"[{lo[i]:.4f}, {hi[i]:.4f}]")
    return issues


def states_plausibility(name: str, readings: Iterable[tuple[LimbInfo, object]]) -> CheckResult:
    """``plausibility.readings_issues`` as a check result (readings: (limb, LimbState or SensorFrame))."""
    issues, n, limbs = readings_issues(readings)
    if n == 0:
        return failed(name, "no readings to judge")
    return from_issues(name, issues, f"{n} readings of {', '.join(limbs)}: metres, newtons and "
                                     "radians within the description")


def seq_time_issues(frames: Sequence[SensorFrame], control_hz: float) -> list[str]:
    """Per-limb sequence problems: seq must rise by exactly 1 and t must equal seq / control_hz."""
    issues: list[str] = []
    gaps = 0
    for prev, cur in zip(frames, frames[1:], strict=False):
        if cur.seq <= prev.seq:
            issues.append(f"seq went from {prev.seq} to {cur.seq}")
        elif cur.seq != prev.seq + 1:
            gaps += cur.seq - prev.seq - 1
    if gaps:
        issues.append(f"{gaps} tick(s) missing between seq {frames[0].seq} and {frames[-1].seq}")
    for f in frames:
        expected = f.seq / control_hz
        if not math.isclose(f.t, expected, rel_tol=1e-9, abs_tol=1e-9):
            issues.append(f"seq {f.seq}: t = {f.t!r}, expected seq / control_hz = {expected!r}")
            break
    return issues


def rate_verdict(recv_s: Sequence[float], control_hz: float, tolerance: float) -> CheckResult:
    """Frames received at wall times ``recv_s`` (s, one limb) vs ``control_hz`` ± ``tolerance`` (fraction)."""
    if len(recv_s) < 10:
        return failed("frame_rate", f"only {len(recv_s)} frames received")
    span = recv_s[-1] - recv_s[0]
    rate = (len(recv_s) - 1) / span if span > 0 else float("inf")
    gaps = np.diff(np.asarray(recv_s))
    detail = (f"{rate:.1f} Hz over {span:.2f} s (expected {control_hz:g} Hz ± {tolerance:.0%}); "
              f"interval p99 {np.percentile(gaps, 99) * 1e3:.2f} ms, max {gaps.max() * 1e3:.2f} ms")
    ok = abs(rate - control_hz) <= tolerance * control_hz
    return CheckResult("frame_rate", "PASS" if ok else "FAIL", detail)


def response_verdict(name: str, before: Sequence[LimbState] | np.ndarray, after: Sequence[LimbState],
                     muscle: int, step: float) -> CheckResult:
    """Did shortening ``muscle``'s reference by ``step`` (m) lower its length or raise its tension?

    ``before`` / ``after``: states (or frames: anything with ``tension`` and ``length``) from
    a quiet window before the change and after it settled. Length must fall by more than 20 %
    of the step, or tension rise by more than max(0.5 N, 3 sigma of the "before" noise).
    """
    f0 = np.array([s.tension[muscle] for s in before])
    f1 = np.array([s.tension[muscle] for s in after])
    l0 = np.array([s.length[muscle] for s in before])
    l1 = np.array([s.length[muscle] for s in after])
    if not (len(f0) and len(f1)):
        return failed(name, "no states to compare")
    d_len = float(l1.mean() - l0.mean())
    d_f = float(f1.mean() - f0.mean())
    noise = max(0.5, 3.0 * float(f0.std()))
    detail = (f"muscle index {muscle} shortened {step * 1e3:.1f} mm: length {d_len * 1e3:+.2f} mm, "
              f"tension {d_f:+.2f} N (noise bound {noise:.2f} N)")
    ok = d_len < -0.2 * step or d_f > noise
    wrong_way = d_len > 0.2 * step and d_f < -noise
    if wrong_way:
        detail += "; both moved the wrong way (is the reference sign inverted?)"
    return CheckResult(name, "PASS" if ok and not wrong_way else "FAIL", detail)


def pick_muscle(limb: LimbInfo, reference: np.ndarray, step: float) -> int:
    """The muscle with the most room to be shortened by ``step`` from ``reference`` (index)."""
    room = np.asarray(reference) - np.asarray(limb.length_min)
    i = int(np.argmax(room))
    if room[i] < step:
        raise ValueError(f"limb {limb.name}: no muscle can be shortened by {step * 1e3:.1f} mm "
                         f"within length_min (most room: {room[i] * 1e3:.2f} mm)")
    return i


def message_diff(sent: Message, back: Message, prefix: str = "") -> list[str]:
    """The fields in which ``back`` (a decoded copy) differs from ``sent``, each with both values."""
    out: list[str] = []
    for f in dataclasses.fields(sent):  # type: ignore[arg-type]
        a, b = getattr(sent, f.name), getattr(back, f.name)
        name = f"{prefix}{f.name}"
        if isinstance(a, tuple) and a and all(isinstance(x, Message) for x in a) and len(a) == len(b):
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                out += message_diff(x, y, f"{name}[{i}].")
        elif not (np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b):
            out.append(f"{name}: {a!r} ({type(a).__name__}) came back as {b!r} ({type(b).__name__})")
    return out


# ---- the driver checks ---------------------------------------------------------------------
DriverFactory = Callable[[], Driver]


def _state_issues(states: object, desc: RobotDescription) -> list[str]:
    if not isinstance(states, dict):
        return [f"read() returned {type(states).__name__}, not a dict of LimbState"]
    issues: list[str] = []
    for limb in desc.limbs:
        s = states.get(limb.name)
        if s is None:
            issues.append(f"read() lacks limb {limb.name!r}")
            continue
        for field, n in (("tension", limb.n_muscles), ("length", limb.n_muscles),
                         ("joint_angle", limb.n_joints)):
            arr = np.asarray(getattr(s, field, None), dtype=np.float64)
            if arr.shape != (n,):
                issues.append(f"{limb.name}.{field} has shape {arr.shape}, expected ({n},)")
            elif not np.isfinite(arr).all():
                issues.append(f"{limb.name}.{field} has non-finite values")
    return issues


def _refs_issues(refs: object, desc: RobotDescription, tol: float = 1e-9) -> list[str]:
    if not isinstance(refs, dict):
        return [f"write() returned {type(refs).__name__}, not a dict of arrays"]
    issues: list[str] = []
    for limb in desc.limbs:
        if limb.name not in refs:
            issues.append(f"write() result lacks limb {limb.name!r}")
            continue
        arr = np.asarray(refs[limb.name], dtype=np.float64)
        if arr.shape != (limb.n_muscles,):
            issues.append(f"{limb.name} reference has shape {arr.shape}, expected ({limb.n_muscles},)")
        elif ((arr < np.asarray(limb.length_min) - tol) | (arr > np.asarray(limb.length_max) + tol)).any():
            issues.append(f"{limb.name} reference outside [length_min, length_max]")
    return issues


def _factory(driver: type[Driver] | DriverFactory, options: dict[str, str] | None) -> DriverFactory:
    """A no-argument callable making a fresh driver (``from_options`` when given options)."""
    if isinstance(driver, type):
        cls = driver
        if options is not None or hasattr(cls, "from_options"):
            make = getattr(cls, "from_options", None)
            if callable(make):
                return lambda: make(dict(options or {}))
        return cls
    return driver


class _DriverRun:
    """One driver being exercised tick by tick, with its description."""

    def __init__(self, driver: Driver) -> None:
        self.driver = driver
        self.desc = driver.describe()
        self.dt = 1.0 / self.desc.control_hz
        self.k = 0

    def tick(self, commands: dict[str, np.ndarray]) -> dict[str, LimbState]:
        t = self.k * self.dt
        self.driver.write(t, self.dt, commands)
        self.k += 1
        return self.driver.read(self.k * self.dt, self.dt)


def check_driver(driver: type[Driver] | DriverFactory, options: dict[str, str] | None = None, *,
                 limb: str | None = None, step: float = 0.005, settle_s: float = 0.3,
                 expect_deterministic: bool = False, skip: Iterable[str] = ()) -> list[CheckResult]:
    """Exercise a Python driver through the ``Driver`` interface; one result per ``DRIVER_CHECKS``.

    ``driver``: a Driver subclass (built with ``from_options(options or {})`` when it has
    that classmethod, else with no arguments) or a no-argument factory. ``limb``: the limb
    for the active checks (default: the first). ``step``: how far (m) to shorten one muscle.
    ``settle_s``: simulated time given to the robot to respond. ``expect_deterministic``:
    also require two fresh drivers to read identically (simulations; not real hardware).
    ``skip``: names of checks whose failure is expected (reported as SKIP), e.g.
    ``command_response`` for the replay driver, whose sensors ignore commands.
    """
    skip = frozenset(skip)
    unknown = skip - set(DRIVER_CHECKS)
    if unknown:
        raise ValueError(f"unknown driver checks {sorted(unknown)}; have {list(DRIVER_CHECKS)}")
    return [skipped(r.name, f"skipped ({r.status}: {r.detail})") if r.name in skip else r
            for r in _check_driver(driver, options, limb, step, settle_s, expect_deterministic)]


def _check_driver(driver: type[Driver] | DriverFactory, options: dict[str, str] | None, limb: str | None,
                  step: float, settle_s: float, expect_deterministic: bool) -> list[CheckResult]:
    make = _factory(driver, options)
    results: list[CheckResult] = []
    names = list(DRIVER_CHECKS)

    def rest(reason: str) -> list[CheckResult]:
        done = {r.name for r in results}
        return results + [skipped(n, reason) for n in names if n not in done]

    try:
        drv = make()
        desc = drv.describe()
    except Exception as exc:  # noqa: BLE001 - a broken driver is a result, not a crash
        results.append(failed("describe", f"building or describing the driver raised {exc!r}"))
        return rest("needs describe")
    issues: list[str] = []
    if not isinstance(desc, RobotDescription):
        issues.append(f"describe() returned {type(desc).__name__}, not RobotDescription")
    else:
        try:
            info = PlantInfo(robot=desc.robot, limbs=desc.limbs, control_hz=desc.control_hz,
                             physics_hz=desc.physics_hz, clock="realtime", driver=type(drv).__name__)
            back = codec.decode_as(codec.encode(info), PlantInfo)
            if back != info:
                changed = "; ".join(message_diff(info, back))
                issues.append(f"PlantInfo changes on a wire round trip: {changed}")
            issues += plant_info_issues(info)
            if any(not isinstance(lb, LimbDescription) for lb in desc.limbs):
                issues.append("limbs must be LimbDescription (LimbInfo) instances")
        except (ProtocolError, ValueError, TypeError) as exc:
            issues.append(f"not encodable as PlantInfo: {exc}")
    results.append(from_issues("describe", issues, f"{desc.robot}: " + ", ".join(
        f"{lb.name} ({lb.n_muscles} muscles, {lb.n_joints} joints)" for lb in desc.limbs)
        + f", {desc.control_hz:g} Hz" if not issues else ""))
    if issues:
        return rest("needs a valid description")

    run = _DriverRun(drv)
    try:
        drv.configure()
        drv.activate()
        results.append(passed("lifecycle", "configure, activate"))
    except Exception as exc:  # noqa: BLE001
        results.append(failed("lifecycle", f"raised {exc!r}"))
        return rest("needs an active driver")

    try:
        first = drv.read(0.0, 0.0)
        refs0 = drv.write(0.0, 0.0, {})
    except Exception as exc:  # noqa: BLE001
        results.append(failed("initial_write", f"read(0, 0) / write(0, 0, {{}}) raised {exc!r}"))
        return rest("needs the initial references")
    issues = _refs_issues(refs0, desc)
    results.append(from_issues("initial_write", issues, "every limb's reference within its limits"))
    if issues:
        return rest("needs the initial references")
    refs = {name: np.asarray(r, dtype=np.float64).copy() for name, r in refs0.items()}

    issues = _state_issues(first, desc)
    reads = [first]
    try:
        for _ in range(5):
            reads.append(run.tick({}))
            issues += _state_issues(reads[-1], desc)
    except Exception as exc:  # noqa: BLE001
        issues.append(f"read/write raised {exc!r}")
    results.append(from_issues("read_shapes", issues, "6 reads, shapes and values fine"))
    if issues:
        return rest("needs valid reads")
    results.append(states_plausibility("plausible_values", (
        (lb_, states[lb_.name]) for states in reads for lb_ in desc.limbs)))

    lb = desc.limb(limb) if limb else desc.limbs[0]
    bad = np.append(refs[lb.name], refs[lb.name][:1])
    try:
        drv.write(run.k * run.dt, run.dt, {lb.name: bad})
        results.append(failed("bad_write_refused", f"write() accepted {bad.size} lengths for "
                              f"{lb.n_muscles} muscles"))
    except (ValueError, RuntimeError) as exc:  # DriverError is a RuntimeError
        after = drv.write(run.k * run.dt, run.dt, {})
        same = np.array_equal(np.asarray(after[lb.name]), refs[lb.name])
        results.append(CheckResult("bad_write_refused", "PASS" if same else "FAIL",
                                   f"{type(exc).__name__}: {exc}" if same
                                   else "raised, but the reference changed"))

    try:
        i = pick_muscle(lb, refs[lb.name], step)
    except ValueError as exc:
        results.append(failed("command_response", str(exc)))
        return rest("needs a commandable muscle")
    quiet = [run.tick({})[lb.name] for _ in range(10)]
    target = refs[lb.name].copy()
    target[i] -= step
    n_settle = int(math.ceil((step / lb.max_length_rate + settle_s) * desc.control_hz))
    after = []
    for k in range(n_settle):
        s = run.tick({lb.name: target})[lb.name]
        if k >= n_settle - 10:
            after.append(s)
    results.append(response_verdict("command_response", quiet, after, i, step))

    applied = drv.write(run.k * run.dt, run.dt, {})
    issues = [] if np.allclose(applied[lb.name], target, atol=1e-9) else [
        f"{lb.name} reference {np.asarray(applied[lb.name])[i]:.5f} m at index {i}, "
        f"last written {target[i]:.5f} m"]
    results.append(from_issues("missing_limb_keeps", issues, "references kept"))

    if expect_deterministic:
        results.append(_determinism(make, lb, i, step))
    else:
        results.append(skipped("deterministic", "not asked (expect_deterministic=False)"))
    try:
        drv.deactivate()
        drv.close()
        results.append(passed("shutdown", "deactivate, close"))
    except Exception as exc:  # noqa: BLE001
        results.append(failed("shutdown", f"raised {exc!r}"))
    return results


def _determinism(make: DriverFactory, lb: LimbInfo, muscle: int, step: float) -> CheckResult:
    traces = []
    for _ in range(2):
        drv = make()
        drv.configure()
        drv.activate()
        drv.read(0.0, 0.0)
        ref = np.asarray(drv.write(0.0, 0.0, {})[lb.name], dtype=np.float64).copy()
        ref[muscle] -= step
        run = _DriverRun(drv)
        traces.append(np.array([np.concatenate([s.tension, s.length, s.joint_angle])
                                for s in (run.tick({lb.name: ref})[lb.name] for _ in range(50))]))
        drv.deactivate()
        drv.close()
    if np.array_equal(traces[0], traces[1]):
        return passed("deterministic", "50 ticks identical")
    return failed("deterministic", f"reads differ by up to {np.abs(traces[0] - traces[1]).max():.3g}")
