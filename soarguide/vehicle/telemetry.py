"""The autopilot's telemetry into ``VehicleState`` and the pose history, one task per stream.

A mixin of ``MavsdkVehicle``: ``start_telemetry`` starts one task per MAVSDK
stream (``async for``), and every position/heading/attitude sample appends
a pose stamped with its arrival time on CLOCK_MONOTONIC, the clock the
frames' capture times use.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time

from soarguide.geo import GeoOrigin
from soarguide.pose import Pose
from soarguide.vehicle.modes import MAV_MODE_FLAG_SAFETY_ARMED, firmware_mode, firmware_name
from soarguide.vehicle.wind import WIND_MESSAGES, wind_ne_from

log = logging.getLogger("soarguide.vehicle")

HOME_WAIT_S = 10.0        # wall seconds to wait for HOME_POSITION before falling back to the first position
SOAR_REREAD_S = 30.0      # wall seconds between reads of SOAR_* on ArduPilot


class TelemetryMixin:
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
                    first = s.home is None
                    s.home, s.home_source = new, "autopilot HOME_POSITION"
                    if first or s.fence is not None:
                        # The fence zones are placed from home: read (again) now, not at the next 30 s read.
                        self._tasks.append(asyncio.create_task(self.read_fence_zones(), name="fence-zones"))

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

        async def position_target() -> None:
            # Where the autopilot's position controller is going (PX4 streams it; ArduPlane in its
            # EXTENDED_STATUS group): a person's "Go here" or Hold moves it without a mode change.
            async for m in MavlinkDirectAsync(self._system).subscribe_message("POSITION_TARGET_GLOBAL_INT"):
                try:
                    f = json.loads(m.fields_json)
                    s.target_lat_deg, s.target_lon_deg = int(f["lat_int"]) / 1e7, int(f["lon_int"]) / 1e7
                    s.target_t = time.monotonic()
                except (ValueError, KeyError, TypeError):
                    s.samples_rejected += 1

        async def wind() -> None:
            # The autopilot's wind estimate, in its own message (soarguide.vehicle.wind): ArduPlane's WIND in
            # its EXTRA3 group, PX4's WIND_COV; whichever arrives.
            async def one(name: str) -> None:
                async for m in MavlinkDirectAsync(self._system).subscribe_message(name):
                    try:
                        n, e = wind_ne_from(name, json.loads(m.fields_json))
                    except (ValueError, KeyError, TypeError):
                        s.samples_rejected += 1
                        continue
                    s.wind_n_mps, s.wind_e_mps, s.wind_t, s.wind_source = n, e, time.monotonic(), name
            await asyncio.gather(*(one(name) for name in WIND_MESSAGES))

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
                     position_target, wind, heartbeat, status_text, rates, soaring_params):
            self._tasks.append(asyncio.create_task(coro(), name=f"telemetry-{coro.__name__}"))
