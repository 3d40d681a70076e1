"""One Monte Carlo flight: the firmware model, the day's air, and the app's own guidance.

Nothing here decides where to fly except the code the service runs:

- the autopilot is the emulator's ``FlightCore`` (ArduPlane's AUTO mission,
  ArduSoar's THERMAL entry and exit rules, PX4's Hold), with the day's
  ``Atmosphere`` (Allen's updrafts, lean, drift, life cycles), the
  scenario's speed polar and a wind that carries the aircraft;
- the camera is the configured ``CameraModel`` and detector grid, and the
  detector draws each tile's evidence from the distribution ``soarguide
  eval`` measured (``SimulatedDetector``);
- guidance is the app's ``GuidanceMachine`` on the app's ``SkyMap`` and
  ``Ranker``, with the configured ``[guidance]``, ``[ranking]`` and
  ``[skymap]`` settings, gated by the app's ``CommandAuthority``;
- its intents become firmware changes by the service's own command rules
  (``soarguide.vehicle.command_rules``, which ``App.execute`` runs too;
  ``SimCommandLink`` carries out each vehicle call on the firmware core):
  on ArduPilot a waypoint inserted into
  the AUTO mission (so ArduSoar may thermal on the way) and the operator's
  mission put back on resume; on PX4 a reposition into Hold and MISSION
  on resume.

Strategies are settings of that one policy: ``direct`` runs no guidance
(ArduSoar alone); ``heading-only`` ranks by evidence alone, reach
ignored (the paper's idea, its situation (b)), from the sky map's bins;
``ranked`` is the configured ranking (cloud tracks by default);
``ranked-grid`` is the same ranking from the sky map's bins (the policy
before cloud tracks, kept to show what the tracks move); ``scan-first`` asks for a 360 deg overview at release,
then ranks; ``cloud-oracle`` knows every cloud-topped column that still
lifts and where its core is at the aircraft's height, and diverts to the
best reachable one: the ceiling for a camera; ``oracle`` knows every lifting
core, clouded or not: the physical upper bound no camera can reach.

The scenario's envelope (``DayScenario.envelope``) sets ArduSoar's heights,
the motor and the camera's mounting (pitch, field of view), which replace
the configured ``[camera]`` for the flight.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from soarguide.camera import CameraModel
from soarguide.sim.emulator.flight import FlightCore
from soarguide.sim.emulator.mission import MissionItem, MissionStore
from soarguide.sim.emulator.personality import make_personality, param_table
from soarguide.geo import GeoOrigin
from soarguide.guidance import GuidanceMachine, Inputs, hold_reason
from soarguide.plugins import Intent
from soarguide.pose import Pose
from soarguide.settings import RankingSettings, Settings
from soarguide.sim.airframe import Polar
from soarguide.sim.air import updraft_mps
from soarguide.experiments.day import Day, DayScenario
from soarguide.experiments.detector_model import SimulatedDetector
from soarguide.sim.world import World
from soarguide.sim.glider import GliderPhysics, GliderState
from soarguide.cloud_tracks import CloudTracker
from soarguide.skymap import SkyMap
from soarguide.vehicle.authority import CommandAuthority
from soarguide.vehicle.command_rules import Call, command_calls, run_calls
from soarguide.vehicle.missions import DIVERT_ACCEPTANCE_M, divert_item_fields

HOME = GeoOrigin(47.3977, 8.5456, 488.0)
ORACLE_MIN_CLIMB_MPS = 0.2
WIND_ERROR_MPS = 0.5
TARGET_SEARCH_M = 3000.0   # a divert's target: the lifting clouded column nearest its aim point within this


class DivertTrace:
    """Where each divert aimed against where the lift was: the measurement issue #27's bar is set in."""

    def __init__(self, atmosphere) -> None:
        self.atm = atmosphere
        self.aim_errors: list[float] = []
        self.final_aim_errors: list[float] = []   # per target: its last aim's error (a refined aim replaces)
        self.passes: list[float] = []
        self.no_lift = 0
        self.target: int | None = None

    def divert(self, t: float, alt_m: float, aim_n: float, aim_e: float, arrive_s: float = 0.0) -> None:
        """A divert (or a re-aim) was sent: its target is the lifting clouded core nearest the aim when the
        aircraft gets there (``arrive_s`` from now: a drifting core moves meanwhile, and an aim that leads it is
        right).  A re-aim at the same target goes on measuring its closest pass, and its error replaces the
        target's final one."""
        cn, ce, idx = self.atm.lifting_cores(t, alt_m, (aim_n, aim_e), TARGET_SEARCH_M)
        clouded = self.atm.cloud_visible(idx, t)
        cn, ce, idx = cn[clouded], ce[clouded], idx[clouded]
        if len(idx) and arrive_s > 0:
            at = [self.atm.core_of(int(i), alt_m, t + arrive_s) for i in idx]
            cn, ce = np.array([p[0] for p in at]), np.array([p[1] for p in at])
        if len(idx) == 0:
            self.close()
            self.no_lift += 1
            return
        d = np.hypot(cn - aim_n, ce - aim_e)
        k = int(np.argmin(d))
        error = round(float(d[k]), 1)
        self.aim_errors.append(error)
        if self.target is not None and self.target == int(idx[k]):
            self.final_aim_errors[-1] = error
            return
        self.close()
        self.final_aim_errors.append(error)
        self.target, self.closest = int(idx[k]), math.inf

    def step(self, t: float, north_m: float, east_m: float, alt_m: float) -> None:
        if self.target is None:
            return
        cn, ce = self.atm.core_of(self.target, alt_m, t)
        self.closest = min(self.closest, math.hypot(cn - north_m, ce - east_m))

    def close(self) -> None:
        if self.target is not None:
            self.passes.append(round(self.closest, 1))
        self.target = None


