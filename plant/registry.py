"""Choosing a driver by name: built-ins by short name, anything else as ``module:Class``.

A driver class is built with ``cls.from_options(options)`` when it has that classmethod
(options are ``--set key=value`` strings plus ``seed``, ``control_hz``, ``physics_hz``),
otherwise with no arguments.
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping

from musclenet.plant.driver import Driver

BUILTIN: dict[str, str] = {
    "mujoco": "musclenet.plant.musashi.mujoco_driver:MujocoDriver",
    "mock": "musclenet.plant.drivers.mock:MockDriver",
    "replay": "musclenet.plant.drivers.replay:ReplayDriver",
    "synthetic": "musclenet.plant.drivers.synthetic:SyntheticDriver",
}


class DriverSpecError(ValueError):
    """The driver name does not resolve to a Driver class."""


def resolve(spec: str) -> type[Driver]:
    """The Driver class named by ``spec`` (a built-in name or ``package.module:Class``)."""
    target = BUILTIN.get(spec, spec)
    if ":" not in target:
        raise DriverSpecError(f"unknown driver {spec!r}: use one of {sorted(BUILTIN)} or 'module:Class'")
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DriverSpecError(f"driver {spec!r}: cannot import {module_name!r}: {exc}") from exc
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type) or not issubclass(cls, Driver):
        raise DriverSpecError(f"driver {spec!r}: {target} is not a musclenet Driver subclass")
    return cls


def make_driver(spec: str, options: Mapping[str, str]) -> Driver:
    """Instantiate the driver named by ``spec`` with ``options``."""
    cls = resolve(spec)
    factory = getattr(cls, "from_options", None)
    return factory(dict(options)) if callable(factory) else cls()


def parse_sets(items: list[str]) -> dict[str, str]:
    """``["a=1", "b=x"]`` -> ``{"a": "1", "b": "x"}`` with a clear error for bad items."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--set expects key=value, got {item!r}")
        out[name.strip()] = value.strip()
    return out
