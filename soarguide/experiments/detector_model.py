"""The simulated detector: what the configured camera and grid would report about the day's clouds.

Each frame, every cloud is an angular box seen from the aircraft: its flat
base at cloud base (``zi``), ``DEPTH_PER_DIAMETER`` of its diameter tall,
spanning the bearings of its width and the elevations from its far base
edge to its near top.  Each analysed tile of the configured grid (the app's
``CameraModel`` with the aircraft's heading, pitch and roll, so a pitched
camera sees what its pose allows) counts as cumuliform when a cloud covers
at least ``COVER_FOR_CUMULIFORM`` of it.  A tile's evidence is then drawn
from the distribution ``soarguide eval --score-distributions`` measured on
real frames for that class (``config/perception/<detector>.json``), so a
better detector moves the Monte Carlo through its real numbers.

Persistence: a detector's hits and misses are not independent from frame to
frame (the same cloud looks the same a second later).  Each cloud, and
each patch of other sky (``BACKGROUND_PATCH_DEG`` of azimuth per grid
row), has a latent look drawn once per flight; a tile's draw is the
quantile ``Phi(rho * look + sqrt(1 - rho^2) * noise)`` where rho is the
frame-to-frame rank correlation measured with the distribution.  Passive
(decaying) clouds look cumuliform to the camera too: telling them apart is
what the detector cannot do, and the overdeveloped regime tests it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.special import ndtr as _phi   # the standard normal CDF (scipy comes with filterpy)

from soarguide.camera import CameraModel
from soarguide.detector.cloud_geometry import (MIN_CLOUD_PIXELS, PIXEL_SIGMA_BASE, PIXEL_SIGMA_U, ROW_SHARE,
                                               SEPARATING_GAP_PX, PixelCloud, clouds_in_tiles, join_near_boxes,
                                               tile_geometry)
from soarguide.pose import Pose
from soarguide.settings import Settings
from soarguide.sim.air import Atmosphere
from soarguide.skymap import Observation, SkyMap

DEPTH_PER_DIAMETER = 0.5        # cumulus humilis to mediocris: about half as tall as wide (an assumption, stated)
COVER_FOR_CUMULIFORM = 0.15     # share of a tile a cloud must cover for the tile to count as cumuliform
BACKGROUND_PATCH_DEG = 15.0
VISIBILITY_M = 20000.0
DEFAULT_CORRELATION = 0.8


class SimulatedDetector:
    def __init__(self, settings: Settings, distribution: dict[str, Any], rng: np.random.Generator,
                 n_columns: int, geometry: str = "pixels") -> None:
        self.camera = CameraModel(settings.camera)
        g = settings.detector.grid
        self.rows, self.cols = g.rows, g.cols
        self.analysed = np.zeros((self.rows, self.cols), bool)
        self.analysed[: self.rows - g.excluded_bottom_rows] = True
        self.q_pos = np.asarray(distribution["cumuliform"]["quantiles"], dtype=np.float64)
        self.q_neg = np.asarray(distribution["other"]["quantiles"], dtype=np.float64)
        rho = distribution.get("frame_to_frame_rank_correlation")
        self.rho = float(rho) if isinstance(rho, (int, float)) and np.isfinite(rho) else DEFAULT_CORRELATION
        self.rng = rng
        self.cloud_look = rng.standard_normal(n_columns)
        self.background_look = rng.standard_normal((int(round(360 / BACKGROUND_PATCH_DEG)), self.rows))
        self._angles: dict[tuple[float, float], Any] = {}
        self.half_view_deg = settings.camera.hfov_deg / 2.0 + abs(settings.camera.mount_yaw_deg) + 30.0
        self.frames = 0
        self.frames_with_lifting_cloud = 0   # frames whose analysed tiles held a reachable cloud that still lifts
        self.reach_m = math.inf                # set by the flight each frame: the glide's still-air reach
        self.cloud_threshold = settings.tracks.tile_evidence
        self.geometry = geometry               # 'pixels': clouds with their pixel geometry; 'tiles': tiles only
        self.last_clouds: tuple[PixelCloud, ...] = ()

    def _grid(self, pitch: float, roll: float):
        key = (round(pitch * 2) / 2, round(roll * 2) / 2)
        a = self._angles.get(key)
        if a is None:
            if len(self._angles) > 2048:
                self._angles.clear()
            a = self.camera.quadrant_angles(self.rows, self.cols, key[0], key[1])
            self._angles[key] = a
        return a

    def _draw(self, quantiles: np.ndarray, look: np.ndarray) -> np.ndarray:
        z = self.rho * look + math.sqrt(max(0.0, 1.0 - self.rho ** 2)) * self.rng.standard_normal(look.shape)
        u = _phi(z)
        return np.interp(u, np.linspace(0.0, 1.0, len(quantiles)), quantiles)

    def frame(self, atmosphere: Atmosphere, t: float, north_m: float, east_m: float, alt_m: float,
              heading_deg: float, pitch_deg: float, roll_deg: float) -> tuple[np.ndarray, np.ndarray]:
        """(evidence, cumuliform truth), each (rows, cols): one frame from this pose.  The frame's clouds with
        their pixel geometry are left in ``last_clouds``."""
        a = self._grid(pitch_deg, roll_deg)
        cn, ce, size, active, col = atmosphere.clouds(t)
        truth = np.zeros((self.rows, self.cols), bool)
        best_look = np.full((self.rows, self.cols), -np.inf)
        boxes = None
        if len(cn):
            dn, de = cn - north_m, ce - east_m
            d = np.hypot(dn, de)
            rel = (np.degrees(np.arctan2(de, dn)) - heading_deg + 180.0) % 360.0 - 180.0
            half = np.degrees(np.arctan2(size / 2.0, np.maximum(d, 1.0)))
            # Only clouds that can reach into the frame (a margin for roll).
            in_view = (d < VISIBILITY_M) & (size > 0) & (np.abs(rel) - half < self.half_view_deg)
            rel, half, d, size, col = rel[in_view], half[in_view], d[in_view], size[in_view], col[in_view]
            active = active[in_view]
            up = atmosphere.zi_m - alt_m
            el_lo = np.degrees(np.arctan2(up, d + size / 2.0))
            el_hi = np.degrees(np.arctan2(up + DEPTH_PER_DIAMETER * size, np.maximum(d - size / 2.0, 1.0)))
            t_lo = np.minimum(a.left, a.right)[..., None]
            t_hi = np.maximum(a.left, a.right)[..., None]
            e_lo, e_hi = a.elevation_low[..., None], a.elevation_high[..., None]
            az = np.clip(np.minimum(t_hi, rel + half) - np.maximum(t_lo, rel - half), 0.0, None)
            el = np.clip(np.minimum(e_hi, el_hi) - np.maximum(e_lo, el_lo), 0.0, None)
            share = az * el / np.maximum((t_hi - t_lo) * (e_hi - e_lo), 1e-9)       # (rows, cols, clouds)
            covers = share >= COVER_FOR_CUMULIFORM
            truth = covers.any(axis=2)
            boxes = (share, rel, el_lo, el_hi, half)
            if (covers[self.analysed][:, active & (d <= self.reach_m)]).any():
                self.frames_with_lifting_cloud += 1
            if truth.any():
                looks = np.where(covers, self.cloud_look[col][None, None, :], -np.inf)
                best_look = looks.max(axis=2)
        evidence = np.zeros((self.rows, self.cols))
        m = self.analysed & truth
        if m.any():
            evidence[m] = self._draw(self.q_pos, best_look[m])
        m = self.analysed & ~truth
        if m.any():
            absolute = (heading_deg + a.centre) % 360.0
            patch = (absolute // BACKGROUND_PATCH_DEG).astype(int) % self.background_look.shape[0]
            rows = np.broadcast_to(np.arange(self.rows)[:, None], patch.shape)
            evidence[m] = self._draw(self.q_neg, self.background_look[patch[m], rows[m]])
        self.frames += 1
        self.last_clouds = self._clouds(evidence, boxes, pitch_deg, roll_deg)
        return evidence, truth

    def _clouds(self, evidence: np.ndarray, boxes, pitch_deg: float, roll_deg: float) -> tuple[PixelCloud, ...]:
        """The clouds the real pipeline would report (``cloud_geometry``): the flagged tiles grouped as
        ``clouds_in_tiles`` groups them; within a group, the true clouds in its tiles, each the bounding box of
        its angular box projected through the camera model and cut to the group's tiles, are one measured
        cloud when their boxes lie closer than the separating gap (``cloud_parts``: pixels cannot tell
        clouds that touch in the image apart) and separate clouds otherwise.  Each measured cloud has its
        members' geometry as the pixels would give it: the middle column weighted by visible area, the width
        over all of them, the base the lowest row under ``ROW_SHARE`` of that width; then the pixel errors
        measured on rendered skies (``PIXEL_SIGMA_U``, ``PIXEL_SIGMA_BASE``).  A group no cloud covers (a
        false detection) gets its tiles' geometry.  The base is seen as the real measurement sees it: within
        the group's tiles, or at their lower edge when the tile below is sky the detector did not flag; not at
        all when it lies lower and the tile below is not sky."""
        w, h = self.camera.width, self.camera.height
        flagged = self.analysed & (evidence >= self.cloud_threshold)
        if not flagged.any():
            return ()
        cw, ch = w / self.cols, h / self.rows
        out: list[PixelCloud] = []
        for tiles in clouds_in_tiles(flagged, self.analysed):
            rr = np.array([t[0] for t in tiles])
            cc = np.array([t[1] for t in tiles])
            if boxes is None or not (boxes[0][rr, cc] >= COVER_FOR_CUMULIFORM).any():
                out.append(tile_geometry(tiles, self.analysed, evidence, cw, ch, self.rows))
                continue
            parts = self._parts(tiles, rr, cc, boxes, pitch_deg, roll_deg)
            bottom = (rr.max() + 1) * ch
            below_sky = all(r + 1 < self.rows and self.analysed[r + 1, c] for r, c in tiles if r == rr.max())
            for u, width, v_base, own in parts:
                u = float(u) + PIXEL_SIGMA_U * self.rng.standard_normal()
                v_base = float(v_base) + PIXEL_SIGMA_BASE * self.rng.standard_normal()
                base: float | None = v_base
                if v_base > bottom:
                    # As cloud_geometry looks for it: on into the sky tile below (to its lower edge), never past
                    # one that is not sky.
                    base = min(v_base, bottom + ch) if below_sky else None
                # Its two edges each as uncertain as its middle (an assumption: the width is not measured apart).
                width = max(2.0, width + math.sqrt(2.0) * PIXEL_SIGMA_U * self.rng.standard_normal())
                ro = np.array([t[0] for t in own])
                co = np.array([t[1] for t in own])
                out.append(PixelCloud(u, math.hypot(0.5, PIXEL_SIGMA_U), base, math.hypot(0.5, PIXEL_SIGMA_BASE),
                                      width, float(evidence[ro, co].sum()), True, own))
        return tuple(out)

    def _parts(self, tiles: list[tuple[int, int]], rr: np.ndarray, cc: np.ndarray, boxes, pitch_deg: float,
               roll_deg: float) -> list[tuple[float, float, float, tuple[tuple[int, int], ...]]]:
        """(middle u, width, base v, own tiles) of each cloud the pixels of one tile group would make, in px.

        Members: true clouds with a share of the group's tiles, in front of the camera, whose visible box holds
        at least ``MIN_CLOUD_PIXELS``.  Boxes join as ``cloud_geometry.join_near_boxes`` joins the pixels'."""
        share, rel, el_lo, el_hi, half = boxes
        cw, ch = self.camera.width / self.cols, self.camera.height / self.rows
        gx0, gx1 = cc.min() * cw, (cc.max() + 1) * cw
        gy0, gy1 = rr.min() * ch, (rr.max() + 1) * ch
        ks = np.nonzero(share[rr, cc].sum(axis=0) > 0)[0]
        if not len(ks):
            return []
        # The four corners of each member's angular box, and its base's middle, through the camera.
        b = np.stack([rel[ks] - half[ks], rel[ks] + half[ks], rel[ks] - half[ks], rel[ks] + half[ks], rel[ks]], 1)
        e = np.stack([el_lo[ks], el_lo[ks], el_hi[ks], el_hi[ks], el_lo[ks]], 1)
        u, v, front = self.camera.project(b, e, pitch_deg, roll_deg)
        members = []
        for i, k in enumerate(ks):
            if not front[i].all():
                continue
            x0, x1 = max(gx0, float(u[i, :4].min())), min(gx1, float(u[i, :4].max()))
            y0, y1 = max(gy0, float(v[i, :4].min())), min(gy1, float(v[i, :4].max()))
            if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) < MIN_CLOUD_PIXELS:
                continue
            members.append([x0, x1, y0, y1, float(v[i, 4]), (x1 - x0) * (y1 - y0)])
        if not members:
            return []
        roots = join_near_boxes([(m[0], m[1], m[2], m[3]) for m in members], SEPARATING_GAP_PX)
        groups: dict[int, list[list[float]]] = {}
        for root, m in zip(roots, members):
            groups.setdefault(root, []).append(m)
        out = []
        for ms in groups.values():
            area = np.array([m[5] for m in ms])
            mid = np.array([0.5 * (m[0] + m[1]) for m in ms])
            lo, hi = min(m[0] for m in ms), max(m[1] for m in ms)
            # The base: the lowest member base under which ROW_SHARE of the cloud's width is still cloud.
            base = max(ms, key=lambda m: m[1] - m[0])[4]          # none qualifies: the widest member's
            for m in sorted(ms, key=lambda m: -m[4]):
                row = min(m[4], m[3]) - 0.5
                covered = sum(x[1] - x[0] for x in ms if x[2] <= row <= x[3])
                if covered >= ROW_SHARE * (hi - lo):
                    base = m[4]
                    break
            own = tuple(t for t in tiles if any(m[0] < (t[1] + 1) * cw and m[1] > t[1] * cw and
                                                m[2] < (t[0] + 1) * ch and m[3] > t[0] * ch for m in ms))
            out.append((float(np.average(mid, weights=area)), hi - lo, base, own or tuple(tiles)))
        return out

    def observe(self, sky: SkyMap, atmosphere: Atmosphere, t: float, pose: Pose) -> None:
        evidence, _ = self.frame(atmosphere, t, pose.north_m, pose.east_m, pose.alt_m, pose.heading_deg,
                                 pose.pitch_deg, pose.roll_deg)
        clouds = self.last_clouds if self.geometry == "pixels" else None
        sky.add_with_pose(Observation(t, evidence, self.analysed, clouds, (self.camera.width, self.camera.height)),
                          pose)