@dataclass
class FlightOutcome:
    flight: int
    strategy: str
    flight_time_s: float
    reached_finish: bool
    thermals: int
    climb_s: float
    diversions: int
    max_alt_m: float
    motor_s: float = 0.0              # seconds with the motor running
    motor_runs: int = 0
    thermal_climb_m: float = 0.0      # height gained in THERMAL mode (net of the circles that lost height)
    lifting_cloud_frames: int = 0     # guided strategies: frames whose analysed tiles held a cloud that still lifts
    # Per divert (guided strategies): the aim point's distance to the core, at the aircraft's height, of the
    # lifting cloud-topped column nearest to it (its target, as well as one can tell), and the closest the
    # aircraft then came to that core before the next divert or hand-back; no target within
    # TARGET_SEARCH_M of the aim: a divert toward no lifting cloud.
    aim_errors_m: list = dataclasses.field(default_factory=list)
    final_aim_errors_m: list = dataclasses.field(default_factory=list)   # per target, its last aim
    closest_passes_m: list = dataclasses.field(default_factory=list)
    diverts_to_no_lift: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class SimCommandLink:
    """Intents to firmware changes by the service's command rules (no MAVLink in between)."""

    def __init__(self, core: FlightCore, authority: CommandAuthority) -> None:
        self.core = core
        self.authority = authority
        self.firmware = core.pers.name
        self._original: list[MissionItem] | None = None
        self._original_current = 1

    def _reaim(self, north_m: float, east_m: float, search_radius_m: float | None = None) -> bool:
        """ArduPilot: a waypoint inserted before the operator's current item (MavsdkVehicle.reaim_mission)."""
        m = self.core.mission
        if self._original is None:
            self._original = m.listing()
            self._original_current = max(1, m.current)
        original = self._original
        at = min(max(1, self._original_current), len(original))
        lat, lon = HOME.to_global(north_m, east_m)
        divert = MissionItem(*divert_item_fields(at, lat, lon, float(self.core.s.alt_m), search_radius_m))
        m.replace_all(original[:at] + [divert] + original[at:])
        return m.set_current(at)

    def _restore(self) -> bool:
        if self._original is None:
            return True
        m = self.core.mission
        m.replace_all(self._original)
        m.set_current(min(max(1, self._original_current), max(1, len(self._original) - 1)))
        self._original = None
        return True

    def execute(self, intent: Intent) -> bool:
        """``intent`` carried out by the service's own rules (``command_calls``) on the firmware core."""
        steps = command_calls(intent, self.authority, self.firmware == "ardupilot", self.core.t)
        return run_calls(steps, self._call).ok

    def _call(self, call: Call) -> bool:
        """One vehicle call, as the firmware carries it out (the emulator's rules, no MAVLink in between)."""
        core = self.core
        if call.name == "reaim_mission":
            return self._reaim(call.north_m, call.east_m, call.search_radius_m)
        if call.name == "reposition":
            held = "LOITER" if self.firmware == "px4" else "GUIDED"
            core.reposition(call.north_m, call.east_m, None, None)
            return core.mode == held or core.set_mode(held, "reposition")
        if call.name == "restore_mission":
            return self._restore()
        if call.name == "resume_mission":
            return core.set_mode("AUTO" if self.firmware == "ardupilot" else "MISSION", "mission start")
        raise ValueError(f"no such vehicle call: {call.name}")


