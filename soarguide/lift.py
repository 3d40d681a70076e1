"""Climb that is lift: the aircraft's own climb, but not what its motor made.

A motor glider climbs under power after take-off and whenever ArduSoar
enables the throttle below SOAR_ALT_MIN (``AP_Soaring::suppress_throttle``),
and for some seconds after the motor stops the aircraft still trades the
speed and attitude of the powered climb for height.  Neither is a thermal:
taken for one, guidance entered THERMALLING just after take-off on a real
ArduPlane ("climbing 0.43 m/s near the target").  So climb counts as lift
only while the throttle is closed and has been for ``MOTOR_SETTLE_S`` flight
seconds; otherwise the lift is 0 (no evidence), not the climb.

The throttle is VFR_HUD's ``throttle`` (percent), which both firmwares send
(ArduPlane ``GCS_MAVLINK_Plane::send_vfr_hud``; PX4 ``VFR_HUD.hpp``).  An
autopilot that sends none (NaN) is taken as having no motor running.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MOTOR_ON_PCT = 5.0      # throttle above this is a running motor (idle and noise stay below it)
MOTOR_SETTLE_S = 8.0    # flight seconds after the motor stops before climb counts as lift again: the
                        # pull-up of the powered climb settling into the glide (a phugoid of a glider at
                        # 15-25 m/s has a period of 20-25 s; its first climbing half-swing is over by then)


@dataclass
class LiftEstimate:
    """Fed once per tick; ``lift_mps`` is what plugins should read as lift (m/s, up positive)."""

    lift_mps: float = 0.0
    motor_running: bool = False
    _motor_stopped_at: float = -math.inf   # flight time the motor was last seen stopping (never: -inf)

    def update(self, t: float, climb_mps: float, throttle_pct: float) -> float:
        """``t``: flight seconds; ``climb_mps``: the aircraft's climb; ``throttle_pct``: 0-100 or NaN."""
        running = math.isfinite(throttle_pct) and throttle_pct > MOTOR_ON_PCT
        if self.motor_running and not running:
            self._motor_stopped_at = t
        self.motor_running = running
        settled = not running and t - self._motor_stopped_at >= MOTOR_SETTLE_S
        self.lift_mps = climb_mps if settled and math.isfinite(climb_mps) else 0.0
        return self.lift_mps
