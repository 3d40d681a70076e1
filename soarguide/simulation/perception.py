"""What the aircraft's camera reports about the world's clouds.

Two models:

- ``exact`` (the paper's idealised simulation): every cloud within +-hfov/2
  of the heading and within visibility is seen at its true bearing and
  elevation (``SkyMap.add_sightings``);
- ``camera``: clouds land in the detector's 4 x 4 quadrant grid of the
  real camera model (vertical field of view and horizon row included) and
  go through ``SkyMap.add_with_pose`` exactly like live detections.  A cloud's
  quadrant is detected with probability ``true_positive_rate``; an empty
  analysed quadrant is flagged with ``false_positive_rate``.  These rates come
  from the evaluation of the detector on real frames.
"""

from __future__ import annotations

import math

import numpy as np

from soarguide.camera import CameraModel
from soarguide.pose import Pose
from soarguide.settings import CameraSettings
from soarguide.simulation.scenario import Scenario
from soarguide.simulation.world import World
from soarguide.skymap import Observation, SkyMap

GRID_ROWS, GRID_COLS, EXCLUDED_ROWS = 4, 4, 1
FALSE_POSITIVE_STRENGTH = 10.0   # primitives of a spurious detection


class Perception:
    def __init__(self, sc: Scenario, rng: np.random.Generator | None = None) -> None:
        self.mode = sc.perception
        self.hfov = sc.glider.camera_hfov_deg
        self.visibility = sc.visibility_m
        self.tpr = sc.true_positive_rate
        self.fpr = sc.false_positive_rate
        self.rng = rng or np.random.default_rng(0)
        self.camera = CameraModel(CameraSettings(hfov_deg=min(self.hfov, 170.0)))
        # Row boundaries in elevation (level flight, image centre column).
        v = np.arange(GRID_ROWS + 1) * self.camera.height / GRID_ROWS
        _, self.row_edges = self.camera.ray_angles(np.full_like(v, self.camera.width / 2.0), v)
        self.analysed = np.zeros((GRID_ROWS, GRID_COLS), bool)
        self.analysed[: GRID_ROWS - EXCLUDED_ROWS] = True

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
        if self.mode == "exact":
            half = 180.0 if full_circle else self.hfov / 2.0
            rel = (bearing - heading + 180.0) % 360.0 - 180.0
            keep = np.ones(len(rel), bool) if full_circle else np.abs(rel) <= half
            right = heading - half + 360.0 if full_circle else heading + half
            sky.add_sightings(t, heading - half, right, bearing[keep], elev[keep], strength[keep],
                              viewpoint=(y, x, alt))
            return
        n_frames = int(math.ceil(360.0 / self.hfov)) if full_circle else 1
        rows = np.searchsorted(-self.row_edges, -elev) - 1
        col_width = self.hfov / GRID_COLS
        for k in range(n_frames):
            h = heading + k * self.hfov
            rel = (bearing - h + 180.0) % 360.0 - 180.0
            visible = (np.abs(rel) < self.hfov / 2.0) & (rows >= 0) & (rows < GRID_ROWS - EXCLUDED_ROWS)
            cols = np.clip(((rel + self.hfov / 2.0) // col_width).astype(int), 0, GRID_COLS - 1)
            score = np.zeros((GRID_ROWS, GRID_COLS))
            hit = np.zeros((GRID_ROWS, GRID_COLS), bool)
            hit[rows[visible], cols[visible]] = True
            detected = visible & (self.rng.random(len(rel)) < self.tpr)
            np.add.at(score, (rows[detected], cols[detected]), strength[detected])
            false = (~hit) & self.analysed & (self.rng.random((GRID_ROWS, GRID_COLS)) < self.fpr)
            score[false] = FALSE_POSITIVE_STRENGTH
            sky.add_with_pose(Observation(t, score, self.analysed), Pose(t, h % 360.0, alt_m=alt, north_m=y, east_m=x))
