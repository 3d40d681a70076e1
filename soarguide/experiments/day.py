"""Soaring-day scenarios (sky regimes) and the random days the Monte Carlo draws from them.

A day scenario file (``config/scenarios/<name>.toml`` with ``model =
"soaring-day"``) gives every figure with its unit; each file's comments say
where its numbers come from.  Each Monte Carlo flight draws one day: cloud
base, w*, wind, forecast error, and the thermal columns (Poisson in space
and in birth time, so the sky is in steady state at release), then flies
it once per strategy (a paired comparison: every strategy meets the same
sky and the same aircraft).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from soarguide.settings import ConfigError, param, read_toml
from soarguide.sim.airframe import POLARS, Polar
from soarguide.sim.air import (Atmosphere, Columns, cloud_size_factor, environment_sink_mps,
                                             mean_radius_m)
from soarguide.sim.scenario import load_scenario_as, scenario_path

DIAMETER_SIGMA = 0.4    # log-normal spread of cloud diameters (an assumption, stated)
# The height, as a share of the day's zi, at which Allen's Eq. 20 gives the sky's column density: the sky is the
# day's alone, the same for every aircraft and envelope (a choice, stated: Allen's density falls with height as
# thermals merge; 0.4 zi is where the reference sheet quotes it, between the low and the high envelopes).
DENSITY_REFERENCE_ZI = 0.4
STRATEGIES = ("direct", "heading-only", "ranked-grid", "ranked", "scan-first", "cloud-oracle", "oracle")
# Release bands: (SOAR_ALT_CUTOFF = release, SOAR_ALT_MIN = floor, SOAR_ALT_MAX = thermalling ceiling), m.
RELEASE_BANDS = {
    "ardusoar": (250.0, 50.0, 350.0),   # libraries/AP_Soaring/AP_Soaring.cpp defaults
    "paper": (185.0, 100.0, 1000.0),    # the paper's section 6.2 (release 185 m, floor 100 m; its 1000 m ceiling)
}


@dataclass(frozen=True)
class AirParams:
    cloud_base_min_m: float = param(1000.0, "m", "cloud base (= convective layer depth zi) drawn from here ...",
                                    min=100.0, max=5000.0)
    cloud_base_max_m: float = param(2000.0, "m", "... to here, uniformly", min=100.0, max=5000.0)
    wstar_min_mps: float = param(1.5, "m/s", "convective velocity scale w* drawn from here ...", min=0.0, max=10.0)
    wstar_max_mps: float = param(2.5, "m/s", "... to here, uniformly", min=0.0, max=10.0)
    wind_min_mps: float = param(0.0, "m/s", "wind speed drawn from here ...", min=0.0, max=30.0)
    wind_max_mps: float = param(5.0, "m/s", "... to here, uniformly, from a uniform direction", min=0.0, max=30.0)
    rise_mps: float = param(2.5, "m/s", "a column's rise speed, for its downwind lean (SITL uses the thermal "
                            "strength)", min=0.1, max=20.0)
    lean: str = param("plume", "-", "where a column's lift is relative to its cloud in the wind: 'plume' (a fixed "
                      "ground source, the column leaning downwind at wind / rise speed: ArduPilot SITL's "
                      "get_local_updraft, V) or 'drift' (the thermal drifts with the wind as its cloud does, no "
                      "offset in a uniform wind: the FAA Glider Flying Handbook's and pilots' account, S)",
                      choices=("plume", "drift"))
    forecast_error_sd: float = param(0.1, "-", "relative error of the cloud base the operator configures "
                                     "(ranking.cloud_base_agl_m) against the truth", min=0.0, max=1.0)

    def check(self) -> None:
        for lo, hi in (("cloud_base_min_m", "cloud_base_max_m"), ("wstar_min_mps", "wstar_max_mps"),
                       ("wind_min_mps", "wind_max_mps")):
            if getattr(self, lo) > getattr(self, hi):
                raise ConfigError(f"air.{lo}: must not exceed air.{hi}")


@dataclass(frozen=True)
class ColumnParams:
    thermal_density_per_km2: float = param(0.0, "1/km^2", "thermal columns lifting at any moment per km^2; 0: "
                                           "Allen's Eq. 20, N/A = 0.6 / (zi r2), at the release band's middle "
                                           "height", min=0.0, max=50.0)
    density_factor: float = param(1.0, "-", "multiplies the density (a regime's weaker or stronger convection)",
                                  min=0.0, max=10.0)
    cumulus_cover: float = param(0.33, "-", "share of the sky covered by cumulus: the share of columns with a cloud "
                                 "follows from it (cover / cloud area / column density); 0: a blue day",
                                 min=0.0, max=1.0)
    lifetime_median_s: float = param(1200.0, "s", "median life of a column and its cloud (log-normal)",
                                     min=60.0, max=36000.0)
    lifetime_sigma: float = param(0.5, "-", "log-normal sigma of the life", min=0.0, max=3.0)
    lift_share: float = param(0.7, "-", "share of the life with lift (the cloud is passive after it)",
                              min=0.05, max=1.0)
    cloud_on_share: float = param(0.2, "-", "share of the life before the cloud forms", min=0.0, max=0.95)
    cloud_diameter_median_m: float = param(800.0, "m", "median cloud diameter (log-normal, sigma 0.4)",
                                           min=50.0, max=20000.0)
    wgain_min: float = param(0.7, "-", "per-column strength multiplier, uniform from here ...", min=0.0, max=5.0)
    wgain_max: float = param(1.3, "-", "... to here (NREL/SSRS's choice)", min=0.0, max=5.0)
    rgain_min: float = param(0.8, "-", "per-column radius multiplier, uniform from here ...", min=0.1, max=5.0)
    rgain_max: float = param(1.2, "-", "... to here (NREL/SSRS's choice)", min=0.1, max=5.0)
    dead_cloud_density_per_km2: float = param(0.0, "1/km^2", "extra passive clouds with no lift (an "
                                              "overdeveloped sky's remnants)", min=0.0, max=20.0)
    cloud_placement: str = param("random", "-", "which columns carry a cloud: 'random' (independent of strength) "
                                 "or 'strength' (the strongest ones: forced and active cumulus form where thermals "
                                 "reach the condensation level, Stull 1985, V qualitative; the extreme of that "
                                 "tendency, an assumption)", choices=("random", "strength"))

    def check(self) -> None:
        if self.cloud_on_share >= self.lift_share and self.cumulus_cover > 0:
            raise ConfigError("columns.cloud_on_share: must be below columns.lift_share (a cloud forms while "
                              "its column lifts)")
        if self.wgain_min > self.wgain_max or self.rgain_min > self.rgain_max:
            raise ConfigError("columns.wgain_min/rgain_min: must not exceed the matching _max")


@dataclass(frozen=True)
class AirframeParams:
    polar: str = param("sitl-soaring", "-", "speed polar (SOAR_POLAR_CD0/B/K): " + ", ".join(POLARS),
                       choices=tuple(POLARS))
    cruise_speed_mps: float = param(10.0, "m/s", "airspeed while gliding and thermalling (AIRSPEED_CRUISE)",
                                    min=3.0, max=60.0)
    thermal_bank_deg: float = param(30.0, "deg", "SOAR_THML_BANK (ArduSoar default 30)", min=10.0, max=60.0)
    sink_spread: float = param(0.05, "-", "per-flight relative spread of the sink (airframe, trim, payload)",
                               min=0.0, max=0.5)

    def polar_params(self) -> Polar:
        return POLARS[self.polar]


@dataclass(frozen=True)
class EnvelopeParams:
    """The operator's envelope: ArduSoar's heights, the motor, and the camera's mounting.  A height of 0 takes
    the ``release`` preset's."""
    release_m: float = param(0.0, "m", "height at release, and SOAR_ALT_CUTOFF (where a motor stops); 0: the "
                             "preset's", min=0.0, max=10000.0)
    alt_min_m: float = param(0.0, "m", "SOAR_ALT_MIN: the floor (a motor starts below it); 0: the preset's",
                             min=0.0, max=10000.0)
    alt_max_m: float = param(0.0, "m", "SOAR_ALT_MAX: thermalling stops here; 0: the preset's", min=0.0, max=10000.0)
    motor: bool = param(False, "-", "a motor glider: below SOAR_ALT_MIN the motor climbs back to SOAR_ALT_CUTOFF "
                        "(ArduSoar's rule), so the flight lasts until max_flight_s and motor time is the figure")
    motor_climb_mps: float = param(2.0, "m/s", "climb rate under motor", min=0.1, max=50.0)
    camera_pitch_deg: float = param(12.0, "deg", "camera mount pitch above the body's axis (camera.mount_pitch_deg)",
                                    min=-30.0, max=90.0)
    camera_hfov_deg: float = param(60.0, "deg", "camera horizontal field of view (camera.hfov_deg)", min=10.0,
                                   max=170.0)


