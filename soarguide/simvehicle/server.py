"""``soarguide sim-vehicle``: a simulated fixed-wing glider autopilot over MAVLink.

Like PX4 SITL it sends its MAVLink stream to 127.0.0.1:PORT (the app listens
with ``udpin://0.0.0.0:PORT``).  It is built on mavsdk's server plugins:

- telemetry: position, velocity, heading, attitude, VFR HUD (climb rate),
  in-air state and battery, at ``telemetry_hz`` of wall time;
- action server: flight mode and armed state in the heartbeat, DO_SET_MODE;
- MAVLink-direct server: DO_REPOSITION (COMMAND_INT 192) and
  MISSION_START (300) answered with COMMAND_ACK (the action server does not
  handle them);
- param server: SOAR_ALT_MIN, SOAR_ALT_MAX, SOAR_ALT_CUTOFF, SOAR_ENABLE.

The simulated forward camera serves frames with capture timestamps on a
local TCP socket (``soarguide.framelink``) at ``frame_port``.  Time runs
``speedup`` times faster than the wall clock.  One JSON line on stdout
announces readiness; one more gives the summary when it stops.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import signal
import time
from dataclasses import dataclass

from soarguide.geo import GeoOrigin
from soarguide.framelink import encode_frame
from soarguide.simulation.scenario import Scenario
from soarguide.simulation.world import world_from_scenario
from soarguide.simvehicle.camera import SimCamera
from soarguide.simvehicle.glider import GliderSim

log = logging.getLogger("soarguide.sim_vehicle")

CMD_DO_REPOSITION = 192
CMD_MISSION_START = 300
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2


@dataclass
class SimVehicleConfig:
    port: int = 14540
    frame_port: int = 14640
    speedup: float = 10.0
    telemetry_hz: float = 20.0
    frame_hz: float = 4.0
    home: GeoOrigin = GeoOrigin(47.3977, 8.5456, 488.0)
    max_sim_s: float = 1e9
    release_after_s: float = 60.0
    profile: str = "px4"


def silence_mavsdk_logs(level: int = 2) -> None:
    """Route MAVSDK's C++ log lines below ``level`` (2 = warnings) away from stderr."""
    try:
        from mavsdk.logging import log_subscribe

        def handler(lvl, message, _file, _line):
            if int(lvl) >= level:
                logging.getLogger("mavsdk").warning(message)
            return True
        log_subscribe(handler)
    except Exception:  # pragma: no cover - logging is cosmetic
        pass


