"""Launch files: parsing and validating the TOML that says which processes make up a run.

A launch file has an optional ``[launch]`` table (grace period, duration), an optional
``[network]`` table (how the nodes find each other) and one ``[[process]]`` table per process,
started in file order. The format is described in ``deploy/README.md``. Every problem found
while reading a file raises ``LaunchConfigError`` with the file and the offending field.
"""
from __future__ import annotations

import dataclasses
import re
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from musclenet.nodes.cli import SUBCOMMANDS

RESTART_POLICIES = ("never", "on-failure", "always")
NETWORK_MODES = ("peer", "client")
LAUNCHER_LABEL = "launch"  # the prefix of the launcher's own lines; no process may use it
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,39}$")

_LAUNCH_KEYS = {"grace_period", "duration"}
_NETWORK_KEYS = {"mode", "host", "hub_port", "zenoh_config", "root", "robot"}
_PROCESS_KEYS = {
    "name", "command", "argv", "args", "hub", "main", "required", "restart", "max_restarts",
    "restart_backoff", "wait_ready", "ready_timeout", "network", "mode", "env", "cwd",
}


class LaunchConfigError(ValueError):
    """A launch file (or dict) is malformed; the message names the source and the field."""


@dataclass(frozen=True)
class NetworkConfig:
    """How the launcher wires the processes together (turned into --mode/--listen/--connect).

    ``mode="peer"``: the hub listens on ``tcp/{host}:{hub_port}``; every other process connects
    to it and listens on ``tcp/{host}:0`` so Zenoh gossip forms direct peer links.
    ``mode="client"``: the hub runs as a router, every other process is a client of it.
    ``hub_port=0`` makes the launcher pick a free port.
    """

    mode: str = "peer"
    host: str = "127.0.0.1"
    hub_port: int = 7447
    zenoh_config: Path | None = None
    root: str | None = None
    robot: str | None = None


@dataclass(frozen=True)
class ProcessConfig:
    """One process of a launch. Exactly one of ``command`` (a musclenet subcommand) or ``argv``
    (any program) is set. ``args`` follow the launcher's network flags, so they can override
    them. ``network`` says whether network flags are added (default: only for ``command``)."""

    name: str
    command: str | None = None
    argv: tuple[str, ...] = ()
    args: tuple[str, ...] = ()
    hub: bool = False
    main: bool = False
    required: bool = True
    restart: str = "never"
    max_restarts: int = 3
    restart_backoff: float = 0.5
    wait_ready: str | None = None
    ready_timeout: float = 30.0
    network: bool = True
    mode: str | None = None
    env: Mapping[str, str] = field(default_factory=dict)
    cwd: Path | None = None


@dataclass(frozen=True)
class LaunchConfig:
    """A whole launch: processes in start order plus network and shutdown settings."""

    processes: tuple[ProcessConfig, ...]
    network: NetworkConfig = NetworkConfig()
    grace_period: float = 5.0
    duration: float | None = None
    source: str = "<config>"

    @classmethod
    def from_file(cls, path: str | Path) -> LaunchConfig:
        """Read and validate a TOML launch file; relative paths in it are taken from its folder."""
        path = Path(path)
        try:
            with path.open("rb") as f:
                data = tomllib.load(f)
        except FileNotFoundError:
            raise LaunchConfigError(f"{path}: launch file not found") from None
        except tomllib.TOMLDecodeError as e:
            raise LaunchConfigError(f"{path}: not valid TOML: {e}") from None
        return cls.from_dict(data, source=str(path), base_dir=path.parent)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<config>",
                  base_dir: Path | None = None) -> LaunchConfig:
        """Validate an already-parsed launch description (same shape as the TOML file)."""
        return _Parser(source, base_dir or Path.cwd()).launch(data)

    def process(self, name: str) -> ProcessConfig:
        """The process called ``name``; ``KeyError`` if there is none."""
        for p in self.processes:
            if p.name == name:
                return p
        raise KeyError(f"{self.source}: no process named {name!r}")

    def replace_process(self, name: str, **changes: Any) -> LaunchConfig:
        """A copy with process ``name`` changed, e.g. ``replace_process("plant", args=(...))``."""
        self.process(name)
        procs = tuple(dataclasses.replace(p, **changes) if p.name == name else p
                      for p in self.processes)
        return dataclasses.replace(self, processes=procs)

    @property
    def hub(self) -> ProcessConfig | None:
        """The process that listens on the hub port, if any."""
        return next((p for p in self.processes if p.hub), None)


