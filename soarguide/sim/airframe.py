"""The glider's speed polar: ArduSoar's sink model (``libraries/AP_Soaring/Variometer.cpp``).

``calculate_aircraft_sinkrate``: with K = 2 m g / (rho S) (m^2/s^2),
CL0 = K / V^2 and sink(V, bank) = V (CD0 / CL0 + B CL0 / cos^2 bank), where
the firmware uses the small-angle series cos(bank) ~ 1 - bank^2 / 2; the
airspeed is floored at sqrt(K / 1.5) (CLmax = 1.5).  The same formula gives
the expected thermalling sink at SOAR_THML_BANK, which ArduSoar's entry and
exit rules compare netto against.

Polars (``POLARS``) are the ones of the reference sheet, each from a
parameter file: ArduSoar's defaults, the SITL soaring plane
(``Tools/autotest/default_params/plane-soaring.parm``) and the Radian Pro
of the RSS-2018 ArduSoar/POMDSoar flights (microsoft/Frigatebird
``RSS-2018_Radian_Pro_parameters.param``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G = 9.81


@dataclass(frozen=True)
class Polar:
    cd0: float          # SOAR_POLAR_CD0, zero-lift drag coefficient
    b: float            # SOAR_POLAR_B, induced-drag factor
    k: float            # SOAR_POLAR_K, 2 m g / (rho S), m^2/s^2

    @property
    def min_speed_mps(self) -> float:
        """The floor ArduSoar applies to the airspeed (CLmax = 1.5)."""
        return math.sqrt(self.k / 1.5)

    def sink_mps(self, speed_mps: float, bank_deg: float = 0.0) -> float:
        """Still-air sink rate (m/s, positive down) at a true airspeed and bank, as the firmware computes it."""
        v = max(speed_mps, self.min_speed_mps)
        cl0 = self.k / (v * v)
        phi = math.radians(bank_deg)
        c = 1.0 - phi * phi / 2.0                     # the firmware's small-angle cos(bank)
        return v * (self.cd0 / cl0 + self.b * cl0 / (c * c))

    def glide_ratio(self, speed_mps: float) -> float:
        return max(speed_mps, self.min_speed_mps) / self.sink_mps(speed_mps)

    def angle_of_attack_deg(self, speed_mps: float, bank_deg: float = 0.0) -> float:
        """The wing's angle of attack from its zero-lift line, for the lift this speed and bank need.

        CL = K / (V^2 cos bank) (the firmware's CL0, per unit load factor); the lift slope is the
        lifting-line one, a = a0 / (1 + a0 / (pi e AR)) with a0 = 2 pi per radian (thin aerofoil), and
        1 / (pi e AR) is the polar's induced-drag factor B itself, so a = 2 pi / (1 + 2 pi B): about
        5.2 per radian for the Radian Pro.  The fuselage datum (and the camera mount's zero) is taken to lie
        along the zero-lift line: an assumption, stated (a real airframe's incidence adds a degree or two).
        """
        v = max(speed_mps, self.min_speed_mps)
        cl = self.k / (v * v) / max(math.cos(math.radians(bank_deg)), 0.2)
        return math.degrees(cl / (2.0 * math.pi / (1.0 + 2.0 * math.pi * self.b)))

    def turn_radius_m(self, speed_mps: float, bank_deg: float) -> float:
        return speed_mps ** 2 / (G * math.tan(math.radians(bank_deg)))


POLARS = {
    "ardusoar-default": Polar(0.027, 0.031, 25.6),
    "sitl-soaring": Polar(0.050, 0.045, 71.1),
    "radian-pro-rss2018": Polar(0.042, 0.033, 40.1),
}