class SimVehicle:
    def __init__(self, scenario: Scenario, cfg: SimVehicleConfig) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.world = world_from_scenario(scenario)
        self.sim = GliderSim(scenario, self.world, cfg.profile)
        self.camera = SimCamera(self.world)
        self.commands_received = 0
        self.commands_acked = 0
        self._stop = asyncio.Event()
        self._released = asyncio.Event()
        self._frame_seq = 0

    # ------------------------------------------------------------ physics
    async def physics_loop(self) -> None:
        # The glider is released when the companion computer's camera client
        # connects (or after release_after_s), so an accelerated run does not
        # fly past its first clouds while the app is still starting up.
        try:
            await asyncio.wait_for(self._released.wait(), timeout=self.cfg.release_after_s)
        except asyncio.TimeoutError:
            pass
        dt_wall = 0.02
        last = time.monotonic()
        while not self._stop.is_set():
            await asyncio.sleep(dt_wall)
            now = time.monotonic()
            sim_dt = (now - last) * self.cfg.speedup
            last = now
            # Sub-step so that fast speed-ups keep turns and thermal capture accurate.
            n = max(1, int(math.ceil(sim_dt / 0.25)))
            for _ in range(n):
                self.sim.step(sim_dt / n)
            if self.sim.state.t >= self.cfg.max_sim_s:
                self._stop.set()

    # ----------------------------------------------------------- MAVLink
    async def mavlink(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action_server import ActionServerAsync
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
        from mavsdk.asyncio.plugins.param_server import ParamServerAsync
        from mavsdk.asyncio.plugins.telemetry_server import TelemetryServerAsync
        from mavsdk.plugins.action_server import FlightMode
        from mavsdk.plugins.mavlink_direct_server import MavlinkMessage
        from mavsdk.plugins.telemetry_server import (AngularVelocityBody, Battery, EulerAngle, FixedwingMetrics,
                                                     Heading, LandedState, Position, VelocityNed, VtolState)

        cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        async with Mavsdk(cfg) as mav:
            await mav.add_any_connection(f"udpout://127.0.0.1:{self.cfg.port}")
            sc = await mav.server_component()
            tel = TelemetryServerAsync(sc)
            act = ActionServerAsync(sc)
            direct = MavlinkDirectServerAsync(sc)
            params = ParamServerAsync(sc)
            g = self.scenario.glider
            if self.cfg.profile == "ardupilot":  # ArduSoar's parameters exist only on ArduPilot
                for name, value in (("SOAR_ALT_MIN", g.alt_min_m), ("SOAR_ALT_MAX", g.alt_max_m),
                                    ("SOAR_ALT_CUTOFF", g.start_alt_m)):
                    await params.provide_param_float(name, float(value))
                await params.provide_param_int("SOAR_ENABLE", 1)
            from mavsdk.asyncio.plugins.mission_raw_server import MissionRawServerAsync
            missions = MissionRawServerAsync(sc)
            await act.set_armed_state(True)
            from mavsdk.plugins.action_server import AllowableFlightModes
            await act.set_allowable_flight_modes(AllowableFlightModes(
                can_auto_mode=True, can_guided_mode=True, can_stabilize_mode=True, can_auto_rtl_mode=True,
                can_auto_takeoff_mode=True, can_auto_land_mode=True, can_auto_loiter_mode=True))
            modes = {"MISSION": FlightMode.MISSION, "HOLD": FlightMode.HOLD}

            async def ack(msg, command: int, result: int) -> None:
                fields = {"command": command, "result": result, "progress": 0, "result_param2": 0,
                          "target_system": msg.system_id, "target_component": msg.component_id}
                await direct.send_message(MavlinkMessage("COMMAND_ACK", 1, 1, msg.system_id, msg.component_id,
                                                         json.dumps(fields)))
                self.commands_acked += 1

            async def on_reposition() -> None:
                async for msg in direct.subscribe_command(CMD_DO_REPOSITION):
                    self.commands_received += 1
                    try:
                        f = json.loads(msg.fields_json)
                        lat, lon = f["x"] / 1e7, f["y"] / 1e7
                        if not (math.isfinite(lat) and math.isfinite(lon)):
                            raise ValueError("non-finite target")
                    except (ValueError, KeyError, TypeError):
                        await ack(msg, CMD_DO_REPOSITION, MAV_RESULT_DENIED)
                        continue
                    north, east = self.cfg.home.to_local(lat, lon)
                    self.sim.reposition(north, east)
                    await ack(msg, CMD_DO_REPOSITION, MAV_RESULT_ACCEPTED)

            async def on_mission_start() -> None:
                async for msg in direct.subscribe_command(CMD_MISSION_START):
                    self.commands_received += 1
                    self.sim.set_mode("MISSION")
                    await ack(msg, CMD_MISSION_START, MAV_RESULT_ACCEPTED)

            async def on_mode_change() -> None:
                async for mode in act.subscribe_flight_mode_change():
                    name = getattr(mode, "name", str(mode))
                    if name in modes:
                        self.sim.set_mode(name)

            async def on_mission() -> None:
                async for _result, plan in missions.subscribe_incoming_mission():
                    points, current = [], 0
                    for item in plan.mission_items:
                        if item.command == 16:  # NAV_WAYPOINT
                            points.append(self.cfg.home.to_local(item.x / 1e7, item.y / 1e7))
                            if item.current:
                                current = len(points) - 1
                    self.sim.set_mission(points, current)

            async def on_current() -> None:
                async for item in missions.subscribe_current_item_changed():
                    self.sim.set_mission_current(int(item.seq))

            async def on_clear() -> None:
                async for _ in missions.subscribe_clear_all():
                    self.sim.set_mission([], 0)

            async def report_progress() -> None:
                done = 0
                while True:
                    await asyncio.sleep(0.1)
                    while done < self.sim.state.items_completed:
                        done += 1
                        try:
                            await missions.set_current_item_complete()
                        except Exception:
                            pass

            tasks = [asyncio.create_task(c()) for c in (on_reposition, on_mission_start, on_mode_change, on_mission,
                                                         on_current, on_clear, report_progress)]
            period = 1.0 / self.cfg.telemetry_hz
            reported_mode = None
            try:
                while not self._stop.is_set():
                    s = self.sim.state
                    lat, lon = self.cfg.home.to_global(s.north_m, s.east_m)
                    amsl = self.cfg.home.alt_amsl_m + s.alt_m
                    h = math.radians(s.heading_deg)
                    if s.mode != reported_mode:
                        await act.set_flight_mode_internal(modes.get(s.mode, FlightMode.MISSION))
                        reported_mode = s.mode
                    await tel.publish_position(Position(lat, lon, amsl, s.alt_m),
                                               VelocityNed(s.speed_mps * math.cos(h), s.speed_mps * math.sin(h),
                                                           -s.climb_mps),
                                               Heading(s.heading_deg))
                    await tel.publish_attitude(EulerAngle(s.roll_deg, s.pitch_deg, s.heading_deg,
                                                          int(time.time() * 1e6)), AngularVelocityBody(0.0, 0.0, 0.0))
                    await tel.publish_visual_flight_rules_hud(
                        FixedwingMetrics(s.speed_mps, 0.0, s.climb_mps, s.speed_mps, s.heading_deg, amsl))
                    await tel.publish_extended_sys_state(VtolState.UNDEFINED,
                                                         LandedState.ON_GROUND if s.landed else LandedState.IN_AIR)
                    await tel.publish_battery(Battery(voltage_v=16.4, remaining_percent=0.8))
                    await asyncio.sleep(period)
            finally:
                for t in tasks:
                    t.cancel()

    # ------------------------------------------------------------ camera
    async def _serve_frames(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.cfg.frame_hz
        self._released.set()
        try:
            while not self._stop.is_set():
                s = self.sim.state
                t_capture = time.monotonic()
                pose = (s.north_m, s.east_m, s.alt_m, s.heading_deg, s.pitch_deg, s.roll_deg)
                self._frame_seq += 1
                seq = self._frame_seq
                img = await loop.run_in_executor(None, lambda p=pose, q=seq: self.camera.render(*p, frame_seed=q))
                header = {"t": t_capture, "seq": seq, "sim_t": round(s.t, 2)}
                writer.write(encode_frame(img, header))
                await writer.drain()
                await asyncio.sleep(max(0.0, period - (time.monotonic() - t_capture)))
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            writer.close()

    def summary(self) -> dict:
        s = self.sim.state
        return {"event": "summary", "flight_time_s": round(self.sim.flight_time_s, 1), "sim_time_s": round(s.t, 1),
                "landed": s.landed, "thermals_entered": s.thermals_entered, "max_alt_m": round(s.max_alt_m, 1),
                "motor_s": round(s.motor_s, 1), "motor_runs": s.motor_runs,
                "commands_received": self.commands_received, "commands_acked": self.commands_acked,
                "events": s.events[-50:]}

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._stop.set)
            except (NotImplementedError, RuntimeError):
                pass
        server = await asyncio.start_server(self._serve_frames, "127.0.0.1", self.cfg.frame_port)
        print(json.dumps({"event": "ready", "mavlink": f"udpout://127.0.0.1:{self.cfg.port}",
                          "profile": self.cfg.profile,
                          "frames": f"127.0.0.1:{self.cfg.frame_port}", "speedup": self.cfg.speedup}), flush=True)
        physics = asyncio.create_task(self.physics_loop())
        mav = asyncio.create_task(self.mavlink())
        await self._stop.wait()
        server.close()
        for t in (physics, mav):
            t.cancel()
        await asyncio.gather(physics, mav, return_exceptions=True)
        print(json.dumps(self.summary()), flush=True)


def main_sim_vehicle(scenario: Scenario, cfg: SimVehicleConfig) -> int:
    silence_mavsdk_logs()
    asyncio.run(SimVehicle(scenario, cfg).run())
    return 0

