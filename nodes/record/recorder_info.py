"""The recorder's questions to the network: the plant's PlantInfo, then the limbs' ReflexParams."""
from __future__ import annotations

import queue
import threading
from typing import Any

import zenoh

from musclenet.protocol import codec, keys
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import PlantInfo, ReflexParams


class InfoFetcher(threading.Thread):
    """Ask the plant's ``info`` queryable until it answers, then the limbs' ``params``."""

    def __init__(self, session: zenoh.Session, root: str, robot: str, stop: threading.Event) -> None:
        super().__init__(name="recorder-info", daemon=True)
        self.session, self.root, self.robot, self.stop = session, root, robot, stop
        self.out: queue.Queue[PlantInfo | ReflexParams | str] = queue.Queue()

    def _get(self, selector: str, expect: type[Any]) -> list[Any]:
        found = []
        for reply in self.session.get(selector, timeout=1.0):
            if reply.ok is None:
                continue
            try:
                found.append(codec.decode(reply.ok.payload.to_bytes(), expect))
            except ProtocolError as exc:
                self.out.put(f"bad reply on {reply.ok.key_expr}: {exc}")
        return found

    def run(self) -> None:
        info_key = keys.key(self.root, self.robot, keys.PLANT, keys.INFO)
        try:
            while not self.stop.is_set():
                infos = self._get(info_key, PlantInfo)
                if infos:
                    self.out.put(infos[0])
                    break
                self.stop.wait(0.5)
            for _ in range(3):  # limbs may start after the plant: a few tries, then live updates
                if self.stop.is_set():
                    return
                params = self._get(f"{self.root}/{self.robot}/*/{keys.PARAMS}", ReflexParams)
                for p in params:
                    self.out.put(p)
                if params:
                    return
                self.stop.wait(1.0)
        except zenoh.ZError as exc:  # the session closed under us at shutdown
            if not self.stop.is_set():
                self.out.put(f"info query failed: {exc}")
