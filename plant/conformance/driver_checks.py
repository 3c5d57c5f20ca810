"""The driver checks: a Python driver exercised through the ``Driver`` interface, no network.

``check_driver(MyDriver)`` returns one ``CheckResult`` per ``DRIVER_CHECKS`` entry; the shared
result types and verdicts are in ``checks`` (also an import path of
``check_driver``).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable

import numpy as np

from musclenet.plant.conformance.checks import (
    CheckResult,
    failed,
    from_issues,
    passed,
    pick_muscle,
    plant_info_issues,
    response_verdict,
    skipped,
    states_plausibility,
)
from musclenet.plant.driver import Driver, LimbDescription, LimbState, RobotDescription
from musclenet.protocol import codec
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import LimbInfo, Message, PlantInfo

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
