"""The command line the launcher gives each process: its argv and network flags."""
from __future__ import annotations

from musclenet.nodes.launch.config import NetworkConfig, ProcessConfig, python_executable
from musclenet.protocol.runtime.children import NODE_MODULE


def network_flags(proc: ProcessConfig, net: NetworkConfig, hub: str | None) -> list[str]:
    """The --mode/--listen/--connect/... flags the launcher gives a musclenet process.

    ``hub`` is the hub endpoint (``tcp/127.0.0.1:7447``) or None when no process is the hub.
    """
    if not proc.network:
        return []
    if proc.mode is not None:
        mode = proc.mode
    elif proc.command == "router" or (net.mode == "client" and proc.hub):
        mode = "router"
    else:
        mode = net.mode
    flags = ["--mode", mode]
    if hub is not None:
        if proc.hub:
            flags += ["--listen", hub]
        else:
            if mode != "client":  # peers/routers listen too, so gossip forms direct links
                flags += ["--listen", f"tcp/{net.host}:0"]
            flags += ["--connect", hub]
    if net.zenoh_config is not None:
        flags += ["--zenoh-config", str(net.zenoh_config)]
    if net.root is not None:
        flags += ["--root", net.root]
    if net.robot is not None:
        flags += ["--robot", net.robot]
    return flags


def build_argv(proc: ProcessConfig, net: NetworkConfig, hub: str | None,
               hub_port: int) -> list[str]:
    """The full command line of a process, with ``{python}``, ``{hub}``, ``{hub_port}`` and
    ``{name}`` replaced in ``argv`` and ``args``."""
    subs = {"{python}": python_executable(), "{hub}": hub or "", "{hub_port}": str(hub_port),
            "{name}": proc.name}

    def sub(arg: str) -> str:
        for token, value in subs.items():
            arg = arg.replace(token, value)
        return arg

    if proc.command is not None:
        head = [python_executable(), "-m", NODE_MODULE, proc.command]
    else:
        head = [sub(a) for a in proc.argv]
    return head + network_flags(proc, net, hub) + [sub(a) for a in proc.args]
