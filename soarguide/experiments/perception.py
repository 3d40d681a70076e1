"""What the aircraft's camera reports in the paper's idealised flight simulation (section 6.2).

Every cloud within +-hfov/2 of the heading and within visibility is seen at
its true bearing and elevation (``SkyMap.add_sightings``); while circling
the aircraft sees all around.  Only the paper's Table 10 flights use it:
the Monte Carlo sees through the configured camera, grid and a detector
with measured score distributions (``soarguide.experiments.detector_model``).
"""

from __future__ import annotations

import numpy as np

from soarguide.sim.scenario import Scenario
from soarguide.sim.world import World
from soarguide.skymap import SkyMap


class Perception:
    def __init__(self, sc: Scenario, rng: np.random.Generator | None = None) -> None:
        self.hfov = sc.glider.camera_hfov_deg
        self.visibility = sc.visibility_m

    def _sightings(self, world: World, x: float, y: float, alt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bearing, elevation, strength) arrays of the clouds within visibility."""
        cx, cy, strength = world.cloud_arrays()
        dx, dy = cx - x, cy - y
        d = np.hypot(dx, dy)
        near = d <= self.visibility
        bearing = np.degrees(np.arctan2(dx[near], dy[near])) % 360.0
        elev = np.degrees(np.arctan2(world.cloud_base_agl_m - alt, np.maximum(d[near], 1.0)))
        return bearing, elev, strength[near]

    def observe(self, sky: SkyMap, world: World, t: float, x: float, y: float, alt: float, heading: float,
                full_circle: bool = False) -> None:
        """One look ahead (or all around while circling) into the sky map."""
        bearing, elev, strength = self._sightings(world, x, y, alt)
        half = 180.0 if full_circle else self.hfov / 2.0
        rel = (bearing - heading + 180.0) % 360.0 - 180.0
        keep = np.ones(len(rel), bool) if full_circle else np.abs(rel) <= half
        right = heading - half + 360.0 if full_circle else heading + half
        sky.add_sightings(t, heading - half, right, bearing[keep], elev[keep], strength[keep],
                          viewpoint=(y, x, alt))
