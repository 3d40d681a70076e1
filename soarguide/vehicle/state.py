"""What the vehicle's telemetry says, in one record (``VehicleState``), filled by ``telemetry.py``."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from soarguide.geo import GeoOrigin
from soarguide.geofence import Fence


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
    fence: Fence | None = None            # the autopilot's fence zones (polygons, circles), metres from home
    target_lat_deg: float = math.nan      # POSITION_TARGET_GLOBAL_INT: where the position controller is going
    target_lon_deg: float = math.nan
    target_t: float = 0.0                 # CLOCK_MONOTONIC of the last one
    fence_read: bool = False              # whether the fence zones have been asked for (once home is known)
    vario_mps: float = math.nan      # VFR_HUD climb: barometric (PX4) or ArduSoar's netto (ArduPlane)
    home_source: str = ""
    firmware: str = "generic"        # from the heartbeat: px4, ardupilot, generic
    firmware_mode: str = "UNKNOWN"   # the firmware's own mode name (soarguide.vehicle.modes)
    wind_n_mps: float = math.nan     # the autopilot's wind estimate, m/s the air moves toward (soarguide.vehicle.wind)
    wind_e_mps: float = math.nan
    wind_t: float = 0.0              # CLOCK_MONOTONIC of the last estimate
    wind_source: str = ""            # the message it came in: WIND (ArduPilot) or WIND_COV (PX4)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["home"] = None if self.home is None else asdict(self.home)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
