"""A node that stops on purpose says so before its liveliness token goes.

On a clean exit (no exception: a stop signal, ``--duration``, the main job done) a node
publishes ``NodeEvent(kind="node_stopping", level="info")`` on its ``events`` key, waits
``GOODBYE_S`` for it to reach the others, then undeclares its token (``NodeRuntime.__exit__``).
Whoever then sees the token go logs the departure at INFO: WARN and ERROR stay for what went
wrong (a node that crashed, was killed, or froze says nothing, and its departure is a WARN).

``GoodbyeWatch`` remembers which nodes said goodbye; the plant (``controllers.py``) and the
limbs use it. The recorder reads the same events from its own subscription (``rerun_log.py``).
"""
from __future__ import annotations

import contextlib
import threading
from typing import TYPE_CHECKING

import zenoh

from musclenet.protocol import keys
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import NodeEvent
from musclenet.protocol.runtime.inbox import Received, decode_received

if TYPE_CHECKING:
    from musclenet.protocol.runtime.transport import Transport

GOODBYE = "node_stopping"
#: how long a stopping node waits between its goodbye and undeclaring its token: the token's
#: removal travels as a declaration, which may overtake a data message still queued
GOODBYE_S = 0.05


class GoodbyeWatch:
    """The ``{kind}/{name}`` of every node that said goodbye (and has not come back since)."""

    def __init__(self, transport: Transport, root: str, robot: str) -> None:
        self._lock = threading.Lock()
        self._said: set[str] = set()
        self._sub = transport.subscribe(f"{root}/{robot}/*/{keys.EVENTS}", self._on_rx)

    def _on_rx(self, rx: Received) -> None:
        try:
            msg = decode_received(rx, NodeEvent)
        except ProtocolError:
            return  # the nodes that consume events count malformed ones; this only listens
        if msg.kind == GOODBYE:
            with self._lock:
                self._said.add(msg.node)

    def said_goodbye(self, node: str) -> bool:
        """Whether ``node`` ("limb/left_arm") announced its stop."""
        with self._lock:
            return node in self._said

    def forget(self, node: str) -> None:
        """``node`` is up again: a later departure needs a new goodbye."""
        with self._lock:
            self._said.discard(node)

    def undeclare(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._sub.undeclare()
