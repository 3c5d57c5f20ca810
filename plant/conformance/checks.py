"""Conformance checks for plants and drivers: pure verdicts, no Zenoh, no processes.

Two users:

* ``musclenet conformance`` (``cli.py``, ``probe.py``) watches a running plant over Zenoh
  and feeds what it saw (PlantInfo, sensor frames, events) to the ``*_issues`` / ``*_verdict``
  functions here.
* A lab's pytest file calls ``check_driver(MyDriver)`` (or a factory) to exercise a Python
  driver directly through the ``Driver`` interface, then ``assert_passed(results)``::

      from musclenet.plant.conformance.checks import assert_passed, check_driver
      from my_lab.driver import MyDriver

      def test_my_driver_conforms() -> None:
          assert_passed(check_driver(MyDriver))

Every check returns a ``CheckResult`` (name, PASS/FAIL/SKIP, one-line detail); nothing here
raises for a non-conformant robot, only for misuse. The driver checks themselves live in
``plant/conformance/driver_checks.py``; ``check_driver`` and ``DRIVER_CHECKS`` are importable from here too
(the documented path).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from musclenet.plant.conformance.plausibility import readings_issues
from musclenet.plant.driver import LimbState, steps_per_tick
from musclenet.protocol import keys
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import LimbInfo, PlantInfo, SensorFrame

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


def __getattr__(name: str) -> object:
    """``check_driver``, ``DRIVER_CHECKS`` and ``DriverFactory`` from ``driver_checks`` (imported on
    first use: that module builds on this one)."""
    if name in ("check_driver", "DRIVER_CHECKS", "DriverFactory"):
        from musclenet.plant.conformance import driver_checks

        return getattr(driver_checks, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
