"""A UDP relay between the autopilot emulator and the app that a test can cut, to drop the link mid-transfer.

The emulator sends to ``emulator_port`` (its ``--port``); the relay passes what it hears on to the app's
``app_port`` from a socket of its own, and the app's answers back to the emulator.  ``cut_on(pred)`` cuts
both directions as soon as ``pred`` is true of a message the app sends (parsed with pymavlink), for
``seconds`` wall seconds; everything on 127.0.0.1.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


class UdpRelay:
    def __init__(self, emulator_port: int, app_port: int) -> None:
        self.app_addr = ("127.0.0.1", app_port)
        self.from_emulator = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_emulator.bind(("127.0.0.1", emulator_port))
        self.to_app = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_app.bind(("127.0.0.1", 0))
        self.emulator_addr: tuple[str, int] | None = None
        self._parser = mav.MAVLink(None)
        self._parser.robust_parsing = True
        self._pred = None
        self._cut_s = 0.0
        self.cut_until = 0.0
        self.cut_at: float | None = None     # monotonic time of the cut, once it happened
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="udp-relay")
        self._thread.start()

    def cut_on(self, pred, seconds: float) -> None:
        self._pred, self._cut_s = pred, seconds

    def cut(self) -> bool:
        return time.monotonic() < self.cut_until

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.from_emulator, self.to_app], [], [], 0.1)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.from_emulator:
                    self.emulator_addr = addr
                    target, out = self.app_addr, self.to_app
                else:
                    if self._pred is not None and self.cut_at is None:
                        for m in self._parser.parse_buffer(data) or []:
                            if self._pred(m):
                                self.cut_at = time.monotonic()
                                self.cut_until = self.cut_at + self._cut_s
                    target, out = self.emulator_addr, self.from_emulator
                if self.cut() or target is None:
                    self.dropped += 1
                    continue
                out.sendto(data, target)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.from_emulator.close()
        self.to_app.close()
