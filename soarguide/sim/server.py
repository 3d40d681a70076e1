"""``soarguide sim-vehicle``: the simulated glider, its autopilot emulator and its camera, in one process.

- MAVLink: ``soarguide.sim.emulator`` with the PX4 or ArduPlane personality,
  sending to 127.0.0.1:PORT (the app listens with ``udpin://0.0.0.0:PORT``)
  and, with ``gcs_port``, a second stream to 127.0.0.1:GCS_PORT for a ground
  station (MAVProxy, QGroundControl, pymavlink), both served at once, as SITL
  does with ``--out``;
- the operator's mission is already on board and flying at release: AUTO
  (ArduPlane) or MISSION (PX4) toward the world's destination F;
- the simulated forward camera serves frames with capture timestamps on a
  local TCP socket (``soarguide.framelink``) at ``frame_port``.

Time runs ``speedup`` times faster than the wall clock; the speed-up is also
published as the parameter SIM_SPEEDUP, as ArduPilot SITL does.  One JSON
line on stdout announces readiness, one announces the end of the engine-off
flight (``flight_over``), one gives the summary when the process stops.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import signal
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from soarguide.sim.emulator.autopilot import AutopilotEmulator
from soarguide.sim.emulator.flight import FlightCore
from soarguide.sim.emulator.mission import MissionItem, MissionStore
from soarguide.sim.emulator.personality import make_personality, param_table
from soarguide.geo import GeoOrigin
from soarguide.sim.scenario import Scenario
from soarguide.sim.world import world_from_scenario
from soarguide.sim.camera import SimCamera, serve_frames
from soarguide.sim.glider import GliderPhysics, GliderState

log = logging.getLogger("soarguide.sim_vehicle")

DEFAULT_HOME = GeoOrigin(47.3977, 8.5456, 488.0)
PHYSICS_STEP_S = 0.1     # simulated seconds per physics sub-step


@dataclass
class SimVehicleConfig:
    port: int = 14540
    frame_port: int = 14640
    gcs_port: int | None = None
    speedup: float = 10.0
    frame_hz: float = 4.0
    home: GeoOrigin = DEFAULT_HOME
    max_sim_s: float = 1e9
    release_after_s: float = 60.0
    profile: str = "px4"
    linger_s: float = 3.0    # wall seconds the link stays up after the flight is over


def operator_mission(scenario: Scenario, home: GeoOrigin, home_item_zero: bool) -> list[MissionItem]:
    """The mission the operator flies: one waypoint at F, at the release altitude above home."""
    lat, lon = home.to_global(scenario.finish_north_m, scenario.finish_east_m)
    wp = MissionItem(0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                     int(round(lat * 1e7)), int(round(lon * 1e7)), float(scenario.glider.start_alt_m))
    if not home_item_zero:
        return [wp]
    home_item = MissionItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                            int(round(home.lat_deg * 1e7)), int(round(home.lon_deg * 1e7)), home.alt_amsl_m)
    return [home_item, wp]


def build_core(scenario: Scenario, profile: str, home: GeoOrigin = DEFAULT_HOME) -> FlightCore:
    """The autopilot's flight logic and physics for a world, the operator's mission loaded, in the air."""
    g = scenario.glider
    world = world_from_scenario(scenario)
    pers = make_personality(profile, g.alt_min_m, g.alt_max_m, g.start_alt_m)
    params = param_table(pers)
    mission = MissionStore(pers.home_item_zero)
    mission.home_item = operator_mission(scenario, home, True)[0]
    mission.replace_all(operator_mission(scenario, home, pers.home_item_zero))
    fx, fy = world.finish
    state = GliderState(alt_m=g.start_alt_m, speed_mps=g.speed_mps,
                        heading_deg=math.degrees(math.atan2(fx, fy)) % 360.0)
    physics = GliderPhysics(world, g.sink_mps, g.motor_climb_mps, state)
    return FlightCore(pers, params, mission, home, state, physics, has_motor=g.motor, floor_m=g.alt_min_m)


class SimVehicle:
    def __init__(self, scenario: Scenario, cfg: SimVehicleConfig) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.core = build_core(scenario, cfg.profile, cfg.home)
        if "SIM_SPEEDUP" in self.core.params:
            self.core.params.set("SIM_SPEEDUP", cfg.speedup)
        self.world = self.core.physics.world
        self.camera = SimCamera(self.world)
        self._stop = asyncio.Event()
        self._released = asyncio.Event()
        self._frame_seq = 0
        self._boot_wall = time.monotonic()
        links = [("app", f"udpout:127.0.0.1:{cfg.port}")]
        if cfg.gcs_port:
            links.append(("gcs", f"udpout:127.0.0.1:{cfg.gcs_port}"))
        self.emulator = AutopilotEmulator(self.core, links, self.sim_clock)

    def sim_clock(self) -> float:
        """Simulated seconds since boot (time_boot_ms of every message)."""
        return (time.monotonic() - self._boot_wall) * self.cfg.speedup

    async def physics_loop(self) -> None:
        # The glider is released when the companion computer's camera client connects (or after
        # release_after_s), so an accelerated run does not fly past its first clouds while the app starts.
        try:
            await asyncio.wait_for(self._released.wait(), timeout=self.cfg.release_after_s)
        except asyncio.TimeoutError:
            pass
        last = time.monotonic()
        parent = os.getppid()
        while not self._stop.is_set():
            await asyncio.sleep(0.02)
            if os.getppid() != parent:   # the harness that started it died (it runs in its own session)
                self._stop.set()
                break
            now = time.monotonic()
            sim_dt = (now - last) * self.cfg.speedup
            last = now
            n = max(1, int(math.ceil(sim_dt / PHYSICS_STEP_S)))
            for _ in range(n):
                self.core.step(sim_dt / n)
            if self.core.flight_over:
                print(json.dumps({"event": "flight_over", "flight_time_s": round(self.core.flight_over_t or 0.0, 1),
                                  "reason": self.core.log.events[-1] if self.core.log.events else ""}), flush=True)
                await asyncio.sleep(self.cfg.linger_s)   # the STATUSTEXT and the landed state reach the links
                self._stop.set()
            if self.core.t >= self.cfg.max_sim_s:
                self._stop.set()

    async def _serve_frames(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._released.set()

        def shot():
            s = self.core.s
            return (s.north_m, s.east_m, s.alt_m, s.heading_deg, s.pitch_deg, s.roll_deg), {"sim_t": round(self.core.t, 2)}
        await serve_frames(writer, self.camera, shot, 1.0 / self.cfg.frame_hz, lambda: not self._stop.is_set())

    @property
    def flight_time_s(self) -> float:
        return self.core.flight_over_t if self.core.flight_over_t is not None else self.core.t

    def summary(self) -> dict:
        c = self.core
        return {"event": "summary", "autopilot": c.pers.name, "flight_time_s": round(self.flight_time_s, 1),
                "sim_time_s": round(c.t, 1), "flight_over": c.flight_over, "landed": c.flight_over,
                "thermals_entered": c.log.thermals_entered, "max_alt_m": round(c.log.max_alt_m, 1),
                "motor_s": round(c.log.motor_s, 1), "motor_runs": c.log.motor_runs, "final_mode": c.mode,
                "mode_changes": c.log.mode_changes[-50:], "commands_received": self.emulator.commands_received,
                "commands_acked": self.emulator.commands_acked, "events": c.log.events[-50:],
                "actions": {link.name: link.actions[-500:] for link in self.emulator.links}}

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._stop.set)
            except (NotImplementedError, RuntimeError):
                pass
        server = await asyncio.start_server(self._serve_frames, "127.0.0.1", self.cfg.frame_port)
        print(json.dumps({"event": "ready", "mavlink": f"udpout:127.0.0.1:{self.cfg.port}",
                          "gcs": f"udpout:127.0.0.1:{self.cfg.gcs_port}" if self.cfg.gcs_port else None,
                          "autopilot": self.cfg.profile, "frames": f"127.0.0.1:{self.cfg.frame_port}",
                          "speedup": self.cfg.speedup}), flush=True)
        tasks = [asyncio.create_task(self.physics_loop()), asyncio.create_task(self.emulator.run(self._stop))]
        await self._stop.wait()
        server.close()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        self.emulator.close()
        print(json.dumps(self.summary()), flush=True)


def main_sim_vehicle(scenario: Scenario, cfg: SimVehicleConfig) -> int:
    asyncio.run(SimVehicle(scenario, cfg).run())
    return 0