class _Parser:
    """Checks one launch description, building error messages that locate the field."""

    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir

    def fail(self, where: str, msg: str) -> LaunchConfigError:
        return LaunchConfigError(f"{self.source}: {where}: {msg}")

    def table(self, value: Any, where: str, allowed: set[str]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(where, f"must be a table, not {type(value).__name__}")
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise self.fail(where, f"unknown key {unknown[0]!r} (allowed: "
                            f"{', '.join(sorted(allowed))})")
        return value

    def get(self, t: Mapping[str, Any], key: str, where: str, kind: type | tuple[type, ...],
            default: Any) -> Any:
        if key not in t:
            return default
        value = t[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        accepted = (*kinds, int) if float in kinds else kinds  # `grace_period = 5` is fine
        # bool is an int in Python; a TOML `true` is never a number here.
        ok = isinstance(value, accepted) and (bool in kinds or not isinstance(value, bool))
        if not ok:
            names = " or ".join(k.__name__ for k in kinds)
            raise self.fail(f"{where}.{key}", f"must be {names}, not {value!r}")
        return float(value) if float in kinds and not isinstance(value, bool) else value

    def strings(self, t: Mapping[str, Any], key: str, where: str) -> tuple[str, ...]:
        value = t.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.fail(f"{where}.{key}", f"must be a list of strings, not {value!r}")
        return tuple(value)

    def path(self, value: str | None) -> Path | None:
        if value is None:
            return None
        p = Path(value).expanduser()
        return p if p.is_absolute() else self.base_dir / p

    def launch(self, data: Mapping[str, Any]) -> LaunchConfig:
        self.table(data, "top level", {"launch", "network", "process"})
        lt = self.table(data.get("launch", {}), "[launch]", _LAUNCH_KEYS)
        grace = self.get(lt, "grace_period", "[launch]", float, 5.0)
        if grace < 0:
            raise self.fail("[launch].grace_period", f"must be >= 0, not {grace}")
        duration = self.get(lt, "duration", "[launch]", float, None)
        if duration is not None and duration <= 0:
            raise self.fail("[launch].duration", f"must be > 0, not {duration}")
        network = self.network(data.get("network", {}))
        raw = data.get("process")
        if raw is None:
            raise self.fail("[[process]]", "missing: a launch file needs at least one process")
        if not isinstance(raw, list) or not raw:
            raise self.fail("[[process]]", "must be a non-empty array of tables")
        procs = tuple(self.process(p, i, network) for i, p in enumerate(raw))
        self.check_all(procs)
        return LaunchConfig(processes=procs, network=network, grace_period=grace,
                            duration=duration, source=self.source)

    def network(self, value: Any) -> NetworkConfig:
        t = self.table(value, "[network]", _NETWORK_KEYS)
        mode = self.get(t, "mode", "[network]", str, "peer")
        if mode not in NETWORK_MODES:
            raise self.fail("[network].mode", f"must be one of {', '.join(NETWORK_MODES)}, "
                            f"not {mode!r}")
        port = self.get(t, "hub_port", "[network]", int, 7447)
        if not 0 <= port <= 65535:
            raise self.fail("[network].hub_port", f"must be 0..65535, not {port}")
        return NetworkConfig(
            mode=mode, host=self.get(t, "host", "[network]", str, "127.0.0.1"), hub_port=port,
            zenoh_config=self.path(self.get(t, "zenoh_config", "[network]", str, None)),
            root=self.get(t, "root", "[network]", str, None),
            robot=self.get(t, "robot", "[network]", str, None),
        )

    def process(self, value: Any, index: int, network: NetworkConfig) -> ProcessConfig:
        label = f"process[{index}]"
        if isinstance(value, Mapping) and isinstance(value.get("name"), str):
            label = f"process[{index}] ({value['name']!r})"
        t = self.table(value, label, _PROCESS_KEYS)
        if "name" not in t:
            raise self.fail(label, "missing required key 'name'")
        name = self.get(t, "name", label, str, None)
        if not _NAME.match(name) or name == LAUNCHER_LABEL:
            raise self.fail(f"{label}.name", "must be 1-40 letters, digits, '_', '-', '.' "
                            f"(and not {LAUNCHER_LABEL!r}), not {name!r}")
        command = self.get(t, "command", label, str, None)
        argv = self.strings(t, "argv", label)
        if (command is None) == (not argv):
            raise self.fail(label, "needs exactly one of 'command' (a musclenet subcommand) "
                            "or 'argv' (a program and its arguments)")
        if command is not None:
            self.check_command(command, f"{label}.command")
        restart = self.get(t, "restart", label, str, "never")
        if restart not in RESTART_POLICIES:
            raise self.fail(f"{label}.restart", f"must be one of "
                            f"{', '.join(RESTART_POLICIES)}, not {restart!r}")
        max_restarts = self.get(t, "max_restarts", label, int, 3)
        backoff = self.get(t, "restart_backoff", label, float, 0.5)
        ready_timeout = self.get(t, "ready_timeout", label, float, 30.0)
        for key, v in (("max_restarts", max_restarts), ("restart_backoff", backoff),
                       ("ready_timeout", ready_timeout)):
            if v < 0:
                raise self.fail(f"{label}.{key}", f"must be >= 0, not {v}")
        wait_ready = self.get(t, "wait_ready", label, str, None)
        if wait_ready == "":
            raise self.fail(f"{label}.wait_ready", "must not be empty")
        mode = self.get(t, "mode", label, str, None)
        if mode is not None and mode not in ("peer", "client", "router"):
            raise self.fail(f"{label}.mode", f"must be peer, client or router, not {mode!r}")
        env = self.get(t, "env", label, dict, {})
        if not all(isinstance(v, str) for v in env.values()):
            raise self.fail(f"{label}.env", "values must be strings")
        main = self.get(t, "main", label, bool, False)
        return ProcessConfig(
            name=name, command=command, argv=argv, args=self.strings(t, "args", label),
            hub=self.get(t, "hub", label, bool, False), main=main,
            required=self.get(t, "required", label, bool, True) or main,
            restart=restart, max_restarts=max_restarts, restart_backoff=backoff,
            wait_ready=wait_ready, ready_timeout=ready_timeout,
            network=self.get(t, "network", label, bool, command is not None), mode=mode,
            env=dict(env), cwd=self.path(self.get(t, "cwd", label, str, None)),
        )

    def check_command(self, command: str, where: str) -> None:
        if command not in SUBCOMMANDS:
            known = ", ".join(sorted(SUBCOMMANDS)) or "none"
            raise self.fail(where, f"unknown musclenet command {command!r} (known: {known}); "
                            f"use 'argv' for other programs")
        if command == "launch":
            raise self.fail(where, "a launch cannot start another 'launch'")

    def check_all(self, procs: tuple[ProcessConfig, ...]) -> None:
        seen: set[str] = set()
        for i, p in enumerate(procs):
            if p.name in seen:
                raise self.fail(f"process[{i}].name", f"duplicate process name {p.name!r}")
            seen.add(p.name)
        for key in ("hub", "main"):
            marked = [p.name for p in procs if getattr(p, key)]
            if len(marked) > 1:
                raise self.fail(f"{key} = true", f"at most one process may set it, found "
                                f"{', '.join(marked)}")


def python_executable() -> str:
    """The interpreter that runs ``command`` processes (and replaces ``{python}`` in argv)."""
    return sys.executable
