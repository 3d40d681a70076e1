"""The vehicle side over mavsdk 4.x: telemetry into one state, commands out.

One ``MavsdkVehicle`` per autopilot:

- ``connect()`` adds the connection URL (``udpin://0.0.0.0:14540`` for PX4
  SITL, ``udpin://0.0.0.0:14550`` for ArduPilot SITL, ``serial:///dev/ttyAMA0:921600``
  for a real link) and waits for the autopilot with a timeout;
- ``run_telemetry()`` runs one task per telemetry stream (``async for``) that
  updates ``VehicleState`` and, on every position/heading/attitude sample,
  appends a pose stamped with its arrival time on CLOCK_MONOTONIC, the same
  clock the frames' capture times use;
- the divert suits the autopilot (``divert_method``): on ArduPilot (ArduSoar's
  SOAR_* parameters present) ``reaim_mission()`` keeps the aircraft in AUTO,
  where ArduSoar works: it saves the mission, uploads it with a waypoint
  toward the cloud in front, sets that current; ``restore_mission()`` puts
  the original back.  On PX4 and generic autopilots ``reposition()``
  (DO_REPOSITION through ``action.goto_location``) diverts and
  ``resume_mission()`` (MISSION_START) hands back.  Every command retries a
  bounded number of times on timeout or denial and counts what was sent and
  acknowledged; a command given up leaves the mission as it was.
- ``read_soaring_params()`` reads SOAR_ALT_MIN/MAX/CUTOFF when present.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from soarguide.geo import GeoOrigin
from soarguide.pose import Pose, PoseHistory
from soarguide.vehicle import journal
from soarguide.vehicle.modes import MAV_MODE_FLAG_SAFETY_ARMED, firmware_mode, firmware_name

log = logging.getLogger("soarguide.vehicle")


LOG_REPEAT_S = 60.0   # a MAVSDK log line repeated within this many seconds is counted, not printed again


def silence_mavsdk_logs(level: int = 2) -> None:
    """Route MAVSDK's C++ log lines at ``level`` (2 = warnings) and above to the ``mavsdk`` logger, once each.

    MAVSDK repeats its connection warnings (``Connect error: Connection refused``, ``Sending message
    failed``) every second while nothing answers; the same text is printed again only after
    ``LOG_REPEAT_S`` seconds, with how many were held back, so soarguide's own line stays readable.
    """
    last_printed: dict[str, float] = {}
    held_back: dict[str, int] = {}
    try:
        from mavsdk.logging import log_subscribe

        def handler(lvl, message, _file, _line):
            if int(lvl) < level:
                return True
            now = time.monotonic()
            if now - last_printed.get(message, -math.inf) < LOG_REPEAT_S:
                held_back[message] = held_back.get(message, 0) + 1
                return True
            skipped = held_back.pop(message, 0)
            last_printed[message] = now
            logging.getLogger("mavsdk").warning(message + (f" (and {skipped} more like it)" if skipped else ""))
            return True
        log_subscribe(handler)
    except Exception:  # pragma: no cover - logging is cosmetic
        pass


# MAVSDK's deprecated URL schemes and what they mean: ``udp://`` listens (it was MAVSDK's listening form
# before ``udpin://``), ``tcp://`` connects (tried here: it logs ``Connect error: Connection refused`` when
# no server is up, so it is ``tcpout://``).  They are rewritten once, said in one line, instead of MAVSDK warning on each use.
DEPRECATED_SCHEMES = {"udp://": "udpin://", "tcp://": "tcpout://"}


DIVERT_ACCEPTANCE_M = 15.0  # ArduPilot divert waypoint's acceptance radius (NAV_WAYPOINT param2), m


def divert_item_fields(seq: int, lat_deg: float, lon_deg: float, alt_rel_m: float,
                       search_radius_m: float | None = None) -> tuple:
    """The MISSION_ITEM_INT fields (seq, frame, command, current, autocontinue, param1-4, x, y, z, mission type)
    of soarguide's ArduPilot divert, shared by MavsdkVehicle.reaim_mission and the Monte Carlo's command link.

    A waypoint with an acceptance radius (param2), so ArduPlane flies over the cloud estimate instead of
    turning for the next item up to WP_RADIUS short of it (commands_logic.cpp verify_nav_wp); or, for a
    search, one turn of NAV_LOITER_TURNS around the point (param1 turns, param3 radius, param4 0: exit from
    the centre), inside AUTO, so ArduSoar may still take a thermal met on the circle.  Frame 6:
    GLOBAL_RELATIVE_ALT_INT.
    """
    x, y = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
    if search_radius_m:
        return (seq, 6, 18, 1, 1, 1.0, 0.0, float(search_radius_m), 0.0, x, y, float(alt_rel_m), 0)
    return (seq, 6, 16, 1, 1, 0.0, DIVERT_ACCEPTANCE_M, 0.0, 0.0, x, y, float(alt_rel_m), 0)


def normalise_url(url: str) -> str:
    """``url`` with a deprecated MAVSDK scheme replaced by its current name (anything else unchanged)."""
    for old, new in DEPRECATED_SCHEMES.items():
        if url.startswith(old):
            fixed = new + url[len(old):]
            log.warning("event=vehicle_url url=%s note=%r", fixed,
                        f"{url} uses MAVSDK's deprecated {old} scheme; connecting as {fixed}")
            return fixed
    return url


COMMAND_TIMEOUT_S = 8.0   # wall seconds for one command (a mode, a current item, a reposition)
MISSION_TRANSFER_TIMEOUT_S = 30.0   # wall seconds for a whole mission upload or download: per item MAVSDK
                                    # waits and retries on its own, and a long mission on a 57600 baud
                                    # telemetry radio takes seconds
EFFECT_TIMEOUT_S = 5.0    # wall seconds for an accepted command's effect to show in the telemetry
HOME_WAIT_S = 10.0        # wall seconds to wait for HOME_POSITION before falling back to the first position
SOAR_REREAD_S = 30.0      # wall seconds between reads of SOAR_* on ArduPilot
# Outcomes worth another try; every other refusal (DENIED, UNSUPPORTED, INVALID_ARGUMENT, ...) is final.
RETRYABLE_RESULTS = {"BUSY", "TIMEOUT", "CONNECTION_ERROR", "NO_SYSTEM", "TEMPORARILY_REJECTED", "UNKNOWN"}


MAV_CMD_DO_REPOSITION = 192
MAV_FRAME_GLOBAL = 0                       # z AMSL, x/y in degE7 for COMMAND_INT
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
COMMAND_INT_SENDS = 3                      # a COMMAND_INT unanswered is sent again (UDP may drop it)
COMMAND_ACK_WAIT_S = 1.5                   # wall seconds for its COMMAND_ACK each time
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}


class CommandRefused(Exception):
    """A raw command's answer other than ACCEPTED; ``result.name`` as MAVSDK's own errors carry it."""

    def __init__(self, result_name: str) -> None:
        super().__init__(result_name)
        self.result = type("Result", (), {"name": result_name})()


class VehicleError(RuntimeError):
    """The autopilot could not be reached or refused a command."""


@dataclass
class VehicleState:
    connected: bool = False
    autopilot: str = "unknown"
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_rel_m: float = math.nan
    alt_amsl_m: float = math.nan
    heading_deg: float = math.nan
    roll_deg: float = math.nan
    pitch_deg: float = math.nan
    velocity_ned: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    climb_mps: float = math.nan
    airspeed_mps: float = math.nan
    throttle_pct: float = math.nan   # VFR_HUD throttle, 0-100: a running motor's climb is not lift (soarguide.lift)
    flight_mode: str = "UNKNOWN"
    armed: bool = False
    in_air: bool = False
    battery_pct: float = math.nan
    home: GeoOrigin | None = None
    last_update: float = 0.0
    samples_rejected: int = 0
    position_samples: int = 0
    soar_params: dict[str, float] = field(default_factory=dict)
    mission_current: int = 0
    fence_radius_m: float | None = None   # the autopilot's own circular fence, when enabled
    vario_mps: float = math.nan      # VFR_HUD climb: barometric (PX4) or ArduSoar's netto (ArduPlane)
    home_source: str = ""
    firmware: str = "generic"        # from the heartbeat: px4, ardupilot, generic
    firmware_mode: str = "UNKNOWN"   # the firmware's own mode name (soarguide.vehicle.modes)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["home"] = None if self.home is None else asdict(self.home)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class MavsdkVehicle:
    def __init__(self, url: str, connect_timeout_s: float = 10.0, command_retries: int = 3,
                 divert_method: str = "auto", time_scale: float = 1.0, journal_path: str | None = None) -> None:
        self.url = normalise_url(url)
        self.journal_path = os.path.expanduser(journal_path) if journal_path else None
        self._divert_method = divert_method
        self._original_mission: list | None = None   # the operator's mission as downloaded before the first edit
        self._original_current = 1                    # its current item then (original numbering)
        self._edit: list | None = None                # the mission as soarguide last uploaded it
        self._divert_at = 0                           # where the divert waypoint is in ``_edit``
        self._upload_incomplete = False               # an upload of soarguide's that may have stopped half way
        self.foreign_mission: str | None = None       # set when a person's newer mission is found on board
        self.journal_waiting: str | None = None       # why a journal's restore waits (flight phase)
        self.on_status_text: Any = None    # callable(severity_name, text), set by the app
        self.on_warning: Any = None        # callable(text): what the operator must see, set by the app
        self.connect_timeout_s = connect_timeout_s
        self.command_retries = command_retries
        self.state = VehicleState()
        # A position jump faster than 150 m/s of flight time is a glitch (a
        # sailplane does 15 to 40 m/s); in an accelerated simulation flight
        # time runs time_scale times faster than the wall clock the samples carry.
        self.poses = PoseHistory(maxlen=4000, max_gap_s=1.0, max_extrapolate_s=0.5, max_speed_mps=150.0 * time_scale)
        self.commands_sent = 0
        self.commands_acked = 0
        self.commands_failed = 0
        self.last_outcome = ""
        self._first_position_t = 0.0
        self._pending: asyncio.Future | None = None
        self._mavsdk: Any = None
        self._system: Any = None
        self._tasks: list[asyncio.Task] = []

    async def connect(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self._mavsdk = Mavsdk(cfg)
        try:
            await self._mavsdk.add_any_connection(self.url)
        except Exception as exc:
            raise VehicleError(f"cannot open MAVLink connection {self.url!r}: {exc}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=self.connect_timeout_s)
        if system is None:
            await self.close()
            raise VehicleError(f"no autopilot heard on {self.url} within {self.connect_timeout_s:.0f} s "
                               "(is the autopilot or sim-vehicle running and sending to this port?)")
        self._system = system
        try:
            self.state.autopilot = (await system.autopilot_type()).name
        except Exception:
            self.state.autopilot = "unknown"
        self.state.connected = True
        log.info("event=vehicle_connected url=%s autopilot=%s", self.url, self.state.autopilot)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._mavsdk is not None:
            try:
                await self._mavsdk.destroy()
            except Exception:  # pragma: no cover - best effort at shutdown
                pass
            self._mavsdk = None

    # ---------------------------------------------------------- telemetry
    def _add_pose(self) -> None:
        s = self.state
        if s.home is None and math.isfinite(s.lat_deg):
            # The frame of reference is the autopilot's home (HOME_POSITION, which MAVSDK requests).  Only an
            # autopilot that never sends one gets the first position heard as home, said in the log.
            self._first_position_t = self._first_position_t or time.monotonic()
            if time.monotonic() - self._first_position_t < HOME_WAIT_S:
                return
            s.home = GeoOrigin(s.lat_deg, s.lon_deg, s.alt_amsl_m - (s.alt_rel_m if math.isfinite(s.alt_rel_m) else 0))
            s.home_source = "first position heard (the autopilot sent no HOME_POSITION)"
            log.warning("event=home_fallback %s", s.home_source)
        if s.home is None or not math.isfinite(s.heading_deg):
            return
        north, east = s.home.to_local(s.lat_deg, s.lon_deg)
        pose = Pose(time.monotonic(), s.heading_deg % 360.0, s.pitch_deg if math.isfinite(s.pitch_deg) else 0.0,
                    s.roll_deg if math.isfinite(s.roll_deg) else 0.0, s.alt_rel_m, north, east)
        if not self.poses.add(pose):
            s.samples_rejected += 1

    def start_telemetry(self) -> None:
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        tel = TelemetryAsync(self._system)
        s = self.state

        async def position() -> None:
            async for p in tel.subscribe_position():
                if not (math.isfinite(p.latitude_deg) and math.isfinite(p.longitude_deg)):
                    s.samples_rejected += 1
                    continue
                s.lat_deg, s.lon_deg = p.latitude_deg, p.longitude_deg
                s.position_samples += 1
                s.alt_rel_m, s.alt_amsl_m = p.relative_altitude_m, p.absolute_altitude_m
                s.last_update = time.monotonic()
                self._add_pose()

        async def heading() -> None:
            async for h in tel.subscribe_heading():
                if math.isfinite(h.heading_deg):
                    s.heading_deg = h.heading_deg
                else:
                    s.samples_rejected += 1

        async def attitude() -> None:
            async for a in tel.subscribe_attitude_euler():
                s.roll_deg, s.pitch_deg = a.roll_deg, a.pitch_deg

        async def velocity() -> None:
            async for v in tel.subscribe_velocity_ned():
                s.velocity_ned = (v.north_m_s, v.east_m_s, v.down_m_s)
                # Lift detection uses the aircraft's own climb (GLOBAL_POSITION_INT vz), the same on both
                # firmwares: VFR_HUD's climb is barometric on PX4 but ArduSoar's netto variometer on
                # ArduPlane while soaring (GCS_MAVLINK_Plane::vfr_hud_climbrate).
                if math.isfinite(v.down_m_s):
                    s.climb_mps = -v.down_m_s

        async def hud() -> None:
            async for m in tel.subscribe_fixedwing_metrics():
                s.vario_mps, s.airspeed_mps = m.climb_rate_m_s, m.airspeed_m_s
                s.throttle_pct = m.throttle_percentage

        async def home() -> None:
            async for h in tel.subscribe_home():
                if not (math.isfinite(h.latitude_deg) and math.isfinite(h.longitude_deg)
                        and math.isfinite(h.absolute_altitude_m)):
                    continue
                new = GeoOrigin(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
                if s.home != new:
                    if s.home is not None:
                        log.warning("event=home_changed from=%s to=%s", s.home, new)
                    s.home, s.home_source = new, "autopilot HOME_POSITION"

        async def soaring_params() -> None:
            # SOAR_* may be changed in flight from a ground station: read them again now and then.
            while True:
                await asyncio.sleep(SOAR_REREAD_S)
                if s.firmware == "ardupilot":
                    await self.read_soaring_params()
                await self.read_fence()

        async def mode() -> None:
            async for m in tel.subscribe_flight_mode():
                s.flight_mode = getattr(m, "name", str(m))

        async def armed() -> None:
            async for a in tel.subscribe_armed():
                s.armed = bool(a)

        async def in_air() -> None:
            async for a in tel.subscribe_in_air():
                s.in_air = bool(a)

        async def battery() -> None:
            async for b in tel.subscribe_battery():
                s.battery_pct = b.remaining_percent

        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync

        async def mission_progress() -> None:
            # MISSION_CURRENT as the autopilot sends it: MissionRaw's progress stream mixes in reached items
            # and drifts from the firmware's own current item after a mission upload.
            async for m in MavlinkDirectAsync(self._system).subscribe_message("MISSION_CURRENT"):
                try:
                    s.mission_current = int(json.loads(m.fields_json)["seq"])
                except (ValueError, KeyError, TypeError):
                    s.samples_rejected += 1

        async def heartbeat() -> None:
            # The autopilot's own heartbeat: firmware, mode in its own words, armed (soarguide.vehicle.modes).
            async for m in MavlinkDirectAsync(self._system).subscribe_message("HEARTBEAT"):
                if m.component_id != 1:
                    continue
                try:
                    f = json.loads(m.fields_json)
                    s.firmware = firmware_name(int(f["autopilot"]))
                    s.firmware_mode = firmware_mode(int(f["autopilot"]), int(f["custom_mode"]))
                    s.armed = bool(int(f["base_mode"]) & MAV_MODE_FLAG_SAFETY_ARMED)
                except (ValueError, KeyError, TypeError):
                    s.samples_rejected += 1

        async def status_text() -> None:
            async for t in tel.subscribe_status_text():
                if self.on_status_text is not None:
                    self.on_status_text(getattr(t.type, "name", str(t.type)), t.text)

        async def rates() -> None:
            # Both firmwares stream position at 1 to 5 Hz by default (ArduPilot SRn_POSITION = 1, PX4
            # normal mode 5 Hz); the pose history matches frames to poses and needs them faster.
            for setter, hz in ((tel.set_rate_position, 10.0), (tel.set_rate_attitude_euler, 10.0),
                               (tel.set_rate_fixedwing_metrics, 4.0), (tel.set_rate_in_air, 1.0),
                               (tel.set_rate_velocity_ned, 10.0),
                               # ArduPilot sends HOME_POSITION only on request; a slow stream also shows a
                               # home that changes in flight.
                               (tel.set_rate_home, 0.5)):
                try:
                    await asyncio.wait_for(setter(hz), 3.0)
                except Exception as exc:   # a firmware that refuses keeps its own rates
                    log.warning("event=set_rate_failed rate=%s error=%r", setter.__name__, exc)
                    if setter == tel.set_rate_in_air and self.on_warning is not None:
                        # ArduPlane streams EXTENDED_SYS_STATE in no default group: without this request
                        # in_air stays unknown, and soarguide never gets permission to command.
                        self.on_warning(f"the autopilot refused the EXTENDED_SYS_STATE rate ({exc!r}): without "
                                        "it soarguide cannot tell that the aircraft is in the air and will not "
                                        "divert (set SRn_ / MAV_x_RATE so it is sent)")

        for coro in (position, heading, attitude, velocity, hud, home, mode, in_air, battery, mission_progress,
                     heartbeat, status_text, rates, soaring_params):
            self._tasks.append(asyncio.create_task(coro(), name=f"telemetry-{coro.__name__}"))

    async def read_fence(self) -> float | None:
        """The autopilot's circular fence radius around home, when it has one enabled (else None).

        ArduPilot (libraries/AC_Fence): FENCE_ENABLE, FENCE_TYPE bit 1 (circle), FENCE_RADIUS; PX4
        (geofence module): GF_MAX_HOR_DIST, 0 meaning none."""
        from mavsdk.asyncio.plugins.param import ParamAsync

        params = ParamAsync(self._system)
        radius: float | None = None
        firmware = self.state.firmware if self.state.firmware != "generic" else \
            {"PX4": "px4", "ARDUPILOT": "ardupilot"}.get(self.state.autopilot, "generic")
        try:
            if firmware == "ardupilot":
                enabled = await asyncio.wait_for(params.get_param_int("FENCE_ENABLE"), 3.0)
                kinds = await asyncio.wait_for(params.get_param_int("FENCE_TYPE"), 3.0)
                if enabled and kinds & 2:
                    radius = float(await asyncio.wait_for(params.get_param_float("FENCE_RADIUS"), 3.0))
            elif firmware == "px4":
                r = float(await asyncio.wait_for(params.get_param_float("GF_MAX_HOR_DIST"), 3.0))
                radius = r if r > 0 else None
        except Exception as exc:   # no fence parameters: the configured fence applies
            log.warning("event=fence_unread error=%r (the configured fence applies)", exc)
        self.state.fence_radius_m = radius
        return radius

    async def read_soaring_params(self) -> dict[str, float]:
        from mavsdk.asyncio.plugins.param import ParamAsync

        params = ParamAsync(self._system)
        out: dict[str, float] = {}
        if self.state.autopilot not in ("ARDUPILOT", "unknown"):
            # Only ArduPilot has ArduSoar; asking PX4 for SOAR_* gets no answer and costs retries.
            self.state.soar_params = out
            return out
        for name in ("SOAR_ALT_MIN", "SOAR_ALT_MAX", "SOAR_ALT_CUTOFF"):
            try:
                out[name] = float(await asyncio.wait_for(params.get_param_float(name), 3.0))
            except Exception:
                continue  # not an ArduSoar autopilot, or the parameter is absent
        if out:
            try:   # an AP_Int8: ask for it as an integer (a float read answers WRONG_TYPE)
                out["SOAR_ENABLE"] = float(await asyncio.wait_for(params.get_param_int("SOAR_ENABLE"), 3.0))
            except Exception:
                pass
        self.state.soar_params = out
        return out

    async def read_sim_speedup(self, name: str = "SIM_SPEEDUP", timeout_s: float = 2.0) -> float | None:
        """The simulator's speed-up (flight seconds per wall second), or None on a real aircraft.

        ArduPilot SITL publishes SIM_SPEEDUP, and so does soarguide's sim-vehicle for either personality; a
        real autopilot has no such parameter and does not answer.  Asked with one raw PARAM_REQUEST_READ
        (sent twice, 1 s apart, in case UDP drops it) rather than MAVSDK's param plugin, whose unanswered
        request retries five times with a warning each and cannot be cancelled.
        """
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage

        direct = MavlinkDirectAsync(self._system)

        async def answer() -> float:
            async for m in direct.subscribe_message("PARAM_VALUE"):
                try:
                    f = json.loads(m.fields_json)
                    if str(f["param_id"]).rstrip("\x00") == name:
                        return float(f["param_value"])
                except (ValueError, KeyError, TypeError):
                    continue
            raise VehicleError("telemetry ended")

        waiter = asyncio.ensure_future(answer())
        request = MavlinkMessage("PARAM_REQUEST_READ", 0, 0, 1, 1, json.dumps(
            {"target_system": 1, "target_component": 1, "param_id": name, "param_index": -1}))
        try:
            for _ in range(2):
                await direct.send_message(request)
                done, _pending = await asyncio.wait({waiter}, timeout=timeout_s / 2)
                if done:
                    value = waiter.result()
                    return value if math.isfinite(value) and value > 0 else None
            return None
        except Exception as exc:   # no answer path at all: treat as a real aircraft, say why in the log
            log.info("event=sim_speedup_unread error=%r", exc)
            return None
        finally:
            waiter.cancel()
            await asyncio.gather(waiter, return_exceptions=True)

    def set_time_scale(self, time_scale: float) -> None:
        """Flight seconds per wall second, once the simulator has said its speed-up."""
        self.poses.max_speed_mps = 150.0 * time_scale

    @property
    def has_mission_edit(self) -> bool:
        """True while the mission on the aircraft carries soarguide's divert waypoint."""
        return self._original_mission is not None

    @property
    def divert_method(self) -> str:
        """'mission' (ArduPilot: re-aim inside AUTO) or 'reposition' (PX4, generic)."""
        if self._divert_method != "auto":
            return self._divert_method
        return "mission" if self.state.soar_params else "reposition"

    # ----------------------------------------------------------- commands
    async def _command(self, name: str, call, timeout_s: float | None = None) -> bool:
        """One command as a transaction; True when the autopilot accepted it.

        - a refusal (DENIED, UNSUPPORTED, INVALID_ARGUMENT, FAILED, ...) is final: no retry;
        - BUSY / TIMEOUT / a lost link is retried ``command_retries`` times with a growing back-off;
        - a call that outlives COMMAND_TIMEOUT_S is not cancelled underneath (MAVSDK's C++ side would go on
          sending): it is left to finish, and no other command is sent until it has.
        """
        if self._pending is not None and not self._pending.done():
            try:
                await asyncio.wait_for(asyncio.shield(self._pending), COMMAND_TIMEOUT_S)
            except Exception:
                self.last_outcome = "busy: the previous command has not finished"
                log.warning("event=command_blocked command=%s reason=%r", name, self.last_outcome)
                return False
        timeout_s = COMMAND_TIMEOUT_S if timeout_s is None else timeout_s
        for attempt in range(1, self.command_retries + 1):
            self.commands_sent += 1
            task = asyncio.ensure_future(call())
            done, _ = await asyncio.wait({task}, timeout=timeout_s)
            if not done:
                self._pending = task
                # Its outcome is read by nobody now; retrieving it keeps asyncio from warning about it.
                task.add_done_callback(lambda t: t.exception() if not t.cancelled() else None)
                self.last_outcome = f"timed out after {timeout_s:.0f} s"
                log.warning("event=command_timeout command=%s attempt=%d", name, attempt)
                self.commands_failed += 1
                return False
            exc = task.exception()
            if exc is None:
                self.commands_acked += 1
                self.last_outcome = "accepted"
                log.info("event=command_acked command=%s attempt=%d", name, attempt)
                return True
            result = getattr(getattr(exc, "result", None), "name", None) or \
                getattr(getattr(getattr(exc, "_result", None), "result", None), "name", None) or type(exc).__name__
            if result not in RETRYABLE_RESULTS:
                self.commands_failed += 1
                self.last_outcome = f"refused: {result}"
                log.warning("event=command_refused command=%s result=%s (not retried)", name, result)
                return False
            log.warning("event=command_failed command=%s attempt=%d result=%s", name, attempt, result)
            await asyncio.sleep(0.5 * attempt)
        self.commands_failed += 1
        self.last_outcome = f"gave up after {self.command_retries} attempts"
        log.error("event=command_given_up command=%s retries=%d", name, self.command_retries)
        return False

    async def _effect(self, name: str, seen, what: str) -> bool:
        """After an accepted command, wait (EFFECT_TIMEOUT_S) for its effect in the telemetry."""
        deadline = time.monotonic() + EFFECT_TIMEOUT_S
        while time.monotonic() < deadline:
            if seen():
                return True
            await asyncio.sleep(0.05)
        self.last_outcome = f"accepted, but {what} (mode {self.state.firmware_mode}, item {self.state.mission_current})"
        log.warning("event=command_without_effect command=%s %s", name, self.last_outcome)
        return False

    async def _command_int(self, command: int, frame: int, params: tuple[float, float, float, float],
                           x: int, y: int, z: float) -> None:
        """One COMMAND_INT, answered by its COMMAND_ACK; raises ``CommandRefused`` (its ``result.name`` the
        MAV_RESULT, or TIMEOUT) unless ACCEPTED.  Sent through MAVSDK's raw MAVLink access because MAVSDK's
        ``action.goto_location`` is two commands (Hold, then DO_REPOSITION) where the firmware needs one."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage

        direct = MavlinkDirectAsync(self._system)

        async def ack() -> int:
            async for m in direct.subscribe_message("COMMAND_ACK"):
                try:
                    f = json.loads(m.fields_json)
                    if int(f["command"]) == command:
                        return int(f["result"])
                except (ValueError, KeyError, TypeError):
                    continue
            raise CommandRefused("CONNECTION_ERROR")

        fields = {"target_system": 1, "target_component": 1, "frame": frame, "command": command, "current": 0,
                  "autocontinue": 0, "param1": params[0], "param2": params[1], "param3": params[2],
                  "param4": params[3], "x": x, "y": y, "z": z}
        waiter = asyncio.ensure_future(ack())
        try:
            await asyncio.sleep(0)    # the subscription registers on its first iteration: before sending
            for _ in range(COMMAND_INT_SENDS):
                await direct.send_message(MavlinkMessage("COMMAND_INT", 0, 0, 1, 1, json.dumps(fields)))
                done, _pending = await asyncio.wait({waiter}, timeout=COMMAND_ACK_WAIT_S)
                if done:
                    result = waiter.result()
                    if result != 0:
                        raise CommandRefused(MAV_RESULT_NAMES.get(result, str(result)))
                    return
            raise CommandRefused("TIMEOUT")
        finally:
            waiter.cancel()
            await asyncio.gather(waiter, return_exceptions=True)

    async def reposition(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> bool:
        """DO_REPOSITION as one COMMAND_INT with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, so the firmware itself
        switches to its reposition mode (PX4 Commander: Hold; ArduPlane: GUIDED) with the target, or
        changes nothing when it refuses.  PX4 main answers a reposition without the flag UNSUPPORTED
        (Commander.cpp, VEHICLE_CMD_DO_REPOSITION); there is no separate mode command that could overwrite a
        mode a person chose a moment earlier, or leave the aircraft in Hold when the second command fails."""
        x, y = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        ok = await self._command("DO_REPOSITION", lambda: self._command_int(
            MAV_CMD_DO_REPOSITION, MAV_FRAME_GLOBAL, (-1.0, float(MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, 0.0),
            x, y, float(alt_amsl_m)))
        # Accepted is not done: the heartbeat must show the mode the reposition puts the aircraft in.
        return ok and await self._effect("DO_REPOSITION", lambda: self.state.firmware_mode in ("LOITER", "GUIDED"),
                                         "the vehicle did not switch to its reposition mode")

    def _is_ardupilot(self) -> bool:
        return self.state.firmware == "ardupilot" or self.divert_method == "mission"

    async def _download(self, mission: Any) -> list | None:
        """The mission on the aircraft as it is now, or None (said in the log) when it cannot be read."""
        try:
            return list(await asyncio.wait_for(mission.download_mission(), MISSION_TRANSFER_TIMEOUT_S))
        except Exception as exc:
            self.last_outcome = f"the mission on the aircraft could not be read ({exc!r})"
            log.warning("event=mission_download_failed error=%r", exc)
            return None

    def _not_ours(self, on_board: list) -> bool:
        """True when the mission on the aircraft is neither soarguide's edit nor, after an upload that may
        have stopped half way (ArduPilot writes items as they arrive), anything soarguide may still own: a
        person uploaded a new one (from a ground station), which soarguide never replaces."""
        if self._upload_incomplete:
            return False
        return not journal.same_items(on_board, self._edit or [], skip_home=self._is_ardupilot())

    def _someone_else_s(self, what: str) -> None:
        """The operator's newer mission is on the aircraft: forget soarguide's edit (the journal is kept
        aside), and say so; the app takes it as an operator override."""
        self.foreign_mission = (f"the mission on the aircraft was changed by someone else (not soarguide's "
                                f"edit): {what}")
        self.last_outcome = f"refused: {self.foreign_mission}"
        log.warning("event=mission_not_ours note=%r", self.foreign_mission)
        self._original_mission, self._edit, self._upload_incomplete = None, None, False
        if self.journal_path and os.path.exists(self.journal_path):
            os.replace(self.journal_path, f"{self.journal_path}.superseded")

    def _operator_item_now(self) -> int:
        """The operator's item the aircraft would be on now, in the original mission's numbering: the item
        it was on at the divert while the divert waypoint is still ahead, or the one after the divert it
        flies now (ArduPlane goes on through the operator's items once the divert waypoint is passed)."""
        c = self.state.mission_current
        if self._edit is not None and c > self._divert_at:
            return c - 1
        return self._original_current

    async def reaim_mission(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                            search_radius_m: float | None = None, may_fly: Any = None) -> bool:
        """ArduPilot: a waypoint toward the cloud inserted before the operator's current item, inside AUTO.

        ArduPilot keeps home as item 0 (AP_Mission), so the divert goes in at the operator's current item
        (at least 1), DO_JUMP targets at or after it move up by one, and it is made current by its own
        index (never 0, which ArduPilot maps to 1).  No mode command is sent: soarguide diverts only from
        AUTO (``vehicle.takeover_modes_ardupilot``), where making an item current is all a divert needs, so
        an RTL chosen by a person at any moment is never undone by a mode change of soarguide's.
        ``may_fly()`` (a ``Permission``) is asked again after the upload, right before the item is made
        current: the upload takes seconds, in which a person may take over.  The original mission and
        current item are kept for ``restore_mission``; the mission is downloaded before every edit, and
        one that is not soarguide's edit (a person uploaded a new route) is never replaced.
        """
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.plugins.mission_raw import MissionItem

        mission = MissionRawAsync(self._system)
        if self._original_mission is None and self.journal_path and journal.read(self.journal_path) is not None:
            # An earlier edit was never undone (see recover_journal): editing on top of it would lose the
            # operator's mission for good.
            self.last_outcome = f"refused: an earlier mission edit is not undone ({self.journal_path})"
            log.warning("event=reaim_refused reason=%r", self.last_outcome)
            return False
        on_board = await self._download(mission)
        if on_board is None:
            return False
        if self._original_mission is None:
            self._original_mission = on_board
            self._original_current = max(1, self.state.mission_current)
        elif self._not_ours(on_board):
            self._someone_else_s("not re-aimed")
            return False
        else:
            self._original_current = self._operator_item_now()
        original = self._original_mission
        if not original:
            log.warning("event=mission_empty (no home item; not diverting)")
            return False
        at = min(max(1, self._original_current), len(original))
        log.info("event=reaim insert_at=%d mission_current=%d items=%d", at, self.state.mission_current, len(original))

        def renumbered(orig: Any, seq: int) -> Any:
            p1 = orig.param1
            if orig.command == 177 and int(p1) >= at:   # MAV_CMD_DO_JUMP: target moves with the insert
                p1 = float(int(p1) + 1)
            return MissionItem(seq, orig.frame, orig.command, 0, orig.autocontinue, p1, orig.param2,
                               orig.param3, orig.param4, orig.x, orig.y, orig.z, orig.mission_type)

        divert = MissionItem(*divert_item_fields(at, lat_deg, lon_deg, alt_rel_m, search_radius_m))
        items = [renumbered(o, i) for i, o in enumerate(original[:at])] + [divert] + [
            renumbered(o, i + 1) for i, o in enumerate(original[at:], start=at)]

        if self.journal_path:
            # On disk before every edit (the original once, the edit as it will be on board): a restart after
            # a crash puts the operator's mission back.
            journal.write(self.journal_path, journal.Journal(self.url, [journal.item_to_dict(o) for o in original],
                                                             self._original_current,
                                                             [journal.item_to_dict(i) for i in items]))
        self._upload_incomplete = True   # until the autopilot has acknowledged the whole upload
        if not await self._command("MISSION_UPLOAD", lambda: mission.upload_mission(items),
                                   MISSION_TRANSFER_TIMEOUT_S):
            return False
        self._upload_incomplete, self._edit, self._divert_at = False, items, at
        if may_fly is not None:
            permission = may_fly()
            if not permission.ok:
                self.last_outcome = f"not made current: {permission.reason}"
                log.warning("event=reaim_withheld reason=%r", permission.reason)
                return False
        ok = await self._command("MISSION_SET_CURRENT", lambda: mission.set_current_mission_item(at))
        return ok and await self._effect("MISSION_SET_CURRENT", lambda: self.state.mission_current == at,
                                         f"the vehicle did not make item {at} current")

    async def restore_mission(self) -> bool:
        """ArduPilot: put the saved mission back at the operator's item of now; the mode is left alone.

        No mode command is sent: in AUTO the restored mission simply continues, and a THERMAL climb that
        ArduSoar is flying goes on (ArduSoar returns to AUTO, now on the operator's mission, by itself).
        MAVSDK's start_mission would send AUTO plus MISSION_START and end that climb.  The mission on board
        is read first: already the operator's, nothing is sent; changed by someone else since soarguide's
        edit, it is left as it is (``foreign_mission``).  The current item is the one the aircraft would be
        on now (``_operator_item_now``), and exactly one item is flagged current, as MAVSDK requires.
        """
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.plugins.mission_raw import MissionItem

        original = self._original_mission
        if original is None:
            return True   # nothing was changed
        mission = MissionRawAsync(self._system)
        on_board = await self._download(mission)
        if on_board is None:
            return False
        if journal.same_items(on_board, original, skip_home=self._is_ardupilot()):
            self._forget_edit()
            return True
        if self._not_ours(on_board):
            self._someone_else_s("left as it is")
            return False
        current = min(max(1, self._operator_item_now()), max(1, len(original) - 1))
        items = journal.with_one_current(original, current, MissionItem)
        self._upload_incomplete = True
        if not await self._command("MISSION_RESTORE", lambda: mission.upload_mission(items),
                                   MISSION_TRANSFER_TIMEOUT_S):
            return False
        self._upload_incomplete, self._edit = False, None
        if len(original) > 1 and not await self._command("MISSION_SET_CURRENT",
                                                         lambda: mission.set_current_mission_item(current)):
            # The operator's mission is back; only its item is not (said, and the restore counted as done:
            # sending the whole mission again would not help).
            log.warning("event=restore_current_failed current=%d", current)
        self._forget_edit()
        return True

    def _forget_edit(self) -> None:
        self._original_mission, self._edit, self._upload_incomplete = None, None, False
        if self.journal_path:
            journal.remove(self.journal_path)

    async def recover_journal(self, may_restore: Any = None) -> str | None:
        """At start (and on each tick while one waits): put back a mission soarguide left edited when it
        died; what was done, or None when there was nothing to do.

        Only on the same link the journal was written for, only while the aircraft still carries exactly
        soarguide's edit, and only when ``may_restore()`` allows it (armed, in the air, in a take-over mode):
        a restart on the ground or on a landing approach must not move the aircraft's current item.  Until
        then ``journal_waiting`` says why, and the journal stays.  The operator's item is the one the
        aircraft would be on now.
        """
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.plugins.mission_raw import MissionItem

        self.journal_waiting = None
        if not self.journal_path:
            return None
        j = journal.read(self.journal_path)
        if j is None:
            return None
        if j.url != self.url:
            stale = f"{self.journal_path}.stale"
            os.replace(self.journal_path, stale)
            return (f"a mission journal written for another link ({j.url}, this is {self.url}) may be another "
                    f"aircraft's: not touched ({stale})")
        mission = MissionRawAsync(self._system)
        on_board = await self._download(mission)
        if on_board is None:
            return f"a mission journal exists but the mission could not be read ({self.last_outcome}); left as it is"
        home = self._is_ardupilot()
        if journal.same_items(on_board, j.original, skip_home=home):
            journal.remove(self.journal_path)
            return "the operator's mission was already back on the aircraft; journal removed"
        if not journal.same_items(on_board, j.modified, skip_home=home):
            stale = f"{self.journal_path}.stale"
            os.replace(self.journal_path, stale)
            return f"the mission on the aircraft is neither soarguide's edit nor the original: not touched ({stale})"
        if may_restore is not None:
            permission = may_restore()
            if not permission.ok:
                self.journal_waiting = f"the operator's mission is restored once soarguide may command: {permission.reason}"
                return None
        self._original_mission = [MissionItem(**d) for d in j.original]
        self._original_current = j.current
        self._edit = [MissionItem(**d) for d in j.modified]
        self._divert_at = next((i for i, (a, b) in enumerate(zip(j.original, j.modified))
                                if journal.item_meaning(a) != journal.item_meaning(b)), len(j.original))
        ok = await self.restore_mission()
        return ("the operator's mission, left edited by a soarguide that stopped mid-divert, is restored "
                f"(current item {self._operator_item_now() if not ok else 'as the aircraft flies now'})" if ok
                else f"restoring the operator's mission failed: {self.last_outcome}")

    async def resume_mission(self) -> bool:
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        mission = MissionRawAsync(self._system)
        return await self._command("MISSION_START", mission.start_mission)
