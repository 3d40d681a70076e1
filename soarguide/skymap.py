"""The 360 degree sky map assembled while the aircraft turns.

The map is a grid of azimuth bins (5 deg by default, 0 = north) by elevation
bands.  Each cell holds:

- ``evidence``: cumuliform evidence in primitives (the detector's smoothed
  lines + circles of the quadrants that saw it, spread over the bins each
  quadrant spans in proportion to the overlap, so summing the bins of one
  quadrant's span gives back its count);
- ``elevation``: the elevation the evidence was seen at (for distance), and
  ``elevation_low``, the lowest elevation the seeing quadrant covered: a
  quadrant row spans about 9 deg, so the cloud may be as far as that implies
  (ranking judges reachability by it);
- ``last_seen``: when a frame last covered it;
- ``origin``: where the aircraft was (north, east, altitude) when it last
  saw the bin, so that ranking can re-project an old sighting from where
  the aircraft is now (the aircraft moves about 800 m a minute).

Update rule: a frame *replaces* what the bins it fully covers held (the
detector's counts are already Kalman-smoothed, and what the camera sees now
is the best estimate now) and blends into bins it covers partly, in
proportion to the covered share.  Bins out of view keep their evidence, which
halves every ``half_life_s`` (clouds live minutes).  Coverage is the share of
azimuth bins seen within the last ``coverage_window_s``.  Both are flight
seconds: frames come stamped in the app's (wall) clock, and ``time_scale``
converts.

Frames are placed with the pose at their capture time (``PoseHistory``);
frames without a trusted pose are dropped and counted.

The same frames feed the map's cloud tracks (``soarguide.cloud_tracks``),
when it has a tracker: the clouds the frame's tiles make, placed on the
ground with their covariance.  The bins stay for coverage, the overview and
the paper's metrics; ranking uses them with ``ranking.source = "tracks"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from soarguide.camera import CameraModel
from soarguide.cloud_tracks import CloudTracker, sightings_from_clouds
from soarguide.detector.cloud_geometry import PixelCloud, measure_tile_clouds
from soarguide.pose import Pose, PoseHistory
from soarguide.settings import SkyMapSettings


@dataclass(frozen=True)
class Observation:
    """One frame's detector output placed on the sky: (rows, cols) arrays."""

    t: float
    score: np.ndarray       # smoothed lines + circles per quadrant
    analysed: np.ndarray    # bool, False for excluded rows
    # The detector's clouds with their pixel geometry (``cloud_geometry.measure_clouds``), in the grid's
    # frame of grid_size px; None: taken from the tiles alone.
    clouds: tuple[PixelCloud, ...] | None = None
    grid_size: tuple[int, int] | None = None     # (width, height) px the clouds' pixels refer to