def ranking_for(strategy: str, settings: Settings, day: Day, floor_m: float, glide_ratio: float,
                cruise_speed_mps: float) -> RankingSettings:
    """The ranking the strategy flies: the configured one, with what the operator would set for this
    aircraft and day (its glide ratio at its cruise speed, the release band's floor, the forecast cloud base)."""
    r = replace(settings.ranking, cloud_base_agl_m=day.forecast_cloud_base_m, alt_min_m=floor_m,
                glide_ratio=min(200.0, glide_ratio), cruise_speed_mps=cruise_speed_mps)
    r = replace(r, source="grid" if strategy in ("heading-only", "ranked-grid") else "tracks")
    if strategy == "heading-only":
        # The paper's idea: toward the strongest cloud seen, its distance and the reach ignored.
        r = replace(r, glide_ratio=200.0, safety_margin=1.0, distance_weight=0.0, elevation_weight=0.0,
                    destination_weight=0.0)
    return r


def build_core(sc: DayScenario, day: Day, polar: Polar) -> FlightCore:
    release, floor, ceiling = sc.band
    motor = sc.envelope.motor
    pers = make_personality(sc.firmware, floor, ceiling, release)
    params = param_table(pers)
    for name, value in (("SOAR_POLAR_CD0", polar.cd0), ("SOAR_POLAR_B", polar.b), ("SOAR_POLAR_K", polar.k),
                        ("SOAR_THML_BANK", sc.airframe.thermal_bank_deg),
                        ("AIRSPEED_CRUISE", sc.airframe.cruise_speed_mps)):
        if name in params:
            params.set(name, value)
    mission = MissionStore(pers.home_item_zero)
    lat, lon = HOME.to_global(sc.finish_north_m, sc.finish_east_m)
    wp = MissionItem(0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                     int(round(lat * 1e7)), int(round(lon * 1e7)), release)
    home_item = MissionItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                            int(round(HOME.lat_deg * 1e7)), int(round(HOME.lon_deg * 1e7)), HOME.alt_amsl_m)
    mission.home_item = home_item
    mission.replace_all([home_item, wp] if pers.home_item_zero else [wp])
    heading = math.degrees(math.atan2(sc.finish_east_m, sc.finish_north_m)) % 360.0
    state = GliderState(alt_m=release, speed_mps=sc.airframe.cruise_speed_mps, heading_deg=heading)
    wind = (day.atmosphere.wind_n_mps, day.atmosphere.wind_e_mps)
    physics = GliderPhysics(World((sc.finish_east_m, sc.finish_north_m), day.atmosphere.zi_m), 0.0,
                            sc.envelope.motor_climb_mps if motor else 0.0, state,
                            air=day.atmosphere, polar=polar, wind_ne_mps=wind)
    return FlightCore(pers, params, mission, HOME, state, physics, has_motor=motor, floor_m=floor)


