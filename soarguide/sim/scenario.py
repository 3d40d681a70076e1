"""Flight-simulation scenarios (paper section 6.2) as validated TOML.

Every number of the model is a scenario parameter with its unit, defaulting
to the paper's figures.  Coordinates are metres east and north of the start
S; bearings are degrees clockwise from north.  Files live in
``config/scenarios/``; ``load_scenario`` takes a name from there or a path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from soarguide.resources import resolve_user_path, shipped_path
from soarguide.settings import ConfigError, RankingSettings, SkyMapSettings, build, param, read_toml

SCENARIO_DIR = shipped_path("config/scenarios")
STRATEGIES = ("direct", "heading-only", "ranked", "scan-first")


@dataclass(frozen=True)
class GliderParams:
    speed_mps: float = param(13.6, "m/s", "mean airspeed while gliding (paper)", min=1.0, max=100.0, min_exclusive=True)
    speed_sd_mps: float = param(4.204, "m/s", "standard deviation of the speed (Monte Carlo only)", min=0.0, max=50.0)
    sink_mps: float = param(0.367, "m/s", "mean sink rate while gliding (paper)", min=0.001, max=20.0)
    sink_sd_mps: float = param(0.0048, "m/s", "standard deviation of the sink rate (Monte Carlo only)", min=0.0, max=5.0)
    start_alt_m: float = param(185.0, "m", "altitude at S: SOAR_ALT_CUTOFF, where the motor stops", min=0.0, max=10000.0)
    alt_min_m: float = param(100.0, "m", "SOAR_ALT_MIN: engine-off flight ends here", min=0.0, max=10000.0)
    alt_max_m: float = param(1000.0, "m", "SOAR_ALT_MAX: thermalling stops here", min=1.0, max=20000.0)
    motor: bool = param(False, "-", "sim-vehicle: at SOAR_ALT_MIN the motor climbs back to SOAR_ALT_CUTOFF "
                        "(ArduSoar stage 2) instead of ending the engine-off flight")
    motor_climb_mps: float = param(2.0, "m/s", "climb rate under motor", min=0.1, max=50.0)
    rotation_s: float = param(2.5, "s", "time of a 360 deg rotation on the spot for an overview (paper Table 10)", min=0.0, max=600.0)
    camera_hfov_deg: float = param(60.0, "deg", "forward camera field of view (+-30 deg)", min=1.0, max=360.0)


@dataclass(frozen=True)
class ThermalType:
    climb_mps: float = param(0.293, "m/s", "mean climb rate while circling", min=0.0, max=20.0)
    climb_sd_mps: float = param(0.0102, "m/s", "standard deviation of the climb rate", min=0.0, max=5.0)
    top_m: float = param(300.0, "m", "altitude where the thermal stops lifting", min=1.0, max=20000.0)


@dataclass(frozen=True)
class ThermalSpec:
    east_m: float = param(0.0, "m", "thermal centre east of S", min=-1e6, max=1e6, required=True)
    north_m: float = param(0.0, "m", "thermal centre north of S", min=-1e6, max=1e6, required=True)
    type: int = param(1, "-", "1: weak, to 300 m; 2: strong, to 800 m and higher", min=1, max=2)
    radius_m: float = param(150.0, "m", "an aircraft passing this close notices the climb and centres it", min=1.0, max=5000.0)
    cloud: bool = param(True, "-", "a cumulus marks this thermal")
    cloud_strength: float = param(20.0, "primitives", "detector evidence of the marking cloud", min=0.0, max=1000.0)


@dataclass(frozen=True)
class CloudSpec:
    """A cloud with no thermal under it (decaying cumulus, or a false sighting)."""

    east_m: float = param(0.0, "m", "cloud centre east of S", min=-1e6, max=1e6, required=True)
    north_m: float = param(0.0, "m", "cloud centre north of S", min=-1e6, max=1e6, required=True)
    strength: float = param(20.0, "primitives", "detector evidence", min=0.0, max=1000.0)


@dataclass(frozen=True)
class Scenario:
    name: str = param("", "-", "scenario name", required=True)
    description: str = param("", "-", "what the scenario shows")
    strategy: str = param("ranked", "-", "guidance strategy", choices=STRATEGIES, required=True)
    finish_east_m: float = param(0.0, "m", "F, east of S", min=-1e6, max=1e6, required=True)
    finish_north_m: float = param(10000.0, "m", "F, north of S", min=-1e6, max=1e6, required=True)
    stop_at_finish: bool = param(True, "-", "the flight ends on reaching F (glide-on figures are reported too)")
    cloud_base_agl_m: float = param(1000.0, "m", "cloud base above the ground", min=10.0, max=10000.0)
    perception: str = param("exact", "-", "'exact': clouds seen at their true bearing and elevation within "
                            "+-hfov/2 (the paper's idealised simulation; the Monte Carlo's soaring-day scenarios see "
                            "through the configured camera instead)", choices=("exact",))
    visibility_m: float = param(20000.0, "m", "clouds farther than this are not seen", min=100.0, max=1e6)
    decision_interval_s: float = param(10.0, "s", "guidance re-evaluates the target this often", min=0.5, max=3600.0)
    max_flight_s: float = param(20000.0, "s", "safety stop of the simulation", min=10.0, max=1e6)
    glider: GliderParams = field(default_factory=GliderParams)
    type1: ThermalType = field(default_factory=ThermalType)
    type2: ThermalType = field(default_factory=lambda: ThermalType(0.739, 0.0172, 800.0))
    thermals: tuple[ThermalSpec, ...] = param((), "-", "thermals ([[thermals]] tables)")
    clouds: tuple[CloudSpec, ...] = param((), "-", "clouds without thermals ([[clouds]] tables)")
    veils: tuple[CloudSpec, ...] = param((), "-", "thin veils ([[veils]] tables): rendered by the simulated camera, "
                                         "no lift, and the detector should not take them for cumulus")
    ranking: RankingSettings = field(default_factory=RankingSettings)
    skymap: SkyMapSettings = field(default_factory=SkyMapSettings)

    def check(self) -> None:
        g = self.glider
        if not g.alt_min_m < g.alt_max_m:
            raise ConfigError("glider.alt_min_m: must be below glider.alt_max_m")
        if g.start_alt_m < g.alt_min_m:
            raise ConfigError("glider.start_alt_m: must not be below glider.alt_min_m")

    def thermal_type(self, kind: int) -> ThermalType:
        return self.type1 if kind == 1 else self.type2


def scenario_path(name_or_path: str) -> Path:
    """A scenario file by name (``config/scenarios/NAME.toml``) or by path; ConfigError listing the known ones."""
    path = resolve_user_path(name_or_path)
    if not path.suffix:
        candidate = SCENARIO_DIR / f"{name_or_path}.toml"
        if candidate.exists() or not path.exists():
            path = candidate
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))) if SCENARIO_DIR.is_dir() else ""
        raise ConfigError(f"scenario {name_or_path!r} not found" + (f" (known: {known})" if known else ""))
    return path


def load_scenario_as(cls: type, name_or_path: str, overrides: list[str] | tuple[str, ...] = ()):
    """A scenario file built as ``cls``, with ``KEY=VALUE`` overrides; errors name the file and the field."""
    from soarguide.settings import merge_override, parse_override
    path = scenario_path(name_or_path)
    raw = read_toml(path)
    for text in overrides:
        p, v = parse_override(text)
        merge_override(raw, p, v)
    try:
        return build(cls, raw)
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: {exc}") from None


def load_scenario(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """A paper-style scenario (Table 10 flights, closed-loop worlds) by name or path."""
    return load_scenario_as(Scenario, name_or_path, overrides)
