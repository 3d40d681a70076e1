"""A ground station for tests: pymavlink on the simulator's GCS link (udpin on 127.0.0.1).

It records every HEARTBEAT (mode sequence), STATUSTEXT and COMMAND_ACK in a
background thread, and runs the mission protocol as a GCS does.
"""

from __future__ import annotations

import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


class GroundStation:
    def __init__(self, port: int, source_system: int = 255) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=source_system,
                                               source_component=190, dialect="ardupilotmega")
        self.heartbeats: list = []
        self.modes: list[str] = []
        self.texts: list[str] = []
        self.messages: dict[str, list] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            with self._lock:
                self.messages.setdefault(msg.get_type(), []).append((time.monotonic(), msg))
                if msg.get_type() == "HEARTBEAT":
                    self.heartbeats.append(msg)
                    name = mavutil.mode_string_v10(msg)
                    if not self.modes or self.modes[-1] != name:
                        self.modes.append(name)
                elif msg.get_type() == "STATUSTEXT":
                    self.texts.append(msg.text)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()

    # ----------------------------------------------------------- waiting
    def wait(self, kind: str, timeout: float = 5.0, since: float = 0.0, cond=lambda m: True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for t, m in self.messages.get(kind, []):
                    if t >= since and cond(m):
                        return m
            time.sleep(0.02)
        return None

    def wait_heartbeat(self, timeout: float = 10.0):
        m = self.wait("HEARTBEAT", timeout)
        if m is not None:
            self.conn.target_system, self.conn.target_component = 1, 1
        return m

    def count(self, kind: str) -> int:
        with self._lock:
            return len(self.messages.get(kind, []))

    def request(self, send, kind: str, cond=lambda m: True, timeout: float = 3.0):
        t = time.monotonic()
        send()
        return self.wait(kind, timeout, since=t, cond=cond)

    # ----------------------------------------------------------- commands
    def command_long(self, command: int, *params: float, timeout: float = 3.0):
        p = list(params) + [0.0] * (7 - len(params))
        return self.request(lambda: self.conn.mav.command_long_send(1, 1, command, 0, *p), "COMMAND_ACK",
                            lambda m: m.command == command, timeout)

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0,
                    timeout: float = 3.0):
        return self.request(lambda: self.conn.mav.command_int_send(1, 1, frame, command, 0, 0, p1, p2, p3, p4,
                                                                    x, y, z), "COMMAND_ACK",
                            lambda m: m.command == command, timeout)

    def set_mode(self, name: str):
        """DO_SET_MODE as pymavlink/MAVProxy send it for this vehicle's firmware."""
        mapping = self.conn.mode_mapping()
        t = time.monotonic()
        mode = mapping[name]
        self.conn.set_mode(*mode) if isinstance(mode, tuple) else self.conn.set_mode(mode)
        return self.wait("COMMAND_ACK", 3.0, since=t)

    # ----------------------------------------------------------- missions
    def download_mission(self, timeout: float = 5.0) -> list:
        count = self.request(lambda: self.conn.mav.mission_request_list_send(1, 1, 0), "MISSION_COUNT",
                             timeout=timeout)
        assert count is not None, "no MISSION_COUNT"
        items = []
        for seq in range(count.count):
            item = self.request(lambda s=seq: self.conn.mav.mission_request_int_send(1, 1, s, 0), "MISSION_ITEM_INT",
                                lambda m, s=seq: m.seq == s, timeout)
            assert item is not None, f"no MISSION_ITEM_INT {seq}"
            items.append(item)
        self.conn.mav.mission_ack_send(1, 1, mav.MAV_MISSION_ACCEPTED, 0)
        return items

    def download_mission_retrying(self, attempts: int = 3) -> list:
        """A download that starts again when the mission changes under it (a GCS does the same)."""
        for n in range(attempts):
            try:
                return self.download_mission()
            except AssertionError:
                if n == attempts - 1:
                    raise
        return []

    def wait_request(self, seq: int, timeout: float, since: float):
        """The autopilot's request for item ``seq``, as MISSION_REQUEST_INT or MISSION_REQUEST (ArduPilot
        always sends the latter; PX4 the former once the peer has used an *_INT message)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    for t, m in self.messages.get(kind, []):
                        if t >= since and m.seq == seq:
                            return m
            time.sleep(0.02)
        return None

    def upload_mission(self, items: list[tuple], timeout: float = 5.0, mission_type: int = 0) -> int:
        """``items``: (frame, command, p1, p2, p3, p4, x, y, z) each; returns the MISSION_ACK type.
        ``mission_type``: 0 the mission, 1 the fence."""
        t = time.monotonic()
        self.conn.mav.mission_count_send(1, 1, len(items), mission_type)
        for seq in range(len(items)):
            req = self.wait_request(seq, timeout, since=t)   # ArduPilot asks with the plain MISSION_REQUEST
            if req is None:
                ack = self.wait("MISSION_ACK", 0.1, since=t)
                return ack.type if ack is not None else -1
            frame, command, p1, p2, p3, p4, x, y, z = items[seq]
            self.conn.mav.mission_item_int_send(1, 1, seq, frame, command, 0, 1, p1, p2, p3, p4, x, y, z,
                                                mission_type)
        ack = self.wait("MISSION_ACK", timeout, since=t)
        return ack.type if ack is not None else -1


def item_tuple(m) -> tuple:
    """A downloaded item in a form that compares exactly (current left out: it is state, not content)."""
    return (m.seq, m.frame, m.command, m.autocontinue, round(m.param1, 6), round(m.param2, 6), round(m.param3, 6),
            round(m.param4, 6) if m.param4 == m.param4 else "nan", m.x, m.y, round(m.z, 3))