class SkyMap:
    def __init__(self, settings: SkyMapSettings, camera: CameraModel, tracks: CloudTracker | None = None,
                 time_scale: float = 1.0) -> None:
        self.settings = settings
        self.tracks = tracks
        # Whether frames update the tracks.  Always, in the service (the dashboard shows them); the Monte Carlo
        # turns it off for a strategy that ranks from the bins, which never reads them.
        self.feed_tracks = True
        # Frames come stamped in the app's clock (wall seconds); the half-life, the coverage window and the
        # tracks' motion and ages are flight seconds (a 20x simulation forgets as a real flight would).
        self.time_scale = time_scale
        self.camera = camera
        self.bin_deg = settings.azimuth_bin_deg
        self.n_az = int(round(360.0 / self.bin_deg))
        self.band_edges = np.asarray(settings.elevation_bands_deg, dtype=np.float64)
        self.n_el = len(self.band_edges) - 1
        self.evidence = np.zeros((self.n_el, self.n_az))
        self.elevation = np.zeros((self.n_el, self.n_az))
        self.elevation_low = np.zeros((self.n_el, self.n_az))
        self.elevation_high = np.zeros((self.n_el, self.n_az))
        self.last_seen = np.full((self.n_el, self.n_az), -np.inf)
        self.az_last_seen = np.full(self.n_az, -np.inf)
        self.origin = np.zeros((3, self.n_el, self.n_az))   # north_m, east_m, alt_m of the viewpoint
        self.time = -np.inf           # time the evidence refers to (decay reference)
        self.frames_used = 0
        self.frames_dropped_no_pose = 0
        self.tiles_below_horizon = 0   # analysed tiles kept out because the pose put them below the horizon
        self._angle_cache: dict[tuple[int, int, float, float], Any] = {}

    # ------------------------------------------------------------------ time
    def advance(self, t: float) -> None:
        """Decay all evidence to time t (no-op for t in the past)."""
        if not np.isfinite(self.time):
            self.time = t
            return
        dt = t - self.time
        if dt > 0:
            self.evidence *= 0.5 ** (dt * self.time_scale / self.settings.half_life_s)   # flight seconds
            self.time = t

    def coverage(self, t: float | None = None) -> float:
        """Share of the 360 deg seen within the coverage window before t."""
        now = self.time if t is None else t
        return float(np.mean(self.az_last_seen >= now - self.settings.coverage_window_s / self.time_scale))

    # --------------------------------------------------------------- updates
    def _below_horizon(self, rows: int, cols: int, pitch: float, roll: float) -> np.ndarray:
        key = ("horizon", rows, cols, round(pitch * 2) / 2, round(roll * 2) / 2)
        share = self._angle_cache.get(key)
        if share is None:
            share = self.camera.below_horizon_share(rows, cols, key[3], key[4], self.settings.horizon_margin_deg)
            self._angle_cache[key] = share
        return share

    def _angles(self, rows: int, cols: int, pitch: float, roll: float):
        # Quantise attitude to 0.5 deg for the cache: far below the bin size.
        key = (rows, cols, round(pitch * 2) / 2, round(roll * 2) / 2)
        a = self._angle_cache.get(key)
        if a is None:
            if len(self._angle_cache) > 4096:
                self._angle_cache.clear()
            a = self.camera.quadrant_angles(rows, cols, key[2], key[3])
            self._angle_cache[key] = a
        return a

    def add(self, obs: Observation, history: PoseHistory) -> bool:
        """Place one frame using the pose at its capture time; False if dropped."""
        pose = history.at(obs.t)
        if pose is None:
            self.frames_dropped_no_pose += 1
            return False
        self.add_with_pose(obs, pose)
        return True

    def add_with_pose(self, obs: Observation, pose: Pose) -> None:
        """Place one frame seen from ``pose``.

        Each analysed quadrant covers an azimuth span (its left to right edge)
        and an elevation span (its bottom to top edge).  It updates every
        (band, bin) cell in proportion to the share of the cell it covers:
        azimuth overlap / bin width times elevation overlap / band height, so
        a band the frame saw only partly keeps the rest of what it held (a
        cloud just above the frame's top is not wiped by a frame that never
        saw it).  The quadrant's evidence is split between bands by the share
        of its elevation span in each, and each band records the elevations
        of the part it received (its middle and its lower edge).
        """
        rows, cols = obs.score.shape
        ang = self._angles(rows, cols, pose.pitch_deg, pose.roll_deg)
        self.advance(obs.t)
        # Ground is not sky: tiles mostly below the true horizon at this attitude stay out, whatever the
        # detector made of them (a tilted ground edge reads as a cloud edge).
        ground = self._below_horizon(rows, cols, pose.pitch_deg, pose.roll_deg) > self.settings.max_below_horizon
        self.tiles_below_horizon += int((obs.analysed & ground).sum())
        sel = (obs.analysed & ~ground).ravel()
        left = ang.left.ravel()[sel] + pose.heading_deg
        right = ang.right.ravel()[sel] + pose.heading_deg
        q_low = ang.elevation_low.ravel()[sel]
        q_high = ang.elevation_high.ravel()[sel]
        score = np.maximum(obs.score.ravel()[sel], 0.0)
        lo = np.minimum(left, right)
        hi = np.maximum(left, right)
        width = np.maximum(hi - lo, 1e-9)
        q_height = np.maximum(q_high - q_low, 1e-9)
        # Overlap of each quadrant's azimuth span with every bin, over an
        # unwrapped axis (two turns) so spans crossing north are exact.
        edges = np.arange(-self.n_az, 2 * self.n_az + 1) * self.bin_deg
        base = np.floor(lo.min() / 360.0) * 360.0 if len(lo) else 0.0
        overlap = np.clip(np.minimum((hi - base)[:, None], edges[None, 1:]) -
                          np.maximum((lo - base)[:, None], edges[None, :-1]), 0, None)
        az_cover, obs_ev, seen_lo, seen_hi, ev_lo, ev_hi = _frame_cells(
            overlap, self.band_edges, q_low, q_high, q_height, score, width, self.n_az, self.bin_deg)
        seen = az_cover > 0
        # What a cell forgets: the share of its evidence's own elevation span that this frame saw, times the
        # azimuth share of the cell it covered.  Full cover replaces, partial cover blends; obs_ev is already
        # the evidence of the covered part, so it is added, not weighted again.
        e_lo, e_hi = self.elevation_low, self.elevation_high
        span = e_hi - e_lo
        overlap_el = np.clip(np.minimum(seen_hi, e_hi) - np.maximum(seen_lo, e_lo), 0.0, None)
        with np.errstate(invalid="ignore", divide="ignore"):
            el_share = np.where(span > 1e-6, overlap_el / span, (seen_lo <= e_lo) & (e_lo <= seen_hi))
        w = np.where(seen, np.clip(az_cover, 0.0, 1.0) * np.clip(el_share, 0.0, 1.0), 0.0)
        kept = self.evidence * (1.0 - w)
        self.evidence = kept + obs_ev
        # The cell's elevations (and viewpoint) describe whichever evidence now dominates it.
        take = seen & ((obs_ev >= kept) | (kept <= 1e-9))
        self.elevation = np.where(take, 0.5 * (ev_lo + ev_hi), self.elevation)
        self.elevation_low = np.where(take, ev_lo, self.elevation_low)
        self.elevation_high = np.where(take, ev_hi, self.elevation_high)
        self.last_seen[seen] = obs.t
        self.az_last_seen[seen.any(axis=0)] = obs.t
        self.origin[:, take] = np.array([pose.north_m, pose.east_m, pose.alt_m])[:, None]
        self.frames_used += 1
        if self.tracks is not None and self.feed_tracks:
            usable = obs.analysed & ~ground
            viewpoint = (pose.north_m, pose.east_m, pose.alt_m)
            t_flight = self.track_time(obs.t)
            if obs.clouds is not None and obs.grid_size is not None:
                clouds, (gw, gh) = obs.clouds, obs.grid_size
                # A cloud whose tiles the pose put below the horizon is ground, whatever its pixels say.
                clouds = tuple(c for c in clouds if all(usable[r, k] for r, k in c.tiles))
            else:
                gw, gh = self.camera.width, self.camera.height
                clouds = tuple(measure_tile_clouds(np.asarray(obs.score, dtype=np.float64), usable, gw, gh,
                                                   self.tracks.settings.tile_evidence))
            sightings, view = sightings_from_clouds(clouds, self.camera, gw, gh, usable, pose.heading_deg,
                                                    pose.pitch_deg, pose.roll_deg, t_flight, viewpoint,
                                                    self.tracks.settings.min_bearing_sigma_deg,
                                                    tiles_only=obs.clouds is None)
            self.tracks.update(sightings, t_flight, view, viewpoint)

    def add_sightings(self, t: float, view_left_deg: float, view_right_deg: float, bearings: np.ndarray,
                      elevations: np.ndarray, scores: np.ndarray, viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0),
                      spread_deg: float | None = None) -> None:
        """Idealised perception (the paper's simulation): point sightings at exact angles.

        Every bin of the absolute azimuth span [view_left, view_right] (all
        bands) is marked seen and cleared, then each sighting's score is
        spread over ``spread_deg`` (one bin by default) around its bearing in
        the band holding its elevation, with its exact elevation.
        ``viewpoint`` is the aircraft's (north_m, east_m, alt_m).
        """
        self.advance(t)
        centres = self.bin_centres()
        span = (view_right_deg - view_left_deg) % 360.0 if view_right_deg - view_left_deg < 360.0 else 360.0
        in_view = ((centres - view_left_deg) % 360.0) <= span
        self.evidence[:, in_view] = 0.0
        self.last_seen[:, in_view] = t
        self.az_last_seen[in_view] = t
        self.origin[:, :, in_view] = np.asarray(viewpoint, dtype=np.float64)[:, None, None]
        spread = self.bin_deg if spread_deg is None else spread_deg
        for bearing, elev, score in zip(np.atleast_1d(bearings), np.atleast_1d(elevations), np.atleast_1d(scores)):
            band = int(np.searchsorted(self.band_edges, elev, side="right") - 1)
            if not 0 <= band < self.n_el or score <= 0:
                continue
            lo = bearing - spread / 2.0
            edges = (np.arange(self.n_az + 1) * self.bin_deg)[None, :] + np.array([[-360.0], [0.0], [360.0]])
            ov = np.clip(np.minimum(lo + spread, edges[:, 1:]) - np.maximum(lo, edges[:, :-1]), 0, None).sum(0)
            w = ov / spread
            self.evidence[band] += score * w
            self.elevation[band] = np.where(w > 0, elev, self.elevation[band])
            self.elevation_low[band] = np.where(w > 0, elev, self.elevation_low[band])
            self.elevation_high[band] = np.where(w > 0, elev, self.elevation_high[band])
        self.frames_used += 1

    def track_time(self, t: float | None = None) -> float:
        """A time of the map's clock (default: its latest frame's) on the tracks' clock, flight seconds."""
        return (self.time if t is None else t) * self.time_scale

    # -------------------------------------------------------------- snapshot
    def bin_centres(self) -> np.ndarray:
        return (np.arange(self.n_az) + 0.5) * self.bin_deg

    def snapshot(self, t: float | None = None) -> dict[str, Any]:
        """A JSON-serialisable picture of the map for the dashboard and the recorder."""
        now = self.time if t is None else t
        # Only cells ever seen have an age (-1 otherwise); subtracting from the others would warn on inf - inf.
        age = np.full(self.last_seen.shape, -1.0)
        seen = np.isfinite(self.last_seen)
        if np.isfinite(now):
            age[seen] = now - self.last_seen[seen]
        return {
            "t": None if not np.isfinite(self.time) else round(float(self.time), 3),
            "azimuth_bin_deg": self.bin_deg,
            "elevation_bands_deg": [float(e) for e in self.band_edges],
            "evidence": np.round(self.evidence, 3).tolist(),
            "elevation_deg": np.round(self.elevation, 2).tolist(),
            "age_s": np.round(age, 1).tolist(),
            "coverage": round(self.coverage(now), 3),
            "frames_used": self.frames_used,
            "frames_dropped_no_pose": self.frames_dropped_no_pose,
            "tracks": [] if self.tracks is None or not np.isfinite(now) else self.tracks.snapshot(self.track_time(now)),
        }