def camera_settings(sc: DayScenario, settings: Settings) -> Settings:
    """The settings with the scenario's camera mounting (pitch, field of view) in place of ``[camera]``."""
    e = sc.envelope
    return replace(settings, camera=replace(settings.camera, mount_pitch_deg=e.camera_pitch_deg,
                                            hfov_deg=e.camera_hfov_deg))


class Oracle:
    """Knows every lifting core (``clouds_only``: every core under a cloud, the ceiling for a camera): diverts to
    the reachable one with the best climb on arrival."""

    def __init__(self, sc: DayScenario, day: Day, polar: Polar, vspeed_mps: float, clouds_only: bool = False) -> None:
        self.sc, self.day, self.polar = sc, day, polar
        self.clouds_only = clouds_only
        self.vspeed = vspeed_mps          # SOAR_VSPEED: what ArduSoar's entry needs above its thermalling sink
        self.target: int | None = None
        self.used: set[int] = set()

    def choose(self, core: FlightCore) -> tuple[int, float, float] | None:
        s, atm = core.s, self.day.atmosphere
        _, floor, ceiling = self.sc.band
        if s.alt_m >= ceiling - 5.0:
            return None
        v = s.speed_mps
        sink = self.polar.sink_mps(v)
        bank = self.sc.airframe.thermal_bank_deg
        radius = self.polar.turn_radius_m(v, bank)
        thermal_sink = self.polar.sink_mps(v, bank)
        # Still-air reach plus a tail wind's worth, in 1 km steps (the nearby-column cache is kept per radius).
        reach_m = 1000.0 * math.ceil(((s.alt_m - floor) * v / max(sink, 1e-3) + 1000.0) / 1000.0)
        cn, ce, idx = atm.lifting_cores(core.t, s.alt_m, (s.north_m, s.east_m), reach_m)
        if self.clouds_only:
            clouded = atm.cloud_visible(idx, core.t)
            cn, ce, idx = cn[clouded], ce[clouded], idx[clouded]
        if len(idx) == 0:
            return None
        dn, de = cn - s.north_m, ce - s.east_m
        d = np.hypot(dn, de)
        # Ground speed along each track: the airspeed's along-track part plus the wind's.
        with np.errstate(invalid="ignore", divide="ignore"):
            un, ue = np.where(d > 0, dn / d, 0.0), np.where(d > 0, de / d, 0.0)
        along = atm.wind_n_mps * un + atm.wind_e_mps * ue
        cross = np.abs(atm.wind_n_mps * ue - atm.wind_e_mps * un)
        vg = np.sqrt(np.maximum(v * v - cross * cross, 0.0)) + along
        ok = vg > 1.0
        t_arr = np.where(ok, d / np.maximum(vg, 1.0), np.inf)
        z_arr = s.alt_m - sink * t_arr
        lift_end = atm.columns.lift_end_s[idx]
        live_on_arrival = lift_end > core.t + t_arr + 120.0
        reach = ok & (z_arr > floor + 15.0) & live_on_arrival
        # The climb is needed only where the core is reachable and not used (every other gain is -inf):
        # computed for those, at the turn's radius and at the core in one call.
        m = np.flatnonzero(reach)
        if self.used:
            m = m[np.fromiter((i not in self.used for i in idx[m].tolist()), bool, len(m))]
        if len(m) == 0:
            return None
        c = atm.columns
        z = np.maximum(z_arr[m], 1.0)
        im = idx[m]
        w = updraft_mps(np.concatenate([np.full(len(m), radius), np.zeros(len(m))]), np.concatenate([z, z]),
                        atm.zi_m, atm.wstar_mps, np.tile(c.wgain[im], 2), np.tile(c.rgain[im], 2), atm.env_sink_mps)
        climb, core_w = w[: len(m)] - thermal_sink, w[len(m):]
        # ArduSoar must take it: the core's netto beats the thermalling sink by SOAR_VSPEED (with a margin,
        # since the vario's filter does not see the full peak on one pass).
        triggers = core_w - thermal_sink > self.vspeed + 0.2
        gain = np.where(triggers & (climb > ORACLE_MIN_CLIMB_MPS), climb, -np.inf)
        j = int(np.argmax(gain))
        if not np.isfinite(gain[j]):
            return None
        k = int(m[j])
        if atm.lean == "drift":
            # A drifting thermal moves with the wind while the aircraft flies to a ground-fixed point: aim where
            # the core will be on arrival (a plume's core does not move, so this is for the drift model only).
            n_arr, e_arr = atm.core_of(int(idx[k]), float(z_arr[k]), core.t + float(t_arr[k]))
            return int(idx[k]), n_arr, e_arr
        return int(idx[k]), float(cn[k]), float(ce[k])


