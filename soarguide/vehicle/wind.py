"""The autopilot's wind estimate, from each firmware's own message: pure functions, fields in, (north, east)
out, in m/s toward which the air moves (the convention of ``guidance.Inputs.wind_ne_mps``).

- ArduPilot sends WIND (ardupilotmega.xml, id 168) in its EXTRA3 stream group (SRn_EXTRA3, 1 Hz by default on
  ArduPlane; ``GCS_MAVLink_Parameters.cpp`` STREAM_EXTRA3_msgs).  ``GCS_MAVLINK_Plane::send_wind``
  (``ArduPlane/GCS_MAVLink_Plane.cpp``): ``direction = degrees(atan2f(-wind.y, -wind.x))``, the direction the
  wind comes FROM, not wrapped (-180..180], ``speed = wind.length()``, ``speed_z = wind.z`` (0 from EKF2/3),
  with ``wind = AP::ahrs().wind_estimate()`` the NED velocity of the air.  Plane sends it with no validity
  check, so an all-zero estimate is no evidence of calm.
- PX4 sends WIND_COV (common.xml, id 231; ``src/modules/mavlink/streams/WIND_COV.hpp``) from the ``wind``
  topic when it updates (EKF2 publishes it only while its wind states are active):
  ``wind_x = windspeed_north``, ``wind_y = windspeed_east`` (the air's velocity, toward), ``var_horiz =
  variance_north + variance_east`` (in (m/s)^2, although the MAVLink text says m/s).  It never sends WIND.
"""

from __future__ import annotations

import math
from typing import Any

WIND_MESSAGES = ("WIND", "WIND_COV")
MAX_PLAUSIBLE_MPS = 60.0      # beyond this an estimate is taken for garbage, not wind


def wind_ne_from(message: str, fields: dict[str, Any]) -> tuple[float, float]:
    """(north, east) m/s the air moves toward, from one WIND or WIND_COV message's fields; ValueError for a
    message that carries no usable estimate (non-finite, implausible)."""
    if message == "WIND":
        # ArduPilot: direction the wind comes from, so the air moves toward direction + 180.
        came_from = math.radians(float(fields["direction"]))
        speed = float(fields["speed"])
        n, e = -speed * math.cos(came_from), -speed * math.sin(came_from)
    elif message == "WIND_COV":
        n, e = float(fields["wind_x"]), float(fields["wind_y"])
    else:
        raise ValueError(f"not a wind message: {message}")
    if not (math.isfinite(n) and math.isfinite(e)) or math.hypot(n, e) > MAX_PLAUSIBLE_MPS:
        raise ValueError(f"{message}: no usable estimate ({n!r}, {e!r})")
    return n, e


def wind_from_deg(north_mps: float, east_mps: float) -> float:
    """The direction the wind comes from, degrees clockwise from north in [0, 360) (how a pilot says it)."""
    return math.degrees(math.atan2(-east_mps, -north_mps)) % 360.0