@dataclass(frozen=True)
class DayScenario:
    name: str = param("", "-", "scenario name", required=True)
    model: str = param("soaring-day", "-", "marks a soaring-day scenario", choices=("soaring-day",))
    description: str = param("", "-", "what the regime is")
    finish_north_m: float = param(10000.0, "m", "the operator's mission waypoint F, north of the start S",
                                  min=-1e6, max=1e6)
    finish_east_m: float = param(0.0, "m", "F, east of S", min=-1e6, max=1e6)
    release: str = param("ardusoar", "-", "release band: " + ", ".join(
        f"{k} (cutoff {v[0]:.0f} m, floor {v[1]:.0f} m, max {v[2]:.0f} m)" for k, v in RELEASE_BANDS.items()),
        choices=tuple(RELEASE_BANDS))
    firmware: str = param("ardupilot", "-", "autopilot personality flown (ArduSoar thermals on ardupilot only)",
                          choices=("ardupilot", "px4"))
    max_flight_s: float = param(3600.0, "s", "flights end here (the figures are capped at it)", min=60.0, max=86400.0)
    margin_m: float = param(8000.0, "m", "the sky is drawn this far around S and F", min=1000.0, max=1e5)
    step_s: float = param(1.0, "s", "physics and autopilot step", min=0.05, max=5.0)
    frame_interval_s: float = param(3.0, "s", "one camera frame into the sky map this often", min=0.1, max=60.0)
    guidance_interval_s: float = param(3.0, "s", "one guidance tick this often", min=0.1, max=60.0)
    geometry: str = param("pixels", "-", "what the simulated detector says of a cloud's place: 'pixels' (its middle "
                          "column and base row with the measured pixel errors, cloud_geometry) or 'tiles' (its "
                          "tiles' geometry only)", choices=("pixels", "tiles"))
    wind_estimate: bool = param(True, "-", "guidance gets the autopilot's wind estimate (to aim upwind of a cloud); "
                                "false: it aims at the cloud")
    detector: str = param("", "-", "score distribution of the simulated detector: a name in config/perception "
                          "or a path; empty: the configured detector.method's")
    air: AirParams = field(default_factory=AirParams)
    columns: ColumnParams = field(default_factory=ColumnParams)
    airframe: AirframeParams = field(default_factory=AirframeParams)
    envelope: EnvelopeParams = field(default_factory=EnvelopeParams)

    @property
    def band(self) -> tuple[float, float, float]:
        """(release = SOAR_ALT_CUTOFF, SOAR_ALT_MIN, SOAR_ALT_MAX) in m: the envelope's, or the preset's."""
        preset, e = RELEASE_BANDS[self.release], self.envelope
        return (e.release_m or preset[0], e.alt_min_m or preset[1], e.alt_max_m or preset[2])

    def check(self) -> None:
        release, floor, ceiling = self.band
        if not floor < release <= ceiling:
            raise ConfigError(f"envelope: needs SOAR_ALT_MIN < release <= SOAR_ALT_MAX, got {floor:g} < "
                              f"{release:g} <= {ceiling:g}")


