"""A simulated camera that follows any MAVLink vehicle: the sky of a chosen world seen from a real SITL.

``soarguide run`` against PX4 or ArduPilot SITL needs frames of a sky that
the SITL aircraft flies under.  This listens to the vehicle's own telemetry
on a MAVLink link of its own (pymavlink; a second SITL output, never the
app's link), places the world's clouds around the vehicle's home
(HOME_POSITION, or its first position when none is sent), and renders the
forward camera from the latest position (GLOBAL_POSITION_INT: lat, lon,
relative altitude) and attitude (ATTITUDE: roll, pitch, yaw) on the same
frame link as ``sim-vehicle`` (``soarguide.framelink``).  The frames carry
their capture time on CLOCK_MONOTONIC, which the app matches to its own
telemetry; frames are served only while the telemetry is fresh.

It asks for the streams it needs, both ways a firmware takes them:
SET_MESSAGE_INTERVAL (PX4, ArduPilot) and REQUEST_DATA_STREAM (ArduPilot's
SRn_ groups, which a second output starts with at their defaults).
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from soarguide.geo import GeoOrigin  # noqa: E402
from soarguide.sim.world import World  # noqa: E402
from soarguide.sim.camera import SimCamera, serve_frames  # noqa: E402

log = logging.getLogger("soarguide.follow_camera")

TELEMETRY_STALE_S = 2.0     # wall seconds: older telemetry means no frame (the app's pose would not match)
STREAM_HZ = 10.0            # position and attitude rate asked for
HOME_WAIT_S = 5.0           # wall seconds to wait for HOME_POSITION before the first position is home


@dataclass
class FollowedPose:
    north_m: float = math.nan
    east_m: float = math.nan
    alt_m: float = math.nan          # above home
    heading_deg: float = math.nan
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    t: float = -math.inf             # CLOCK_MONOTONIC of the newest position

    def fresh(self) -> bool:
        return math.isfinite(self.north_m) and time.monotonic() - self.t <= TELEMETRY_STALE_S


class FollowCamera:
    """Telemetry in (``poll``), frames out (``serve``)."""

    def __init__(self, world: World, mavlink_url: str, frame_port: int, frame_hz: float = 4.0) -> None:
        self.camera = SimCamera(world)
        self.frame_port = frame_port
        self.frame_hz = frame_hz
        self.conn = mavutil.mavlink_connection(mavlink_url, source_system=255, source_component=191,
                                               dialect="ardupilotmega")
        self.home: GeoOrigin | None = None
        self.pose = FollowedPose()
        self._first_position: tuple[float, float, float, float] | None = None   # lat, lon, amsl, wall t
        self._asked = False
        self.frames = 0

    def _ask_for_streams(self, target_system: int, target_component: int) -> None:
        m = self.conn.mav
        for msg_id in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_ATTITUDE):
            m.command_long_send(target_system, target_component, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                msg_id, 1e6 / STREAM_HZ, 0, 0, 0, 0, 0)
        m.command_long_send(target_system, target_component, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                            mav.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        for stream in (mav.MAV_DATA_STREAM_POSITION, mav.MAV_DATA_STREAM_EXTRA1):
            m.request_data_stream_send(target_system, target_component, stream, int(STREAM_HZ), 1)

    def handle(self, msg) -> None:
        """One message from the vehicle (only its autopilot, component 1)."""
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and not self._asked:
            self._ask_for_streams(msg.get_srcSystem(), 1)
            self._asked = True
        elif kind == "HOME_POSITION":
            home = GeoOrigin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
            if self.home != home:
                log.info("event=follow_home home=%s", home)
            self.home = home
        elif kind == "GLOBAL_POSITION_INT":
            lat, lon = msg.lat / 1e7, msg.lon / 1e7
            if self.home is None:
                if self._first_position is None:
                    self._first_position = (lat, lon, msg.alt / 1000.0 - msg.relative_alt / 1000.0, time.monotonic())
                elif time.monotonic() - self._first_position[3] > HOME_WAIT_S:
                    self.home = GeoOrigin(*self._first_position[:3])
                    log.warning("event=follow_home_fallback note='no HOME_POSITION: the first position is home'")
            if self.home is None:
                return
            p = self.pose
            p.north_m, p.east_m = self.home.to_local(lat, lon)
            p.alt_m = msg.relative_alt / 1000.0
            if msg.hdg != 65535:
                p.heading_deg = msg.hdg / 100.0
            p.t = time.monotonic()
        elif kind == "ATTITUDE":
            self.pose.roll_deg, self.pose.pitch_deg = math.degrees(msg.roll), math.degrees(msg.pitch)
            if not math.isfinite(self.pose.heading_deg):
                self.pose.heading_deg = math.degrees(msg.yaw) % 360.0

    def poll(self) -> int:
        """Read what has arrived (non-blocking); how many messages."""
        n = 0
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return n
            if msg.get_type() != "BAD_DATA":
                self.handle(msg)
            n += 1

    async def telemetry_loop(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            self.poll()
            await asyncio.sleep(0.01)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        def shot():
            p = self.pose
            if not (p.fresh() and math.isfinite(p.heading_deg)):
                return None    # no trusted pose: no frame (the app's pose would not match it)
            self.frames += 1
            return ((p.north_m, p.east_m, p.alt_m, p.heading_deg, p.pitch_deg, p.roll_deg),
                    {"north_m": round(p.north_m, 1), "east_m": round(p.east_m, 1), "alt_m": round(p.alt_m, 1)})
        await serve_frames(writer, self.camera, shot, 1.0 / self.frame_hz)

    async def run(self, stop: asyncio.Event, on_ready=None) -> None:
        server = await asyncio.start_server(self._serve, "127.0.0.1", self.frame_port)
        if on_ready is not None:
            on_ready()
        try:
            await self.telemetry_loop(stop)
        finally:
            server.close()
            self.conn.close()
