"""The MAVLink side of the emulator: links, streams and message handlers over pymavlink.

One ``Link`` per UDP peer (the companion computer's port, and optionally a
ground station's), each with its own stream intervals and mission transfer,
as the firmware keeps per channel.  Stream rates are in simulated seconds
(ArduPilot SITL schedules in simulated time under SIM_SPEEDUP), capped at
``MAX_WALL_HZ`` messages of one kind per wall second so that a high speed-up
cannot flood the links.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from soarguide.sim.emulator import personality as P
from soarguide.sim.emulator.flight import FlightCore
from soarguide.sim.emulator.mission import (GLOBAL_FRAMES, RELATIVE_FRAMES, MissionItem, Upload, ardupilot_download_form,
                                        ardupilot_stored, check_params_ardupilot)

log = logging.getLogger("soarguide.sim.emulator")
MAX_WALL_HZ = 50.0
FENCE = mav.MAV_MISSION_TYPE_FENCE
# MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION, _CIRCLE_INCLUSION / _EXCLUSION (and RETURN_POINT)
FENCE_COMMANDS = {5000, 5001, 5002, 5003, 5004}
HEARTBEAT_HZ = 1.0
# MissionItemProtocol::update: wp_recv_timeout_ms = 1000 + the link's stream slowdown (0 on a clear link)
ARDUPILOT_ITEM_REREQUEST_S = 1.0
# mavlink_mission.h MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT (250000 us): MavlinkMissionManager::send asks again
# for the item it waits for every 250 ms until the transfer times out
PX4_ITEM_REREQUEST_S = 0.25
A = mav  # MAVLink constants

# Messages the emulator can produce, by id (for SET_MESSAGE_INTERVAL and REQUEST_MESSAGE).
MSG_IDS = {mav.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS", mav.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
           mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT", mav.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
           mav.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD", mav.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
           mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
           mav.MAVLINK_MSG_ID_MISSION_CURRENT: "MISSION_CURRENT", mav.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
           mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION", mav.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
           mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: "POSITION_TARGET_GLOBAL_INT"}
ACTION_MESSAGES = {"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MISSION_COUNT", "MISSION_SET_CURRENT",
                   "MISSION_CLEAR_ALL", "MISSION_ITEM_INT", "MISSION_ITEM", "SET_POSITION_TARGET_GLOBAL_INT"}
SENSORS = (A.MAV_SYS_STATUS_SENSOR_3D_GYRO | A.MAV_SYS_STATUS_SENSOR_3D_ACCEL | A.MAV_SYS_STATUS_SENSOR_3D_MAG
           | A.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | A.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
           | A.MAV_SYS_STATUS_SENSOR_GPS | A.MAV_SYS_STATUS_AHRS)


@dataclass
class Link:
    name: str
    conn: mavutil.mavfile
    intervals: dict[str, float]             # seconds of simulated time; absent or <= 0: not streamed
    next_due: dict[str, float] = field(default_factory=dict)
    last_wall: dict[str, float] = field(default_factory=dict)
    upload: Upload | None = None
    int_mode: bool = False                  # PX4 mavlink_mission.cpp _int_mode: set by the peer's *_INT messages
    last_upload_count: int = 0              # the last completed upload's item count (PX4 acks a repeated last item)
    received: int = 0
    # (monotonic wall time, message type, command) of what changes the vehicle: commands, modes, missions
    actions: list = field(default_factory=list)


class AutopilotEmulator:
    def __init__(self, core: FlightCore, links: list[tuple[str, str]], clock) -> None:
        """``links``: (name, pymavlink address such as ``udpout:127.0.0.1:14540``); ``clock()``: simulated
        seconds since boot."""
        self.core = core
        self.pers = core.pers
        self.clock = clock
        self.links: list[Link] = []
        for name, address in links:
            conn = mavutil.mavlink_connection(address, source_system=1, source_component=1, dialect="ardupilotmega")
            conn.mav.srcSystem, conn.mav.srcComponent = 1, mav.MAV_COMP_ID_AUTOPILOT1
            self.links.append(Link(name, conn, {k: 1.0 / v for k, v in self.pers.default_streams.items() if v > 0}))
        self.commands_received = 0
        self.fence: list[MissionItem] = []   # the fence mission (type 1): polygons and circles
        self.commands_acked = 0
        self.mode_sequence: list[str] = []
        self._home_sent_for: tuple | None = None

    # ------------------------------------------------------------- helpers
    def boot_ms(self) -> int:
        return int(self.clock() * 1000) & 0xFFFFFFFF

    def _latlon(self) -> tuple[int, int]:
        lat, lon = self.core.home.to_global(self.core.s.north_m, self.core.s.east_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def _broadcast(self, fn_name: str, *args) -> None:
        for link in self.links:
            getattr(link.conn.mav, fn_name)(*args)

    # -------------------------------------------------------------- telemetry
    def heartbeat(self, link: Link) -> None:
        c = self.core
        m = c.mode_def
        base = A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.base_flags | (A.MAV_MODE_FLAG_SAFETY_ARMED if c.armed else 0)
        if self.pers.name == "ardupilot":
            status = A.MAV_STATE_ACTIVE if c.in_air else A.MAV_STATE_STANDBY   # Plane::is_flying()
        else:
            status = A.MAV_STATE_ACTIVE if c.armed else A.MAV_STATE_STANDBY    # PX4 HEARTBEAT.hpp
        link.conn.mav.heartbeat_send(A.MAV_TYPE_FIXED_WING, self.pers.autopilot, base, m.custom_mode, status)

    def send(self, link: Link, name: str) -> None:
        c, s, mv = self.core, self.core.s, link.conn.mav
        lat, lon = self._latlon()
        amsl = c.home.alt_amsl_m + s.alt_m
        h = math.radians(s.heading_deg)
        vn, ve = s.speed_mps * math.cos(h), s.speed_mps * math.sin(h)
        if name == "SYS_STATUS":
            mv.sys_status_send(SENSORS, SENSORS, SENSORS, 250, 12600, -1, 80, 0, 0, 0, 0, 0, 0)
        elif name == "GPS_RAW_INT":
            mv.gps_raw_int_send(int(self.clock() * 1e6), 3, lat, lon, int(amsl * 1000), 121, 200,
                                int(math.hypot(vn, ve) * 100), int(s.heading_deg * 100) % 36000, 12)
        elif name == "GLOBAL_POSITION_INT":
            mv.global_position_int_send(self.boot_ms(), lat, lon, int(amsl * 1000), int(s.alt_m * 1000),
                                        int(vn * 100), int(ve * 100), int(-s.climb_mps * 100),
                                        int(s.heading_deg * 100) % 36000)
        elif name == "ATTITUDE":
            mv.attitude_send(self.boot_ms(), math.radians(s.roll_deg), math.radians(s.pitch_deg),
                             math.radians(((s.heading_deg + 180.0) % 360.0) - 180.0), 0.0, 0.0, 0.0)
        elif name == "VFR_HUD":
            # ArduPlane GCS_MAVLINK_Plane::vfr_hud_climbrate: the soaring controller's variometer (netto) when
            # soaring is active, else the barometric climb rate; PX4 VFR_HUD.hpp: -vz.
            climb = c.netto_filtered if (self.pers.soaring and c.soaring_enabled()) else s.climb_mps
            mv.vfr_hud_send(s.speed_mps, math.hypot(vn, ve), int(s.heading_deg) % 360,
                            100 if c.motor_on else 0, amsl, climb)
        elif name == "HOME_POSITION":
            hl, ho = int(round(c.home.lat_deg * 1e7)), int(round(c.home.lon_deg * 1e7))
            mv.home_position_send(hl, ho, int(c.home.alt_amsl_m * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                  int(self.clock() * 1e6))
        elif name == "EXTENDED_SYS_STATE":
            mv.extended_sys_state_send(A.MAV_VTOL_STATE_UNDEFINED,
                                       A.MAV_LANDED_STATE_IN_AIR if c.in_air else A.MAV_LANDED_STATE_ON_GROUND)
        elif name == "MISSION_CURRENT":
            ms = c.mission
            state = (A.MISSION_STATE_NO_MISSION if ms.count() <= ms.first_seq else
                     A.MISSION_STATE_COMPLETE if c.mission_finished else
                     A.MISSION_STATE_ACTIVE if c.mode_def.nav == P.NAV_MISSION else A.MISSION_STATE_PAUSED)
            # ArduPilot's total leaves out home (GCS_MAVLINK::send_mission_current: num_commands() - 1, seen
            # against its SITL); PX4's counts every item.
            total = ms.count() - 1 if ms.home_item_zero else ms.count()
            mv.mission_current_send(ms.current, max(0, total), state, int(c.mode_def.nav == P.NAV_MISSION))
        elif name == "BATTERY_STATUS":
            mv.battery_status_send(0, A.MAV_BATTERY_FUNCTION_ALL, A.MAV_BATTERY_TYPE_LIPO, 32767,
                                   [12600] + [65535] * 9, -1, -1, -1, 80)
        elif name == "WIND":
            # ArduPlane GCS_MAVLINK_Plane::send_wind: direction the wind comes FROM, degrees(atan2f(-wind.y,
            # -wind.x)), not wrapped; speed = |wind|; speed_z = wind.z (0: EKF2/3 estimate no vertical wind).
            wn, we = c.physics.wind_ne_mps
            mv.wind_send(math.degrees(math.atan2(-we, -wn)), math.hypot(wn, we), 0.0)
        elif name == "WIND_COV":
            # PX4 WIND_COV.hpp: wind_x/y = the wind topic's windspeed_north/east (the air's velocity), wind_z 0,
            # var_horiz = variance_north + variance_east, var_vert 0, wind_alt AMSL, accuracies 0.
            wn, we = c.physics.wind_ne_mps
            mv.wind_cov_send(int(self.clock() * 1e6), wn, we, 0.0, 0.05, 0.0, amsl, 0.0, 0.0)
        elif name == "AUTOPILOT_VERSION":
            mv.autopilot_version_send(self.pers.capabilities, self.pers.flight_sw_version, 0, 0, 0,
                                      [0] * 8, [0] * 8, [0] * 8, 0x1209 if self.pers.name == "ardupilot" else 0x26AC,
                                      0x5741 if self.pers.name == "ardupilot" else 0x0011, 0x534F4152)
        elif name == "POSITION_TARGET_GLOBAL_INT":
            # Where the position controller is going: the loiter / reposition point in Hold, GUIDED and
            # LOITER, the current waypoint in a mission (PX4 streams/POSITION_TARGET_GLOBAL_INT.hpp from the
            # position setpoint triplet; ArduPlane GCS_MAVLINK_Plane::send_position_target_global_int from
            # next_WP_loc).  A person's "Go here" or Hold moves it without changing the mode.
            n_e = c.target_point()
            if n_e is None:
                return
            tl, tn = c.home.to_global(*n_e)
            mv.position_target_global_int_send(self.boot_ms(), A.MAV_FRAME_GLOBAL_INT, 0xFF8, int(round(tl * 1e7)),
                                               int(round(tn * 1e7)), amsl, 0, 0, 0, 0, 0, 0, 0, 0)
        elif name == "HEARTBEAT":
            self.heartbeat(link)

    def stream(self, now_sim: float) -> None:
        wall = time.monotonic()
        for link in self.links:
            for name, interval in [("HEARTBEAT", 1.0 / HEARTBEAT_HZ), *link.intervals.items()]:
                if interval <= 0:
                    continue
                due = link.next_due.get(name, 0.0)
                if now_sim < due or wall - link.last_wall.get(name, 0.0) < 1.0 / MAX_WALL_HZ:
                    continue
                link.next_due[name] = max(due + interval, now_sim)
                link.last_wall[name] = wall
                self.send(link, name)
        c = self.core
        while c.statustexts:
            sev, text = c.statustexts.pop(0)
            self._broadcast("statustext_send", sev, text.encode()[:50])
        while c.reached:
            seq = c.reached.pop(0)
            self._broadcast("mission_item_reached_send", seq)
        if c.mode != (self.mode_sequence[-1] if self.mode_sequence else None):
            self.mode_sequence.append(c.mode)
            for link in self.links:   # both firmwares send a heartbeat promptly on a mode change
                self.heartbeat(link)

    # ---------------------------------------------------------------- receive
    def poll(self) -> int:
        n = 0
        for link in self.links:
            for _ in range(200):
                try:
                    msg = link.conn.recv_match(blocking=False)
                except (ConnectionError, OSError):
                    break
                if msg is None:
                    break
                n += 1
                link.received += 1
                try:
                    self.handle(link, msg)
                except Exception as exc:   # one bad message must not stop the autopilot
                    log.error("emulator: %s from %s not handled: %r", msg.get_type(), link.name, exc)
            if link.upload is not None and link.upload.stale(self.pers.mission_upload_timeout_s):
                self._upload_timed_out(link)
            elif (link.upload is not None and time.monotonic() - link.upload.last_request >
                  (ARDUPILOT_ITEM_REREQUEST_S if self.pers.name == "ardupilot" else PX4_ITEM_REREQUEST_S)):
                # MissionItemProtocol::update: "resend request if we haven't gotten one"; PX4
                # MavlinkMissionManager::send: "try to request item again after timeout"
                self._request_item(link, link.upload, link.upload.next_seq())
        return n

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 1)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, 1) and tc in (0, 1)

    def handle(self, link: Link, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or not self._for_us(msg):
            return
        if kind in ACTION_MESSAGES:
            link.actions.append((round(time.monotonic(), 3), kind, getattr(msg, "command", None)))
        handler = getattr(self, f"on_{kind.lower()}", None)
        if handler is not None:
            handler(link, msg)

    # -- parameters (GCS_Param.cpp / mavlink_parameters.cpp)
    def _param_value(self, p) -> tuple:
        t = self.core.params
        return (p.name.encode(), t.encode(p), p.type, len(t), t.index(p.name))

    def on_param_request_list(self, link: Link, msg) -> None:
        t = self.core.params
        for i in range(len(t)):
            link.conn.mav.param_value_send(*self._param_value(t.by_index(i)))

    def on_param_request_read(self, link: Link, msg) -> None:
        t = self.core.params
        p = t.by_index(msg.param_index) if msg.param_index >= 0 else t.lookup(msg.param_id)
        if p is not None:   # both firmwares stay silent about a name they do not have
            link.conn.mav.param_value_send(*self._param_value(p))

    def on_param_set(self, link: Link, msg) -> None:
        t = self.core.params
        p = t.lookup(msg.param_id)
        if p is None:
            return
        value = t.decode(p, msg.param_value)
        if value is None:
            return
        t.set(p.name, value)
        self._broadcast("param_value_send", *self._param_value(p))   # the new value goes out on every link

    # -- missions
    def _upload_timed_out(self, link: Link) -> None:
        """An abandoned transfer.  ArduPilot (MissionItemProtocol::update): no item for upload_timeout_ms, then
        "Mission upload timeout" and MISSION_ACK OPERATION_CANCELLED on the uploading link.  PX4
        (MavlinkMissionManager::send): "Operation timeout" and back to idle, with no MISSION_ACK; the old
        mission stays active (the partial items went to the dataman's inactive slot)."""
        up = link.upload
        link.upload = None
        if up is not None and self.pers.name == "ardupilot":
            self.core.text(A.MAV_SEVERITY_WARNING, "Mission upload timeout")
            link.conn.mav.mission_ack_send(up.sysid, up.compid, A.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
        elif up is not None:
            self.core.text(A.MAV_SEVERITY_CRITICAL, "Operation timeout")

    def _receiving(self, mtype: int) -> Link | None:
        """ArduPilot's link with an upload of this mission type in progress, if any.  One MissionItemProtocol
        per type serves every link, and "the GCS uploading a set of items has a mutex over the mission"
        (MissionItemProtocol.h): while it receives, downloads, the item count and other uploads are refused.
        PX4 keeps a transfer per link (one MavlinkMissionManager per MAVLink instance): None."""
        if self.pers.name != "ardupilot":
            return None
        return next((lk for lk in self.links if lk.upload is not None and lk.upload.mission_type == mtype), None)

    def on_mission_request_list(self, link: Link, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if self._receiving(mtype) is not None:
            # MissionItemProtocol::handle_mission_request_list: "someone is uploading a mission; reject fetching
            # of points until done or timeout" (whichever link asks, the uploader's own included)
            self._ack(link, msg, A.MAV_MISSION_DENIED, mtype)
            return
        count = self.core.mission.count() if mtype == 0 else len(self.fence) if mtype == FENCE else 0
        link.conn.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), count, mtype)

    def _send_item(self, link: Link, msg, legacy: bool) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype == FENCE:
            item = self.fence[msg.seq] if 0 <= msg.seq < len(self.fence) else None
        else:
            item = self.core.mission.item(msg.seq) if mtype == 0 else None
        if item is None:
            link.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), A.MAV_MISSION_INVALID_SEQUENCE,
                                           getattr(msg, "mission_type", 0))
            return
        if mtype == FENCE:
            current = 0
        elif self.pers.name == "ardupilot":
            item = ardupilot_download_form(item, self.core.mission.current)
            current = item.current
        else:
            current = int(item.seq == self.core.mission.current)
        if legacy:
            link.conn.mav.mission_item_send(msg.get_srcSystem(), msg.get_srcComponent(), item.seq, item.frame,
                                            item.command, current, item.autocontinue, item.param1, item.param2,
                                            item.param3, item.param4, item.x / 1e7, item.y / 1e7, item.z,
                                            item.mission_type)
        else:
            link.conn.mav.mission_item_int_send(msg.get_srcSystem(), msg.get_srcComponent(), item.seq, item.frame,
                                                item.command, current, item.autocontinue, item.param1, item.param2,
                                                item.param3, item.param4, item.x, item.y, item.z, item.mission_type)

    def on_mission_request_int(self, link: Link, msg) -> None:
        link.int_mode = True
        if self._receiving(getattr(msg, "mission_type", 0)) is not None:
            # MissionItemProtocol::handle_mission_request_int: DENIED while receiving (the legacy
            # MISSION_REQUEST has no such check in handle_mission_request, and is answered)
            self._ack(link, msg, A.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0))
            return
        self._send_item(link, msg, legacy=False)

    def on_mission_request(self, link: Link, msg) -> None:
        self._send_item(link, msg, legacy=True)

    def _ack(self, link: Link, msg, result: int, mission_type: int = 0) -> None:
        link.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type)

    def on_mission_count(self, link: Link, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        # PX4 checks its transfer state before anything else in the message (a fence clear included)
        if self.pers.name == "px4" and self._px4_count_refused(link, msg):
            return
        if mtype not in (0, FENCE):
            self._ack(link, msg, A.MAV_MISSION_UNSUPPORTED, mtype)   # rally points are not emulated
            return
        if mtype == FENCE and msg.count == 0:
            self.fence = []
            self._ack(link, msg, A.MAV_MISSION_ACCEPTED, mtype)
            return
        busy = self._receiving(mtype)
        if busy is not None and (busy.upload.sysid, busy.upload.compid) != (msg.get_srcSystem(), msg.get_srcComponent()):
            # MissionItemProtocol::handle_mission_count: "someone is already uploading a mission.  If we are
            # receiving from someone then we will allow them to restart - otherwise we deny."
            self._ack(link, msg, A.MAV_MISSION_DENIED, mtype)
            return
        if busy is not None:
            busy.upload = None     # the same sender starts again
        if msg.count == 0:
            self.core.mission.clear()
            self._ack(link, msg, A.MAV_MISSION_ACCEPTED)
            return
        link.upload = Upload(msg.count, mtype, [], msg.get_srcSystem(), msg.get_srcComponent(), time.monotonic())
        if self.pers.name == "ardupilot" and mtype == 0:
            self.core.mission.truncate(msg.count)   # at once, before any item (see mission.py)
        self._request_item(link, link.upload, 0)

    def _px4_count_refused(self, link: Link, msg) -> bool:
        """PX4's MISSION_COUNT rules while a transfer runs (mavlink_mission.cpp handle_mission_count), True when
        it is answered here: on this link's upload, another sender gets MAV_MISSION_ERROR; the uploader itself,
        before item 0, has its request for item 0 sent again (the count is not applied: "looks like our
        MISSION_REQUEST was lost"), and after it gets "WPM: REJ. CMD: Busy" and MAV_MISSION_ERROR, the
        upload going on.  An upload on another link (``_transfer_in_progress``, shared by every MAVLink
        instance) refuses this one with MAV_MISSION_ERROR."""
        up = link.upload
        if up is not None:
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (up.sysid, up.compid):
                self._ack(link, msg, A.MAV_MISSION_ERROR, getattr(msg, "mission_type", 0))
            elif up.next_seq() == 0:
                self._request_item(link, up, 0)
            else:
                self.core.text(A.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
                link.conn.mav.mission_ack_send(up.sysid, up.compid, A.MAV_MISSION_ERROR, up.mission_type)
            return True
        if any(other.upload is not None for other in self.links if other is not link):
            self._ack(link, msg, A.MAV_MISSION_ERROR, getattr(msg, "mission_type", 0))
            return True
        return False

    def _request_item(self, link: Link, up: Upload, seq: int) -> None:
        """Ask for item ``seq``: ArduPilot always with the plain MISSION_REQUEST
        (MissionItemProtocol::queued_request_send), PX4 with MISSION_REQUEST_INT only once the peer has
        used an *_INT message (mavlink_mission.cpp ``_int_mode``); a peer must answer either."""
        if self.pers.name == "px4" and link.int_mode:
            link.conn.mav.mission_request_int_send(up.sysid, up.compid, seq, up.mission_type)
        else:
            link.conn.mav.mission_request_send(up.sysid, up.compid, seq, up.mission_type)
        up.last_request = time.monotonic()

    def on_mission_item_int(self, link: Link, msg) -> None:
        if msg.current == 2:
            self._guided_item(link, msg)
            return
        if msg.get_type() == "MISSION_ITEM_INT":
            link.int_mode = True
        if self.pers.name == "ardupilot":
            uploader = self._ardupilot_item_link(link, msg)
            if uploader is None:
                return
            link = uploader
        up = link.upload
        if up is None:
            # PX4 outside a transfer (ArduPilot's cases are _ardupilot_item_link's): handle_mission_item_both
            # answers MAV_MISSION_ERROR ("IGN MISSION_ITEM: No transfer"), and acks a repeat of the last item
            # of the upload it just finished (its ACK was lost).
            repeat = self.pers.name == "px4" and link.last_upload_count and msg.seq == link.last_upload_count - 1
            self._ack(link, msg, A.MAV_MISSION_ACCEPTED if repeat else A.MAV_MISSION_ERROR)
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (up.sysid, up.compid):
            # PX4 handle_mission_item_both (ArduPilot answered DENIED above): "REJ. MIS ITEM: partner id
            # mismatch", no MISSION_ACK, the upload unchanged
            self.core.text(A.MAV_SEVERITY_CRITICAL, "REJ. MIS ITEM: partner id mismatch")
            return
        if msg.seq != up.next_seq():
            # PX4 (ArduPilot answered INVALID_SEQUENCE above): "Item sequence not expected, ignore item"; the
            # 250 ms retry in the poll loop asks for the right one
            return
        item = MissionItem.from_msg(msg)
        if up.mission_type == FENCE:
            self._fence_item(link, msg, up, item)
            return
        result = self._check_item(item)
        if result != A.MAV_MISSION_ACCEPTED:
            link.upload = None
            self._ack(link, msg, result)
            return
        ap = self.pers.name == "ardupilot"
        if ap:
            item = ardupilot_stored(item)
            self.core.mission.write_item(msg.seq, item)   # into the live mission as it arrives
        up.received.append(item)
        up.last_activity = time.monotonic()
        if up.next_seq() < up.count:
            self._request_item(link, up, up.next_seq())
            return
        if ap:
            self.core.mission.upload_complete()
        else:   # PX4: the new mission replaces the old whole, at the item it flags current
            flagged = next((it.seq for it in up.received if it.current == 1), None)
            self.core.mission.replace_all(up.received, flagged)
        link.upload = None
        link.last_upload_count = up.count
        self._ack(link, msg, A.MAV_MISSION_ACCEPTED)

    on_mission_item = on_mission_item_int

    def _ardupilot_item_link(self, link: Link, msg) -> Link | None:
        """The link whose upload an item belongs to, or None when ArduPilot refuses it: GCS_Common.cpp
        handle_mission_item answers MAV_MISSION_ERROR when no upload of its type is in progress;
        MissionItemProtocol::handle_mission_item answers INVALID_SEQUENCE for an item other than the one it
        asked for, then DENIED for one from another sender than the uploader, both on the uploading link
        (``send_mission_ack(msg, ...)`` uses the protocol's own link) and with the upload left running."""
        mtype = getattr(msg, "mission_type", 0)
        uploader = self._receiving(mtype)
        if uploader is None:
            self._ack(link, msg, A.MAV_MISSION_ERROR, mtype)
            return None
        up = uploader.upload
        if msg.seq != up.next_seq():
            self._ack(uploader, msg, A.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return None
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (up.sysid, up.compid):
            self._ack(uploader, msg, A.MAV_MISSION_DENIED, mtype)
            return None
        return uploader

    def _fence_item(self, link: Link, msg, up: Upload, item: MissionItem) -> None:
        """A fence upload (mission type 1): polygon vertices and circles, kept whole once the last item is
        in, on both firmwares (ArduPilot MissionItemProtocol_Fence builds the new fence in a buffer and
        writes it at the end; PX4 geofence.cpp reads the dataman fence slot after the transfer)."""
        if item.command not in FENCE_COMMANDS:
            link.upload = None
            self._ack(link, msg, A.MAV_MISSION_UNSUPPORTED, FENCE)
            return
        up.received.append(item)
        up.last_activity = time.monotonic()
        if up.next_seq() < up.count:
            self._request_item(link, up, up.next_seq())
            return
        self.fence = list(up.received)
        link.upload = None
        self._ack(link, msg, A.MAV_MISSION_ACCEPTED, FENCE)

    def _check_item(self, item: MissionItem) -> int:
        if item.is_nav() and item.command not in (mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,) and item.frame not in GLOBAL_FRAMES:
            return A.MAV_MISSION_UNSUPPORTED_FRAME
        if self.pers.name == "ardupilot":
            return check_params_ardupilot(item)
        return A.MAV_MISSION_ACCEPTED

    def _guided_item(self, link: Link, msg) -> None:
        """ArduPilot's guided MISSION_ITEM_INT (current = 2): GCS_Common.cpp handle_mission_item ->
        GCS_MAVLINK_Plane::handle_guided_request -> Mode::handle_guided_request, true only in GUIDED."""
        if self.pers.name != "ardupilot":
            self._ack(link, msg, A.MAV_MISSION_UNSUPPORTED)   # PX4 has no guided mission item
            return
        item = MissionItem.from_msg(msg)
        if self.core.mode != "GUIDED" or item.frame not in GLOBAL_FRAMES:
            self._ack(link, msg, A.MAV_MISSION_ERROR)
            return
        north, east = self.core.home.to_local(item.x / 1e7, item.y / 1e7)
        self.core.reposition(north, east, item.alt_amsl(self.core.home.alt_amsl_m), None)
        self._ack(link, msg, A.MAV_MISSION_ACCEPTED)

    def on_mission_clear_all(self, link: Link, msg) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if self._receiving(mtype) is not None:
            # MissionItemProtocol::handle_mission_clear_all: success only when not receiving
            self._ack(link, msg, A.MAV_MISSION_ERROR, mtype)
            return
        if mtype == 0 and self.pers.name == "ardupilot" and self.core.mode == "AUTO" and not self.core.mission_finished:
            # AP_Mission::clear: "if (_flags.state == MISSION_RUNNING) return false" -> MAV_MISSION_ERROR
            self._ack(link, msg, A.MAV_MISSION_ERROR, mtype)
            return
        if mtype == 0:
            self.core.mission.clear()
        self._ack(link, msg, A.MAV_MISSION_ACCEPTED, mtype)

    def on_mission_set_current(self, link: Link, msg) -> None:
        if not self.core.mission.set_current(msg.seq):
            self.core.text(A.MAV_SEVERITY_WARNING, f"Mission: set current {msg.seq} refused")
        self.core.mission_finished = False
        for lk in self.links:
            self.send(lk, "MISSION_CURRENT")

    # -- modes and commands
    def on_set_mode(self, link: Link, msg) -> None:
        if self.pers.name == "ardupilot":
            result = self._do_set_mode(msg.base_mode, msg.custom_mode)
        else:   # PX4's SET_MODE carries the whole custom_mode: main mode in byte 2, sub mode in byte 3
            result = self._do_set_mode(msg.base_mode, (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF)
        # ArduPilot acks SET_MODE with command = MAVLINK_MSG_ID_SET_MODE (GCS_Common.cpp handle_set_mode);
        # PX4 turns it into VEHICLE_CMD_DO_SET_MODE and acks that (mavlink_receiver.cpp handle_message_set_mode).
        command = mav.MAVLINK_MSG_ID_SET_MODE if self.pers.name == "ardupilot" else mav.MAV_CMD_DO_SET_MODE
        link.conn.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _do_set_mode(self, base_mode: float, custom: float, sub: float = 0.0) -> int:
        if not int(base_mode) & A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            # GCS_MAVLINK::_set_mode_common: DENIED without the custom flag; PX4 Commander maps the base
            # mode alone and answers ACCEPTED without a change when nothing maps (kept UNSUPPORTED here:
            # soarguide never sends that form)
            return A.MAV_RESULT_DENIED if self.pers.name == "ardupilot" else A.MAV_RESULT_UNSUPPORTED
        if self.pers.name == "ardupilot":
            mode = self.pers.mode_from_custom(int(custom))
            if mode is None:
                return A.MAV_RESULT_FAILED        # GCS_MAVLINK::_set_mode_common: set_mode() false
            return A.MAV_RESULT_ACCEPTED if self.core.set_mode(mode.name, "GCS command") else A.MAV_RESULT_FAILED
        mode = self.pers.mode_from_custom(P.px4_custom_mode(int(custom), int(sub) if int(custom) == 4 else 0))
        if mode is None:
            return A.MAV_RESULT_UNSUPPORTED
        ok = self.core.set_mode(mode.name, "GCS command")
        return A.MAV_RESULT_ACCEPTED if ok else A.MAV_RESULT_TEMPORARILY_REJECTED

    def on_command_long(self, link: Link, msg) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT   # ArduPilot's COMMAND_LONG -> COMMAND_INT conversion
        self._command(link, msg, msg.command, p, frame, is_int=False)

    def on_command_int(self, link: Link, msg) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self._command(link, msg, msg.command, p, msg.frame, is_int=True)

    def _command(self, link: Link, msg, command: int, p: list, frame: int, is_int: bool) -> None:
        self.commands_received += 1
        after = None
        result = A.MAV_RESULT_UNSUPPORTED
        c = self.core
        ap = self.pers.name == "ardupilot"
        if command == mav.MAV_CMD_DO_SET_MODE:
            result = self._do_set_mode(p[0], p[1], p[2])
        elif command == mav.MAV_CMD_DO_REPOSITION:
            # Real ArduPlane (4.7-dev SITL) answers a COMMAND_LONG DO_REPOSITION UNSUPPORTED: COMMAND_INT only.
            result = A.MAV_RESULT_UNSUPPORTED if ap and not is_int else self._reposition(p, frame, is_int)
        elif command == mav.MAV_CMD_DO_SET_MISSION_CURRENT and ap:
            # GCS_MAVLINK::handle_command_do_set_mission_current: param1 -1 or >= 0 (else DENIED), an invalid
            # index FAILED; AP_Mission::set_current_cmd maps 0 to 1.  PX4 leaves it unsupported here.
            # (is_valid_index: -1, cast to unsigned, and an index past the end are DENIED)
            if not p[0] >= 0 or not c.mission.set_current(int(p[0])):
                result = A.MAV_RESULT_DENIED
            else:
                c.mission_finished = False
                result = A.MAV_RESULT_ACCEPTED
                after = "MISSION_CURRENT"
        elif command == mav.MAV_CMD_MISSION_START:
            # ArduPlane/GCS_Mavlink.cpp: MISSION_START -> set_mode(AUTO), ACCEPTED; PX4 Commander: Mission,
            # DENIED ("Mission start denied! No valid mission") when there is none.
            if not ap and c.mission.count() == 0:
                result = A.MAV_RESULT_DENIED
            else:
                ok = c.set_mode("AUTO" if ap else "MISSION", "GCS command")
                result = A.MAV_RESULT_ACCEPTED if ok else A.MAV_RESULT_TEMPORARILY_REJECTED
        elif command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            c.set_mode("RTL", "GCS command")
            result = A.MAV_RESULT_ACCEPTED
        elif command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p)
        elif command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, int(p[0]), p[1])
        elif command in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                         mav.MAV_CMD_GET_HOME_POSITION):
            msg_id = {mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      mav.MAV_CMD_GET_HOME_POSITION: mav.MAVLINK_MSG_ID_HOME_POSITION}.get(command, int(p[0]))
            name = MSG_IDS.get(msg_id)
            result = A.MAV_RESULT_ACCEPTED if name else A.MAV_RESULT_FAILED
            after = name
        link.conn.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.commands_acked += 1
        if after:   # the reply follows its ACK, as both firmwares do
            self.send(link, after)

    def _reposition(self, p: list, frame: int, is_int: bool) -> int:
        c = self.core
        if is_int:
            lat, lon = p[4] / 1e7, p[5] / 1e7
        else:
            lat, lon = p[4], p[5]
        ap = self.pers.name == "ardupilot"
        change_mode = int(p[1]) & A.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE if math.isfinite(p[1]) else 0
        if ap:
            # ArduPlane GCS_MAVLINK_Plane::handle_command_int_do_reposition: bad lat/lon or frame -> DENIED;
            # only with CHANGE_MODE or already in GUIDED -> GUIDED and ACCEPTED, otherwise FAILED.
            if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
                return A.MAV_RESULT_DENIED
            if frame not in GLOBAL_FRAMES:
                return A.MAV_RESULT_DENIED
            if not (change_mode or c.mode == "GUIDED"):
                return A.MAV_RESULT_FAILED
            alt = p[6] + (c.home.alt_amsl_m if frame in RELATIVE_FRAMES else 0.0)
            c.set_mode("GUIDED", "reposition")
            c.reposition(*c.home.to_local(lat, lon), alt, p[2] if math.isfinite(p[2]) else None)
            return A.MAV_RESULT_ACCEPTED
        # PX4 main, Commander::handle_command (VEHICLE_CMD_DO_REPOSITION): without CHANGE_MODE, or with any
        # other flag bit, UNSUPPORTED (releases before 1.14 accepted it); with it, Hold via the user mode
        # intention, which disarmed is always allowed.  navigator_main.cpp takes the position only when
        # armed and (CHANGE_MODE or already in AUTO_LOITER), keeping the current one for a NaN (COMMAND_LONG)
        # or INT32_MAX (COMMAND_INT) lat/lon; it does so even for the flag-less command Commander refused.
        flags = int(p[1]) if math.isfinite(p[1]) else 0
        unset = (is_int and (p[4] == 0x7FFFFFFF or p[5] == 0x7FFFFFFF)) or not (math.isfinite(lat) and math.isfinite(lon))
        north, east = (c.s.north_m, c.s.east_m) if unset else c.home.to_local(lat, lon)
        result = A.MAV_RESULT_ACCEPTED
        if not change_mode or flags & ~A.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            result = A.MAV_RESULT_UNSUPPORTED
        elif not c.set_mode("LOITER", "reposition"):
            return A.MAV_RESULT_TEMPORARILY_REJECTED
        if c.armed and (change_mode or c.mode == "LOITER"):
            c.reposition(north, east, p[6] if math.isfinite(p[6]) else None, p[2] if math.isfinite(p[2]) else None)
        return result

    def _arm_disarm(self, p: list) -> int:
        c = self.core
        arm, forced = p[0] >= 0.5, int(p[1]) == 21196
        if arm:
            c.armed = True
            return A.MAV_RESULT_ACCEPTED
        if c.in_air and not forced:
            # AP_Arming_Plane::disarm refuses a GCS disarm while flying -> FAILED; PX4 Commander:
            # "Disarming denied: not landed" -> TEMPORARILY_REJECTED.
            return A.MAV_RESULT_FAILED if self.pers.name == "ardupilot" else A.MAV_RESULT_TEMPORARILY_REJECTED
        c.armed = False
        return A.MAV_RESULT_ACCEPTED

    def _set_interval(self, link: Link, msg_id: int, interval_us: float) -> int:
        name = MSG_IDS.get(msg_id)
        if name is None:   # ArduPilot set_message_interval: an id it cannot send -> DENIED
            return A.MAV_RESULT_DENIED if self.pers.name == "ardupilot" else A.MAV_RESULT_FAILED
        if name in ("AUTOPILOT_VERSION", "HEARTBEAT"):
            return A.MAV_RESULT_FAILED
        if interval_us < 0:
            link.intervals[name] = 0.0                       # -1: stop
        elif interval_us == 0:                               # 0: the firmware's default
            rate = self.pers.default_streams.get(name, 0.0)
            link.intervals[name] = 1.0 / rate if rate > 0 else 0.0
        else:
            link.intervals[name] = interval_us / 1e6
        link.next_due[name] = 0.0
        return A.MAV_RESULT_ACCEPTED

    def on_request_data_stream(self, link: Link, msg) -> None:
        """ArduPilot only (GCS_Common.cpp handle_request_data_stream); PX4 ignores the deprecated message."""
        if self.pers.name != "ardupilot":
            return
        groups = (self.pers.stream_groups.keys() if msg.req_stream_id == A.MAV_DATA_STREAM_ALL
                  else [msg.req_stream_id])
        for g in groups:
            for name in self.pers.stream_groups.get(g, []):
                rate = msg.req_message_rate if msg.start_stop else 0
                link.intervals[name] = 1.0 / rate if rate > 0 else 0.0
                link.next_due[name] = 0.0

    # ------------------------------------------------------------------- loop
    async def run(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            self.poll()
            self.stream(self.clock())
            await asyncio.sleep(0.004)

    def close(self) -> None:
        for link in self.links:
            try:
                link.conn.close()
            except Exception:  # pragma: no cover - best effort
                pass