def _frame_cells(overlap: np.ndarray, band_edges: np.ndarray, q_low: np.ndarray, q_high: np.ndarray,
                 q_height: np.ndarray, score: np.ndarray, width: np.ndarray, n_az: int,
                 bin_deg: float) -> tuple[np.ndarray, ...]:
    """What one frame's quadrants put in each (band, bin) cell, all bands at once.

    ``overlap`` (T, 3 n_az): each of the T quadrants' azimuth overlap (deg) with every bin of an unwrapped
    axis of three turns; ``q_low``, ``q_high``, ``q_height`` (T,): its elevation span (deg); ``score``,
    ``width`` (T,): its evidence and azimuth width (deg).  Returns six (n_el, n_az) arrays: the azimuth share
    of each cell covered, the evidence it receives, the union of the covered parts' elevations (low, high;
    0 where uncovered) and the evidence-weighted mean of those parts (the covered span where no evidence).

    A quadrant's evidence is split between bands by the share of its elevation span in each.  A quadrant
    that misses a band contributes exact zeros to its sums, so every sum adds the same numbers in the same
    order as one band at a time would.
    """
    b0, b1 = band_edges[:-1, None], band_edges[1:, None]
    part_lo, part_hi = np.maximum(q_low[None, :], b0), np.minimum(q_high[None, :], b1)      # (B, T)
    inside = part_hi > part_lo
    ov = np.where(inside[:, :, None], overlap[None, :, :], 0.0)                              # (B, T, 3 n_az)
    ev_share = np.where(inside, (part_hi - part_lo) / q_height, 0.0)    # the quadrant's evidence in the band
    n_el = len(band_edges) - 1

    def per_bin(x: np.ndarray) -> np.ndarray:
        # (B, 3 n_az) onto (B, n_az): the three turns of the unwrapped axis added, first to last.
        return x.reshape(n_el, 3, n_az).sum(axis=1)

    cov = per_bin(ov.sum(axis=1)) / bin_deg
    obs_ev = per_bin((ov * (score * ev_share / width)[:, :, None]).sum(axis=1))
    # Seen: the union of the parts of the quadrants over each bin.  The evidence's own span: the
    # evidence-weighted mean of those parts (the seen span where there is no evidence).
    hit = ov > 0
    lo_u = np.where(hit, part_lo[:, :, None], np.inf).min(axis=1).reshape(n_el, 3, n_az).min(axis=1)
    hi_u = np.where(hit, part_hi[:, :, None], -np.inf).max(axis=1).reshape(n_el, 3, n_az).max(axis=1)
    seen_lo, seen_hi = np.where(cov > 0, lo_u, 0.0), np.where(cov > 0, hi_u, 0.0)
    wq = ov * (score * ev_share)[:, :, None]
    wsum = per_bin(wq.sum(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        ev_lo = np.where(wsum > 0, per_bin((wq * part_lo[:, :, None]).sum(axis=1)) / wsum, seen_lo)
        ev_hi = np.where(wsum > 0, per_bin((wq * part_hi[:, :, None]).sum(axis=1)) / wsum, seen_hi)
    return cov, obs_ev, seen_lo, seen_hi, ev_lo, ev_hi
