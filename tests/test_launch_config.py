"""Launch-file validation and the command lines the launcher builds."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from launch_helpers import PY, write_launch

from musclenet.nodes.launch.argv import network_flags
from musclenet.nodes.launch.config import LaunchConfig, LaunchConfigError, NetworkConfig, ProcessConfig
from musclenet.nodes.launch.supervisor import Supervisor

GOOD = '''
[launch]
grace_period = 2
[network]
mode = "peer"
hub_port = 7447
zenoh_config = "zenoh/peer.json5"
[[process]]
name = "router"
command = "router"
hub = true
[[process]]
name = "tool"
argv = ["{python}", "-m", "tool", "--connect", "{hub}"]
args = ["--port", "{hub_port}"]
restart = "on-failure"
max_restarts = 1
env = { X = "1" }
main = true
'''


def error_of(tmp_path: Path, text: str) -> str:
    with pytest.raises(LaunchConfigError) as e:
        LaunchConfig.from_file(write_launch(tmp_path, text))
    return str(e.value)


def test_good_file_parses(tmp_path: Path) -> None:
    cfg = LaunchConfig.from_file(write_launch(tmp_path, GOOD))
    assert [p.name for p in cfg.processes] == ["router", "tool"]
    assert cfg.grace_period == 2.0 and cfg.hub is cfg.processes[0]
    assert cfg.network.zenoh_config == tmp_path / "zenoh/peer.json5"  # relative to the file
    tool = cfg.process("tool")
    assert tool.main and tool.required and not tool.network and tool.env == {"X": "1"}
    changed = cfg.replace_process("tool", args=("--x",))
    assert changed.process("tool").args == ("--x",) and cfg.process("tool").args != ("--x",)


@pytest.mark.parametrize("text, expected", [
    ('[[process]]\nname = "a"\nargv = ["x"]\nargz = []\n', "process[0] ('a'): unknown key 'argz'"),
    ('[[process]]\nargv = ["x"]\n', "process[0]: missing required key 'name'"),
    ('[[process]]\nname = "a"\n', "needs exactly one of 'command'"),
    ('[[process]]\nname = "a"\nargv = ["x"]\ncommand = "router"\n', "needs exactly one of"),
    ('[[process]]\nname = "a"\nargv = ["x"]\n[[process]]\nname = "a"\nargv = ["y"]\n',
     "process[1].name: duplicate process name 'a'"),
    ('[[process]]\nname = "a"\nargv = ["x"]\nrestart = "sometimes"\n',
     "process[0] ('a').restart: must be one of never, on-failure, always, not 'sometimes'"),
    ('[[process]]\nname = "a"\nargv = ["x"]\nmax_restarts = "3"\n', "max_restarts: must be int"),
    ('[[process]]\nname = "a"\nargv = ["x"]\nmax_restarts = -1\n', "max_restarts: must be >= 0"),
    ('[[process]]\nname = "a"\ncommand = "plnat"\n', "unknown musclenet command 'plnat'"),
    ('[[process]]\nname = "a b"\nargv = ["x"]\n', "name: must be"),
    ('[[process]]\nname = "launch"\nargv = ["x"]\n', "name: must be"),
    ('[network]\nmode = "mesh"\n[[process]]\nname = "a"\nargv = ["x"]\n', "[network].mode"),
    ('[network]\nhub_port = 70000\n[[process]]\nname = "a"\nargv = ["x"]\n', "hub_port"),
    ('[network]\nport = 1\n[[process]]\nname = "a"\nargv = ["x"]\n', "[network]: unknown key 'port'"),
    ('[launch]\ngrace_period = true\n[[process]]\nname = "a"\nargv = ["x"]\n', "must be float"),
    ('[[process]]\nname = "a"\nargv = ["x"]\nhub = true\n[[process]]\nname = "b"\n'
     'argv = ["x"]\nhub = true\n', "hub = true: at most one process"),
    ('[launch]\n', "missing: a launch file needs at least one process"),
    ('[[proces]]\nname = "a"\n', "top level: unknown key 'proces'"),
    ('[[process]\n', "not valid TOML"),
])
def test_invalid_files_name_file_and_field(tmp_path: Path, text: str, expected: str) -> None:
    message = error_of(tmp_path, text)
    assert message.startswith(str(tmp_path / "launch.toml") + ": ")
    assert expected in message


def test_cli_exits_2_on_invalid_file(tmp_path: Path) -> None:
    path = write_launch(tmp_path, '[[process]]\nname = "a"\nargv = ["x"]\nrestart = "maybe"\n')
    r = subprocess.run([PY, "-m", "musclenet.nodes.cli", "launch", str(path)],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert f"{path}: process[0] ('a').restart" in r.stderr
    r = subprocess.run([PY, "-m", "musclenet.nodes.cli", "launch", str(tmp_path / "nope.toml")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "launch file not found" in r.stderr


def test_network_flags_peer_and_client() -> None:
    hub = "tcp/127.0.0.1:7500"
    peer = NetworkConfig(mode="peer")
    assert network_flags(ProcessConfig("p", command="router", hub=True), peer, hub) == [
        "--mode", "router", "--listen", hub]
    node = ProcessConfig("n", command="limb")
    assert network_flags(node, peer, hub) == [
        "--mode", "peer", "--listen", "tcp/127.0.0.1:0", "--connect", hub]
    client = NetworkConfig(mode="client", root="lab", robot="r2")
    assert network_flags(ProcessConfig("h", command="plant", hub=True), client, hub)[:2] == [
        "--mode", "router"]
    assert network_flags(node, client, hub) == [
        "--mode", "client", "--connect", hub, "--root", "lab", "--robot", "r2"]
    assert network_flags(ProcessConfig("x", argv=("x",), network=False), peer, hub) == []


def test_port_override_and_placeholders(tmp_path: Path) -> None:
    cfg = LaunchConfig.from_file(write_launch(tmp_path, GOOD))
    sup = Supervisor(cfg, port=7611, handle_signals=False)
    argv = {c.proc.name: c.argv for c in sup.children}
    assert argv["router"][-4:] == ["--listen", "tcp/127.0.0.1:7611", "--zenoh-config",
                                   str(tmp_path / "zenoh/peer.json5")]
    assert argv["tool"] == [PY, "-m", "tool", "--connect", "tcp/127.0.0.1:7611", "--port", "7611"]
    assert Supervisor(cfg, port=0, handle_signals=False).port > 0  # picked a free one
