"""make_config: the defaults musclenet adds to Zenoh's, and a config file's choices winning."""
from __future__ import annotations

import json
from pathlib import Path

from musclenet.protocol.session import REAL_TIME_TX_QUEUE, NetworkOptions, make_config

QUEUE = "transport/link/tx/queue/size/real_time"


def _get(config, key: str):
    return json.loads(config.get_json(key))


def test_defaults_loopback_no_multicast_bigger_real_time_queue() -> None:
    c = make_config(NetworkOptions())
    assert _get(c, "scouting/multicast/enabled") is False
    assert all("127.0.0.1" in e for e in _get(c, "listen/endpoints"))
    assert _get(c, QUEUE) == REAL_TIME_TX_QUEUE > 2


def test_a_config_file_keeps_its_queue_size(tmp_path: Path) -> None:
    f = tmp_path / "zenoh.json5"
    f.write_text('{ transport: { link: { tx: { queue: { size: { real_time: 4 } } } } } }')
    assert _get(make_config(NetworkOptions(config_file=f)), QUEUE) == 4
    g = tmp_path / "plain.json5"
    g.write_text("{ mode: 'peer' }")
    assert _get(make_config(NetworkOptions(config_file=g)), QUEUE) == REAL_TIME_TX_QUEUE
