"""``NAME=VALUE`` command-line items, as ``musclenet experiment --set`` and ``musclenet tune``
(``--set``, ``--fix``) take them: one parser, one wording of its errors; and which of a
command's ``--set`` overrides one experiment takes (``experiment_params``).
"""
from __future__ import annotations

import math

from musclenet.nodes.lab.experiment.defs import EXPERIMENTS, Experiment, parameter_keys


def split_assignment(item: str, flag: str, form: str = "key=value") -> tuple[str, str]:
    """``"a = 1"`` -> ``("a", " 1")``: the name stripped, the value as written.

    Raises ``ValueError("{flag} expects {form}, got {item!r}")`` for an item without ``=`` or
    without a name before it.
    """
    name, sep, value = item.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"{flag} expects {form}, got {item!r}")
    return name.strip(), value


def parse_sets(items: list[str], flag: str = "--set") -> dict[str, float]:
    """Numeric overrides: ``["impacts=3", "mass=5"]`` -> ``{"impacts": 3.0, "mass": 5.0}``.

    Raises ``ValueError`` naming ``flag`` and the key for an item without ``=`` or a value that
    is not a finite number.
    """
    out: dict[str, float] = {}
    for item in items:
        key, value = split_assignment(item, flag)
        out[key] = number(value, flag, key)
    return out


def number(value: str, flag: str, key: str) -> float:
    """``float(value)``, or ``ValueError("{flag} {key}: {value!r} is not a number")``.

    ``nan`` and ``inf``, which ``float`` takes, are refused too: no experiment parameter or
    reflex field has a meaning for them, and a NaN would only surface later as a run that
    fails (or, worse, a metric that is NaN) far from the flag that caused it.
    """
    try:
        x = float(value)
    except ValueError:
        raise ValueError(f"{flag} {key}: {value!r} is not a number") from None
    if not math.isfinite(x):
        raise ValueError(f"{flag} {key}: {value!r} is not a finite number")
    return x


def experiment_params(exp: Experiment, overrides: dict[str, float]) -> dict[str, float]:
    """``exp``'s parameters with those of ``overrides`` it takes (its own and the common ones,
    bare or scoped to it as ``NAME.KEY``): one ``--set`` serves every experiment a command runs
    (``all``, a tuning objective and its constraints, a calibration)."""
    return exp.params({k: v for k, v in overrides.items() if exp.takes(k)})


def check_overrides(overrides: dict[str, float], names: list[str], flag: str = "--set") -> None:
    """Refuse an override that none of the experiments ``names`` takes (a typo, a key of an
    experiment the command does not run, or a scope that names no such experiment)."""
    unused = sorted(k for k in overrides if not any(EXPERIMENTS[n].takes(k) for n in names))
    if unused:
        raise ValueError(f"{flag}: {unused} belong to none of {names} (a key, or EXPERIMENT.KEY "
                         f"for one experiment only; known keys: {parameter_keys(names)})")
