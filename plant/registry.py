"""Choosing a driver by name: built-ins by short name, anything else as ``module:Class``.

A ``module:Class`` is imported from the installed packages first; when its top-level package
is not installed, from the current working directory (as ``python -m`` would find it), so
``musclenet plant --driver elbow3.driver:Elbow3Driver`` works from the folder holding
``elbow3/``.

A driver class is built with ``cls.from_options(options)`` when it has that classmethod
(options are ``--set key=value`` strings plus ``seed``, ``control_hz``, ``physics_hz``),
otherwise with no arguments.
"""
from __future__ import annotations

import importlib
import inspect
import os
import sys
from collections.abc import Mapping
from types import ModuleType

from musclenet.plant.driver import Driver

BUILTIN: dict[str, str] = {
    "mujoco": "musclenet.plant.musashi.mujoco_driver:MujocoDriver",
    "mock": "musclenet.plant.drivers.mock:MockDriver",
    "replay": "musclenet.plant.drivers.replay:ReplayDriver",
    "synthetic": "musclenet.plant.drivers.synthetic:SyntheticDriver",
}


class DriverSpecError(ValueError):
    """The driver name does not resolve to a Driver class."""


def _import(module_name: str) -> ModuleType:
    """Import ``module_name``; if its top-level package is missing, retry from the working directory."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        top = module_name.partition(".")[0]
        cwd = os.getcwd()
        if exc.name != top or cwd in sys.path or "" in sys.path:
            raise
        sys.path.append(cwd)  # last: an installed package of the same name still wins
        try:
            return importlib.import_module(module_name)
        except ModuleNotFoundError as again:
            if again.name == top:
                raise ModuleNotFoundError(f"No module named {top!r} (not installed, and no {top}/ or "
                                          f"{top}.py in the working directory {cwd})", name=top) from exc
            raise


def resolve(spec: str) -> type[Driver]:
    """The Driver class named by ``spec`` (a built-in name or ``package.module:Class``)."""
    target = BUILTIN.get(spec, spec)
    if ":" not in target:
        raise DriverSpecError(f"unknown driver {spec!r}: use one of {sorted(BUILTIN)} or 'module:Class'")
    module_name, _, class_name = target.partition(":")
    try:
        module = _import(module_name)
    except ImportError as exc:
        raise DriverSpecError(f"driver {spec!r}: cannot import {module_name!r}: {exc}") from exc
    if not hasattr(module, class_name):
        found = sorted(name for name, obj in vars(module).items() if inspect.isclass(obj)
                       and issubclass(obj, Driver) and obj.__module__ == module.__name__)
        raise DriverSpecError(f"driver {spec!r}: module {module_name!r} has no {class_name!r}; "
                              f"Driver subclasses defined there: {found or 'none'}")
    cls = getattr(module, class_name)
    if not isinstance(cls, type):
        raise DriverSpecError(f"driver {spec!r}: {target} is a {type(cls).__name__}, not a class "
                              "(name a Driver subclass)")
    if not issubclass(cls, Driver):
        raise DriverSpecError(f"driver {spec!r}: class {target} does not derive from "
                              "musclenet.plant.driver.Driver")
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