def fly_day(sc: DayScenario, settings: Settings, day: Day, strategy: str, distribution: dict[str, Any],
            seed: int, flight: int = 0) -> FlightOutcome:
    """Fly one strategy through one day; deterministic for a seed."""
    rng = np.random.default_rng(seed)
    settings = camera_settings(sc, settings)
    base = sc.airframe.polar_params()
    polar = Polar(base.cd0 * day.sink_factor, base.b * day.sink_factor, base.k)
    core = build_core(sc, day, polar)
    _, floor, _ = sc.band
    guided = strategy in ("heading-only", "ranked-grid", "ranked", "scan-first")
    glide_ratio = base.glide_ratio(sc.airframe.cruise_speed_mps)
    authority = CommandAuthority({"px4": settings.vehicle.takeover_modes_px4,
                                  "ardupilot": settings.vehicle.takeover_modes_ardupilot},
                                 settings.vehicle.override_clear_s)
    link = SimCommandLink(core, authority)
    machine: GuidanceMachine | None = None
    detector: SimulatedDetector | None = None
    oracle = (Oracle(sc, day, polar, core.soar_param("SOAR_VSPEED", 0.7), clouds_only=strategy == "cloud-oracle")
              if strategy in ("oracle", "cloud-oracle") else None)
    dest = (sc.finish_north_m, sc.finish_east_m)
    # The autopilot's wind estimate (ArduPilot's EKF, sent as WIND): the true wind with an error of
    # WIND_ERROR_MPS per component (an assumption, stated).
    atm = day.atmosphere
    wind_estimate = (atm.wind_n_mps + WIND_ERROR_MPS * rng.standard_normal(),
                     atm.wind_e_mps + WIND_ERROR_MPS * rng.standard_normal()) if sc.wind_estimate else None
    if guided:
        ranking = ranking_for(strategy, settings, day, floor, glide_ratio, sc.airframe.cruise_speed_mps)
        # The operator sets tracks.lean to the physics they believe; the experiment flies each world with the
        # setting that names its own physics (both are run: docs/simulation.md, the physics choices).
        tracker = CloudTracker(replace(settings.tracks, lean=atm.lean), ranking.cloud_base_agl_m)
        tracker.wind_ne_mps = wind_estimate
        sky = SkyMap(settings.skymap, CameraModel(settings.camera), tracker)
        # A strategy that ranks from the bins reads the tracker's settings (its lean), never its tracks.
        sky.feed_tracks = ranking.source == "tracks"
        machine = GuidanceMachine(settings.guidance, ranking, sky)
        detector = SimulatedDetector(settings, distribution, rng, len(day.atmosphere.columns), sc.geometry)
    next_frame = next_tick = 0.0
    scan_pending = strategy == "scan-first"
    trace = DivertTrace(atm)
    climb_s = 0.0
    thermal_climb_m = 0.0
    reached = False
    dt = sc.step_s
    while core.t < sc.max_flight_s and not core.flight_over:
        core.step(dt)
        s = core.s
        authority.update(core.t, core.pers.name, core.mode, True, True, core.t)
        core.reached.clear()
        if not reached and math.hypot(s.north_m - dest[0], s.east_m - dest[1]) <= core.pers.wp_radius_m:
            reached = True
        core.statustexts.clear()
        if s.climb_mps > 0:
            climb_s += dt
        if core.mode == "THERMAL":
            thermal_climb_m += s.climb_mps * dt
        trace.step(core.t, s.north_m, s.east_m, s.alt_m)
        if detector is not None and machine is not None and core.t >= next_frame:
            next_frame = core.t + sc.frame_interval_s
            detector.reach_m = max(0.0, s.alt_m - floor) * glide_ratio
            detector.observe(machine.sky, day.atmosphere, core.t,
                             Pose(core.t, s.heading_deg, s.pitch_deg, s.roll_deg, s.alt_m, s.north_m, s.east_m))
        if core.t < next_tick:
            continue
        next_tick = core.t + sc.guidance_interval_s
        if machine is not None:
            may = authority.may_divert()
            hold = hold_reason(settings.guidance.enabled, may.ok, may.reason)   # as cloud_divert
            inputs = Inputs(t=core.t, north_m=s.north_m, east_m=s.east_m, alt_m=s.alt_m, heading_deg=s.heading_deg,
                            climb_mps=s.climb_mps, detection_age_s=0.0, enabled=not hold, hold_reason=hold,
                            scan_requested=scan_pending, link_ok=True, destination=dest,
                            wind_ne_mps=wind_estimate, ground_speed_mps=_ground_speed(s, atm))
            scan_pending = False
            for intent in machine.tick(inputs):
                ok = link.execute(intent)
                machine.command_result(core.t, intent, ok)
                if ok and intent.kind == "divert" and intent.data.get("learning_leg"):
                    trace.close()          # a leg flown to triangulate a cloud aims at no lift
                elif ok and intent.kind == "divert":
                    arrive_s = math.hypot(intent.north_m - s.north_m, intent.east_m - s.east_m) / \
                        max(_ground_speed(s, atm), 3.0)
                    trace.divert(core.t, s.alt_m, intent.north_m, intent.east_m, arrive_s)
                elif ok and intent.kind == "resume":
                    trace.close()
        elif oracle is not None:
            _oracle_tick(oracle, core, link, authority)
    trace.close()
    return FlightOutcome(flight, strategy, round(min(core.t, sc.max_flight_s), 1), reached,
                         core.log.thermals_entered, round(climb_s, 1),
                         machine.diversions if machine is not None else 0, round(core.log.max_alt_m, 1),
                         round(core.log.motor_s, 1), core.log.motor_runs, round(thermal_climb_m, 1),
                         detector.frames_with_lifting_cloud if detector is not None else 0,
                         trace.aim_errors, trace.final_aim_errors, trace.passes, trace.no_lift)