def is_day_scenario(name_or_path: str) -> bool:
    try:
        return read_toml(scenario_path(name_or_path)).get("model") == "soaring-day"
    except ConfigError:
        return False


def load_day(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> DayScenario:
    """A soaring-day scenario by name or path, with ``KEY=VALUE`` overrides; errors name the field."""
    return load_scenario_as(DayScenario, name_or_path, overrides)


@dataclass
class Day:
    """One drawn day: the air, the configured (forecast) cloud base and the aircraft's sink factor."""

    atmosphere: Atmosphere
    forecast_cloud_base_m: float
    sink_factor: float
    wind_from_deg: float
    wind_mps: float


def column_density_per_km2(c: ColumnParams, zi_m: float, z_m: float) -> float:
    """Columns lifting at any moment per km^2: the scenario's figure, or Allen's Eq. 20 at height z."""
    base = c.thermal_density_per_km2 or 0.6 / (zi_m * float(mean_radius_m(z_m, zi_m))) * 1e6
    return base * c.density_factor


def cloud_share(c: ColumnParams, density_per_km2: float) -> float:
    """Share of columns topped by a cumulus, from the cover: cover / (one cloud's area x column density),
    counting that a cloud shows only ``1 - cloud_on_share`` of its column's life."""
    if c.cumulus_cover <= 0 or density_per_km2 <= 0:
        return 0.0
    # A cloud's mean area over its visible life (it grows and decays) and over the log-normal spread of
    # diameters (E[D^2] = median^2 exp(2 sigma^2)).
    life = c.lifetime_median_s
    phase_s = np.linspace(c.cloud_on_share, 1.0, 401) * life
    size = cloud_size_factor(phase_s, np.float64(c.cloud_on_share * life), np.float64(c.lift_share * life),
                             np.float64(life))
    area_km2 = math.pi * (c.cloud_diameter_median_m / 2000.0) ** 2 * float(np.mean(size ** 2)) \
        * math.exp(2.0 * DIAMETER_SIGMA ** 2)
    visible = (1.0 - c.cloud_on_share) / c.lift_share      # cloud-visible time per lifting time
    return min(1.0, c.cumulus_cover / (area_km2 * density_per_km2 * visible))


def random_day(sc: DayScenario, rng: np.random.Generator) -> Day:
    a, c = sc.air, sc.columns
    zi = rng.uniform(a.cloud_base_min_m, a.cloud_base_max_m)
    wstar = rng.uniform(a.wstar_min_mps, a.wstar_max_mps)
    wind = rng.uniform(a.wind_min_mps, a.wind_max_mps)
    wind_from = rng.uniform(0.0, 360.0)
    to = math.radians(wind_from + 180.0)
    wind_n, wind_e = wind * math.cos(to), wind * math.sin(to)
    n0, n1 = min(0.0, sc.finish_north_m) - sc.margin_m, max(0.0, sc.finish_north_m) + sc.margin_m
    e0, e1 = min(0.0, sc.finish_east_m) - sc.margin_m, max(0.0, sc.finish_east_m) + sc.margin_m
    area_km2 = (n1 - n0) * (e1 - e0) / 1e6
    # Steady state: columns are born at a constant rate so that thermal_density lift at any moment;
    # births span one longest life before release to the end of the longest flight.
    mean_life = c.lifetime_median_s * math.exp(c.lifetime_sigma ** 2 / 2.0)
    lift_life = mean_life * c.lift_share
    t0, t1 = -4.0 * mean_life, sc.max_flight_s
    release, floor, _ = sc.band
    density = column_density_per_km2(c, zi, DENSITY_REFERENCE_ZI * zi)
    rate = density * area_km2 / lift_life          # births per second
    n = rng.poisson(rate * (t1 - t0))
    life = c.lifetime_median_s * np.exp(c.lifetime_sigma * rng.standard_normal(n))
    draw = rng.random(n)
    cols = dict(
        trigger_n=rng.uniform(n0, n1, n), trigger_e=rng.uniform(e0, e1, n), born_s=rng.uniform(t0, t1, n),
        life_s=life, lift_share=np.full(n, c.lift_share),
        wgain=rng.uniform(c.wgain_min, c.wgain_max, n), rgain=rng.uniform(c.rgain_min, c.rgain_max, n),
        cloud_diameter_m=c.cloud_diameter_median_m * np.exp(DIAMETER_SIGMA * rng.standard_normal(n)))
    share = cloud_share(c, density)
    if c.cloud_placement == "strength":
        # The same share of columns, the strongest ones (ties cannot happen: wgain is continuous).
        cloudy = cols["wgain"] >= np.quantile(cols["wgain"], 1.0 - share) if n and share > 0 else np.zeros(n, bool)
    else:
        cloudy = draw < share
    cols["cloud_on_share"] = np.where(cloudy, c.cloud_on_share, np.inf)
    # Dead clouds: remnants with no column under them, present from release and drifting with the wind.  They
    # are placed over the sky plus the stretch upwind that drifts over it during the flight, so their density
    # there stays the regime's; each trigger is set back by its lean, so the cloud itself starts at the point.
    if c.dead_cloud_density_per_km2 > 0:
        span_n, span_e = wind_n * sc.max_flight_s, wind_e * sc.max_flight_s
        dn0, dn1 = n0 - max(0.0, span_n), n1 - min(0.0, span_n)
        de0, de1 = e0 - max(0.0, span_e), e1 - min(0.0, span_e)
        m = rng.poisson(c.dead_cloud_density_per_km2 * (dn1 - dn0) * (de1 - de0) / 1e6)
        lean_s = zi / a.rise_mps if a.lean == "plume" else 0.0
        extra = dict(trigger_n=rng.uniform(dn0, dn1, m) - wind_n * lean_s,
                     trigger_e=rng.uniform(de0, de1, m) - wind_e * lean_s,
                     born_s=np.zeros(m), life_s=np.full(m, sc.max_flight_s + 1.0), lift_share=np.full(m, 1e-9),
                     cloud_on_share=np.zeros(m), wgain=np.ones(m), rgain=np.ones(m),
                     cloud_diameter_m=c.cloud_diameter_median_m * np.exp(DIAMETER_SIGMA * rng.standard_normal(m)))
        cols = {k: np.concatenate([cols[k], extra[k]]) for k in cols}
    columns = Columns(**cols)
    # Allen's environment sink at the glider's heights, for the day's column density.
    env = environment_sink_mps(0.5 * (release + floor), zi, wstar, density) if density > 0 else 0.0
    atmosphere = Atmosphere(zi, wstar, wind_n, wind_e, columns, env_sink_mps=env, rise_mps=a.rise_mps, lean=a.lean)
    forecast = zi * max(0.3, 1.0 + a.forecast_error_sd * rng.standard_normal())
    sink_factor = max(0.5, 1.0 + sc.airframe.sink_spread * rng.standard_normal())
    return Day(atmosphere, forecast, sink_factor, wind_from, wind)