def _ground_speed(s: GliderState, atm) -> float:
    h = math.radians(s.heading_deg)
    return math.hypot(s.speed_mps * math.cos(h) + atm.wind_n_mps, s.speed_mps * math.sin(h) + atm.wind_e_mps)


def _oracle_tick(oracle: Oracle, core: FlightCore, link: SimCommandLink, authority: CommandAuthority) -> None:
    if core.mode == "THERMAL":
        if oracle.target is not None:
            oracle.used.add(oracle.target)
        return
    if not authority.may_divert().ok and oracle.target is None:
        return
    pick = oracle.choose(core)
    if pick is None:
        if oracle.target is not None:
            link.execute(Intent("resume", "oracle: nothing reachable"))
            oracle.target = None
        return
    i, n, e = pick
    near = math.hypot(n - core.s.north_m, e - core.s.east_m) < DIVERT_ACCEPTANCE_M + 10.0
    if near and oracle.target == i:
        # Over the core without ArduSoar taking it (too weak to trigger): set it aside.
        oracle.used.add(i)
        oracle.target = None
        link.execute(Intent("resume", "oracle: core passed"))
        return
    if oracle.target != i or core.t % 20.0 < 1.0:
        if link.execute(Intent("divert", "oracle", n, e)):
            oracle.target = i


__all__ = ["FlightOutcome", "fly_day"]
