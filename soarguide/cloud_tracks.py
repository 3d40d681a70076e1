"""Cloud tracks: each cumulus as a ground position with its covariance, from every sighting and the pose.

The sky map's bins say "evidence in that direction"; a track says "a cloud
there, this sure".  Each frame's clouds come from the detector's tiles and the frame's pixels
(``soarguide.detector.cloud_geometry``: a cloud's middle column and its
base's row, or its tiles' geometry where the pixels do not tell), and are
put on the sky with the pose at capture (``sightings_from_clouds``), each
with

- its **bearing**, with its error;
- the **elevation of its base**, with its error, or *none* when the base
  was not seen (the tile below is not analysed sky: ground, the excluded
  row, the frame's edge): the base may lie lower, and only the bearing is
  used.

Each track is an extended Kalman filter (filterpy) over
``x = [north_m, east_m, base_agl_m]``: the cloud's centre on the ground and
its base height above home.  A sighting from the aircraft's pose measures

- bearing ``atan2(east - e0, north - n0)``, and
- the elevation of the base's lowest visible point, its far edge:
  ``atan2(base - alt0, d + size / 2)`` with ``d`` the distance to the centre
  and ``size`` the track's apparent diameter (its angular width times its
  distance, smoothed).

Ranging from the base's elevation and the configured base height, and
bearing-only triangulation over the aircraft's own motion, are then one
filter: the prior on the base (``cloud_base_agl_m``, error
``base_sigma_share`` of the height above the aircraft) makes the first
sighting a position, and every later sighting from elsewhere sharpens both
position and base (the learned base; ``base_estimate`` pools the tracks').

Motion (``lean``): a ``plume`` cloud stands over its fixed source while it
lives (ArduPilot SITL's model); a ``drift`` cloud moves with the wind.  Either
way its position random-walks by ``position_walk_mps`` (growth to one side,
the wind estimate's error).  Association: each sighting joins the track whose
predicted measurement is nearest in Mahalanobis distance within ``gate``,
greedily, nearest first.  A track dies after ``max_misses`` frames that had it
in view without seeing it, or ``max_age_s`` unseen; two tracks whose
positions agree (Mahalanobis < gate) merge into the better seen.

Growth: each track keeps its apparent size and evidence over time; the slope
of log size per minute over the last ``GROWTH_WINDOW_S`` says whether the
cloud grows (active) or shrinks (decaying); pilots compare each cloud from
one circle to the next (soaring-reference.md section 8).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from soarguide.camera import CameraModel
from soarguide.detector.cloud_geometry import PixelCloud
from soarguide.settings import TrackSettings

GROWTH_WINDOW_S = 240.0       # the size trend is taken over this much history (two or three circles)
MIN_SIZE_M, MAX_SIZE_M = 100.0, 3000.0
SIZE_SMOOTHING = 0.3          # weight of a new size reading
MIN_ELEVATION_DEG = 1.0       # below this a base's elevation says nothing useful about its distance
MAX_ELEVATION_DEG = 80.0      # ... nor near the zenith, where the far edge is not the lowest visible point
MERGE_MAX_M = 400.0           # tracks farther apart than this are two clouds whatever their errors say
# A cloud's visible middle is not its centre: a cloud cut by the frame's edge or by the ground, or two clouds
# touching in the image and measured as one, put the measured middle anywhere within about the cloud's width
# of its centre, and that error repeats frame after frame, so no number of sightings averages it away.  Taken
# as uniform over the width, it is an error of width / sqrt(12) in every direction, independent of the
# filter's (``centre_variance``): the filter keeps estimating as before, and what is decided from a track's
# position (the chance of finding it, the search's size, the dashboard's ellipse) adds it.  Measured on design
# days before, 2026-12-21: at the divert, the cross-range error to the nearest true cloud was 254 m robust
# against a stated 12 m (docs/skymap.md, "Cloud tracks").
CENTRE_SHARE_OF_SIZE = 1.0 / math.sqrt(12.0)


@dataclass(frozen=True)
class CloudSighting:
    """One cloud in one frame, in sky angles, and where the aircraft was."""

    t: float
    bearing_deg: float                 # absolute, clockwise from north
    bearing_sigma_deg: float
    elevation_deg: float | None        # the base's lowest visible point; None: not seen (the tile below is not sky)
    elevation_sigma_deg: float
    width_deg: float                   # apparent width
    evidence: float                    # the cloud's tiles' evidence, summed
    viewpoint: tuple[float, float, float]   # aircraft north, east, altitude (m) at capture
    fine: bool = True                  # placed finer than its tiles (pixels); a coarse one starts no track


@dataclass(frozen=True)
class View:
    """What a frame could have seen: absolute bearings (lo to hi, clockwise) and elevations, in degrees."""

    bearing_lo_deg: float
    bearing_hi_deg: float
    elevation_lo_deg: float
    elevation_hi_deg: float


def sightings_from_clouds(clouds: Iterable[PixelCloud], camera: CameraModel, grid_width: float, grid_height: float,
                          usable: np.ndarray, pose_heading_deg: float, pitch_deg: float, roll_deg: float, t: float,
                          viewpoint: tuple[float, float, float], min_bearing_sigma_deg: float = 0.5,
                          tiles_only: bool = False) -> tuple[list[CloudSighting], View | None]:
    """A frame's clouds (pixels, ``soarguide.detector.cloud_geometry``) as sky sightings with the pose at
    capture, and what the frame could have seen (its usable tiles' angles; None when none was usable).

    Pixel errors become angle errors at the camera's scale (degrees per pixel across and down).  A cloud the
    pixels could not place (its tiles' geometry: too few cloud-coloured pixels, often a false detection in
    clear sky) is a coarse sighting: it may update a track but starts none, unless the frame had no pixel
    geometry at all (``tiles_only``)."""
    if not usable.any():
        return [], None
    rows, cols = usable.shape
    cw, ch = camera.width / cols, camera.height / rows
    rr, cc = np.nonzero(usable)
    # The usable tiles' edges (the middles of their left, right, bottom and top sides), one ray batch.
    u_edges = np.concatenate([cc * cw, (cc + 1.0) * cw, (cc + 0.5) * cw, (cc + 0.5) * cw])
    v_edges = np.concatenate([(rr + 0.5) * ch, (rr + 0.5) * ch, (rr + 1.0) * ch, rr * ch])
    b_edges, e_edges = camera.ray_angles(u_edges, v_edges, pitch_deg, roll_deg)
    n = len(rr)
    _, e_mid = camera.ray_angles((cc + 0.5) * cw, (rr + 0.5) * ch, pitch_deg, roll_deg)
    left, right = b_edges[:n], b_edges[n:2 * n]
    low, high = np.minimum(e_edges[2 * n:3 * n], e_mid), np.maximum(e_edges[3 * n:], e_mid)
    view = View(float((np.minimum(left, right).min() + pose_heading_deg) % 360.0),
                float((np.maximum(left, right).max() + pose_heading_deg) % 360.0), float(low.min()), float(high.max()))
    clouds = list(clouds)
    if not clouds:
        return [], view
    sx, sy = camera.width / grid_width, camera.height / grid_height        # camera px per grid px
    deg_x = camera.settings.hfov_deg / camera.width
    deg_y = camera.vfov_deg / camera.height
    gh = grid_height / rows
    u = np.array([c.u_px * sx for c in clouds])
    v_mid = np.array([0.5 * (min(r for r, _ in c.tiles) * gh + (c.base_v_px if c.base_v_px is not None else
                                                               (max(r for r, _ in c.tiles) + 1.0) * gh)) * sy
                      for c in clouds])
    v_base = np.array([(c.base_v_px if c.base_v_px is not None else 0.0) * sy for c in clouds])
    angles_b, angles_e = camera.ray_angles(np.concatenate([u, u]), np.concatenate([v_mid, v_base]), pitch_deg,
                                           roll_deg)
    out = []
    for k, c in enumerate(clouds):
        elev = None
        if c.base_v_px is not None:
            e = float(angles_e[len(clouds) + k])
            elev = e if MIN_ELEVATION_DEG <= e <= MAX_ELEVATION_DEG else None
        out.append(CloudSighting(t, (float(angles_b[k]) + pose_heading_deg) % 360.0,
                                 max(min_bearing_sigma_deg, c.u_sigma_px * sx * deg_x), elev,
                                 max(0.1, c.base_sigma_px * sy * deg_y), c.width_px * sx * deg_x, c.evidence,
                                 viewpoint, c.from_pixels or tiles_only))
    return out, view


# ---------------------------------------------------------------- the filter's measurement model
def _measure_all(x: np.ndarray, viewpoint: tuple[float, float, float], size_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[bearing rad, elevation rad] of the base's far edge of N clouds at x (N, 3) seen from the viewpoint, and
    its Jacobian: (N, 2) and (N, 2, 3).  d(elev)/d(d) = -h / q, d(d)/d(n) = dn / d."""
    n0, e0, a0 = viewpoint
    dn, de = x[:, 0] - n0, x[:, 1] - e0
    d2 = np.maximum(dn * dn + de * de, 1.0)
    d = np.sqrt(d2)
    h = x[:, 2] - a0
    far = d + size_m / 2.0
    q = far * far + h * h
    z = np.stack([np.arctan2(de, dn), np.arctan2(h, far)], axis=1)
    j = np.zeros((len(x), 2, 3))
    j[:, 0, 0], j[:, 0, 1] = -de / d2, dn / d2
    j[:, 1, 0], j[:, 1, 1], j[:, 1, 2] = -h / q * dn / d, -h / q * de / d, far / q
    return z, j


def _measure_one(x: np.ndarray, viewpoint: tuple[float, float, float], size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``_measure_all`` of one cloud: (2,) and (2, 3)."""
    z, j = _measure_all(np.asarray(x, dtype=np.float64).reshape(1, 3), viewpoint, np.array([size_m]))
    return z[0], j[0]


def _ellipse(p: np.ndarray, sigmas: float = 1.0) -> tuple[float, float, float]:
    """(semi-major m, semi-minor m, major axis bearing deg clockwise from north) of a 2 x 2 position covariance."""
    vals, vecs = np.linalg.eigh(p)
    vals = np.maximum(vals, 0.0)
    return (sigmas * math.sqrt(vals[1]), sigmas * math.sqrt(vals[0]),
            math.degrees(math.atan2(vecs[1, 1], vecs[0, 1])) % 180.0)


def _residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Measured minus predicted, the bearing (always row 0) wrapped to [-pi, pi)."""
    y = np.asarray(a, dtype=np.float64) - b
    y[0] = (y[0] + math.pi) % (2.0 * math.pi) - math.pi
    return y


@dataclass
class CloudTrack:
    id: int
    kf: ExtendedKalmanFilter
    t: float                       # time of kf.x
    born_t: float
    last_seen_t: float
    size_m: float
    evidence: float
    hits: int = 1
    misses: int = 0
    ranged: bool = False           # a base elevation has been used (else: bearings only so far)
    # (t, apparent width rad, viewpoint north, east): sizes are taken with the current position, so that a
    # range estimate still converging does not read as growth.
    history: deque = field(default_factory=lambda: deque(maxlen=64))
    _growth: tuple = (-1, -1.0, None)     # (history length, last seen, slope): the growth fit's cache

    @property
    def north_m(self) -> float:
        return float(self.kf.x[0])

    @property
    def east_m(self) -> float:
        return float(self.kf.x[1])

    @property
    def base_agl_m(self) -> float:
        return float(self.kf.x[2])

    def position_cov(self) -> np.ndarray:
        return np.array(self.kf.P[:2, :2])

    def centre_variance(self) -> float:
        """Variance (m^2, each axis) of the cloud's centre about its visible middle: ``CENTRE_SHARE_OF_SIZE`` x
        its apparent size, squared.  Added to the filter's position covariance wherever a decision rests on
        where the cloud is."""
        return (CENTRE_SHARE_OF_SIZE * self.size_m) ** 2

    def ellipse(self, sigmas: float = 1.0) -> tuple[float, float, float]:
        """(semi-major m, semi-minor m, major axis bearing deg clockwise from north) of the position's error."""
        return _ellipse(self.position_cov(), sigmas)

    def growth_per_min(self) -> float | None:
        """Slope of log apparent size per minute over the last GROWTH_WINDOW_S (None: too little history);
        computed once per sighting."""
        if self._growth[0] != len(self.history) or self._growth[1] != self.last_seen_t:
            self._growth = (len(self.history), self.last_seen_t, self._fit_growth())
        return self._growth[2]

    def _fit_growth(self) -> float | None:
        n, e = float(self.kf.x[0]), float(self.kf.x[1])
        pts = [(t, max(math.hypot(n - vn, e - ve) * w, 1.0)) for t, w, vn, ve in self.history
               if t >= self.last_seen_t - GROWTH_WINDOW_S]
        if len(pts) < 4 or pts[-1][0] - pts[0][0] < 30.0:
            return None
        t = np.array([p[0] for p in pts])
        y = np.log(np.array([p[1] for p in pts]))
        tc = t - t.mean()
        slope = float((tc * (y - y.mean())).sum() / max((tc * tc).sum(), 1e-9))
        return slope * 60.0


class CloudTracker:
    """All the clouds seen, as tracks; ``update`` once per frame with that frame's sightings."""

    def __init__(self, settings: TrackSettings, cloud_base_agl_m: float) -> None:
        self.settings = settings
        self.cloud_base_agl_m = cloud_base_agl_m
        self.tracks: list[CloudTrack] = []
        self.wind_ne_mps: tuple[float, float] | None = None
        self._next_id = 1
        self.born = self.died = self.merged = 0

    # ------------------------------------------------------------ motion
    def _velocity(self) -> tuple[float, float]:
        if self.settings.lean == "drift" and self.wind_ne_mps is not None:
            return self.wind_ne_mps
        return (0.0, 0.0)

    def _moved(self, x: np.ndarray, p: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Estimates x (N, 3) and covariances p (N, 3, 3) carried forward by dt (N,) s, in place: the drift, the
        position's random walk and the base's slow drift through the day (1 m^2/s: 8 m in a minute).  Linear
        motion, so exact however long the step."""
        vn, ve = self._velocity()
        x[:, 0] += vn * dt
        x[:, 1] += ve * dt
        q = self.settings.position_walk_mps ** 2 * dt
        p[:, 0, 0] += q
        p[:, 1, 1] += q
        p[:, 2, 2] += 1.0 * dt
        return x, p

    def _predict(self, tr: CloudTrack, t: float) -> None:
        """Move the track's estimate to time t."""
        dt = t - tr.t
        if dt <= 0:
            return
        tr.kf.x = np.ascontiguousarray(tr.kf.x, dtype=np.float64).reshape(3)
        tr.kf.P = np.ascontiguousarray(tr.kf.P, dtype=np.float64)
        self._moved(tr.kf.x.reshape(1, 3), tr.kf.P.reshape(1, 3, 3), np.array([dt]))   # views: in place
        tr.t = t

    def predicted(self, tr: CloudTrack, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, P) of a track at time t, without changing it: what ``_predict`` would make of it."""
        x, p = self._moved(tr.kf.x.reshape(1, 3).copy(), tr.kf.P.reshape(1, 3, 3).copy(),
                           np.array([max(0.0, t - tr.t)]))
        return x[0], p[0]

    def _stack(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(x (N, 3), P (N, 3, 3)) of every track predicted to time t, stacked."""
        x = np.array([tr.kf.x for tr in self.tracks], dtype=np.float64).reshape(-1, 3)
        p = np.array([tr.kf.P for tr in self.tracks], dtype=np.float64).reshape(-1, 3, 3)
        return self._moved(x, p, np.maximum(t - np.array([tr.t for tr in self.tracks]), 0.0))

    # ------------------------------------------------------------ updates
    def base_estimate(self) -> tuple[float, float]:
        """(base m, sigma m): the configured base, or the tracks' pooled estimate where ranged tracks know it
        better than the configured prior (inverse-variance mean)."""
        known = [(tr.base_agl_m, float(tr.kf.P[2, 2])) for tr in self.tracks if tr.ranged and tr.hits >= 4]
        prior_var = (self.settings.base_sigma_share * self.cloud_base_agl_m) ** 2
        known = [(b, v) for b, v in known if v < prior_var / 4.0]
        if not known:
            return self.cloud_base_agl_m, math.sqrt(prior_var)
        w = np.array([1.0 / v for _, v in known])
        b = float(np.average([b for b, _ in known], weights=w))
        # Not the pooled variance: clouds' bases differ, so the spread across tracks is kept as the error.
        spread = float(np.sqrt(np.average((np.array([b_ for b_, _ in known]) - b) ** 2, weights=w)))
        return b, max(spread, 0.25 * math.sqrt(prior_var))

    def _birth(self, s: CloudSighting) -> None:
        if s.elevation_deg is None or not s.fine:
            return     # a bearing alone places nothing; a coarse sighting is too often clear sky
        base, sigma_base = self.base_estimate()
        n0, e0, a0 = s.viewpoint
        h = base - a0
        if h <= 50.0:
            return
        b, el = math.radians(s.bearing_deg), math.radians(s.elevation_deg)
        far = h / math.tan(el)                       # to the far edge
        size = float(np.clip(far * math.radians(s.width_deg), MIN_SIZE_M, MAX_SIZE_M))
        d = max(far - size / 2.0, 50.0)
        x = np.array([n0 + d * math.cos(b), e0 + d * math.sin(b), base])
        # Covariance through the measurement's Jacobian: (bearing, elevation, base) -> (north, east, base).
        dd_del = -h / math.sin(el) ** 2
        dd_dh = 1.0 / math.tan(el)
        j = np.array([[-d * math.sin(b), math.cos(b) * dd_del, math.cos(b) * dd_dh],
                      [d * math.cos(b), math.sin(b) * dd_del, math.sin(b) * dd_dh],
                      [0.0, 0.0, 1.0]])
        cov = np.diag([math.radians(s.bearing_sigma_deg) ** 2, math.radians(s.elevation_sigma_deg) ** 2,
                       sigma_base ** 2])
        kf = ExtendedKalmanFilter(dim_x=3, dim_z=2)
        kf.x = x
        kf.P = j @ cov @ j.T + np.diag([1.0, 1.0, 0.0])
        tr = CloudTrack(self._next_id, kf, s.t, s.t, s.t, size, s.evidence, ranged=True)
        tr.history.append((s.t, math.radians(s.width_deg), n0, e0))
        self._next_id += 1
        self.born += 1
        self.tracks.append(tr)

    def _correct(self, tr: CloudTrack, s: CloudSighting, z: np.ndarray, r: np.ndarray, rows: np.ndarray) -> None:
        self._predict(tr, s.t)
        vp, size = s.viewpoint, tr.size_m
        kf = tr.kf
        kf.dim_z = len(rows)
        # filterpy evaluates both at the prior: one evaluation serves them.
        z_pred, jac = _measure_one(kf.x, vp, size)
        kf.update(z, lambda x: jac[rows], lambda x: z_pred[rows], R=r,
                  residual=_residual)
        kf.P = 0.5 * (kf.P + kf.P.T)
        tr.last_seen_t = s.t
        tr.hits += 1
        tr.misses = 0
        tr.ranged = tr.ranged or len(rows) == 2
        d = math.hypot(kf.x[0] - vp[0], kf.x[1] - vp[1])
        seen_size = float(np.clip(d * math.radians(s.width_deg), MIN_SIZE_M, MAX_SIZE_M))
        tr.size_m = (1.0 - SIZE_SMOOTHING) * tr.size_m + SIZE_SMOOTHING * seen_size
        tr.evidence = 0.7 * tr.evidence + 0.3 * s.evidence
        tr.history.append((s.t, math.radians(s.width_deg), vp[0], vp[1]))

    def update(self, sightings: Iterable[CloudSighting], t: float, view: View | None,
               viewpoint: tuple[float, float, float] | None = None) -> None:
        """One frame: associate its sightings with the tracks, correct, start new tracks, count misses
        (tracks the frame had in view but did not see), merge and prune."""
        sightings = list(sightings)
        st = self.settings
        pairs = []
        n_before = len(self.tracks)
        if self.tracks and sightings:
            x, p = self._stack(t)
            sizes = np.array([tr.size_m for tr in self.tracks])
            last = np.array([tr.last_seen_t for tr in self.tracks])
            for i, s in enumerate(sightings):
                zp, hj = _measure_all(x, s.viewpoint, sizes)
                rows = [0, 1] if s.elevation_deg is not None else [0]
                z = np.array([math.radians(s.bearing_deg), math.radians(s.elevation_deg or 0.0)])[rows]
                r = np.diag([math.radians(s.bearing_sigma_deg) ** 2,
                             math.radians(s.elevation_sigma_deg) ** 2])[np.ix_(rows, rows)]
                hr = hj[:, rows, :]
                y = z[None, :] - zp[:, rows]
                y[:, 0] = (y[:, 0] + math.pi) % (2.0 * math.pi) - math.pi
                cov = np.einsum("nij,njk,nlk->nil", hr, p, hr) + r[None]
                d2 = np.einsum("ni,ni->n", y, np.linalg.solve(cov, y[..., None])[..., 0])
                for k in np.nonzero(d2 < st.gate)[0]:
                    # Correlated errors: a sighting soon after the last counts as a share of an independent one.
                    since = max(s.t - last[k], 1e-3)
                    pairs.append((float(d2[k]), i, int(k), z, r * max(1.0, st.error_correlation_s / since),
                                  np.array(rows)))
        pairs.sort(key=lambda q: q[0])
        used_s, used_t = set(), set()
        for _, i, k, z, r, rows in pairs:
            if i in used_s or k in used_t:
                continue
            used_s.add(i)
            used_t.add(k)
            self._correct(self.tracks[k], sightings[i], z, r, rows)
        for i, s in enumerate(sightings):
            if i not in used_s:
                self._birth(s)
        if not self.tracks:
            return
        x, p = self._stack(t)
        if view is not None and viewpoint is not None:
            zp, _ = _measure_all(x, viewpoint, np.array([tr.size_m for tr in self.tracks]))
            bearing, elev = np.degrees(zp[:, 0]) % 360.0, np.degrees(zp[:, 1])
            span = (view.bearing_hi_deg - view.bearing_lo_deg) % 360.0
            in_view = (((bearing - view.bearing_lo_deg) % 360.0 <= span) &
                       (elev >= view.elevation_lo_deg) & (elev <= view.elevation_hi_deg))
            for k in np.nonzero(in_view)[0]:
                if k not in used_t and k < n_before:
                    self.tracks[k].misses += 1
                    self.tracks[k].evidence *= 0.8
        self._merge(t, x, p)
        self._prune(t)

    def _merge(self, t: float, x: np.ndarray, p: np.ndarray) -> None:
        """Two tracks of one cloud (a cloud first seen censored, then ranged; one seen from two sides) become
        the better seen one: positions within MERGE_MAX_M that agree within the gate (Mahalanobis)."""
        if len(self.tracks) < 2:
            return
        order = np.argsort([-tr.hits for tr in self.tracks], kind="stable")
        self.tracks = [self.tracks[k] for k in order]
        x, p = x[order], p[order]
        diff = x[:, None, :2] - x[None, :, :2]
        close = np.argwhere(np.triu(np.hypot(diff[..., 0], diff[..., 1]) < MERGE_MAX_M, 1))
        gone: set[int] = set()
        for i, j in close:          # i < j: i has at least as many hits
            if i in gone or j in gone:
                continue
            dv = diff[i, j]
            if float(dv @ np.linalg.solve(p[i, :2, :2] + p[j, :2, :2], dv)) < self.settings.gate:
                keep, drop = self.tracks[i], self.tracks[j]
                keep.hits += drop.hits
                keep.last_seen_t = max(keep.last_seen_t, drop.last_seen_t)
                gone.add(int(j))
                self.merged += 1
        if gone:
            self.tracks = [tr for k, tr in enumerate(self.tracks) if k not in gone]

    def _prune(self, t: float) -> None:
        st = self.settings
        alive = [tr for tr in self.tracks if tr.misses < st.max_misses and t - tr.last_seen_t <= st.max_age_s]
        if len(alive) > st.max_tracks:
            alive.sort(key=lambda tr: -(tr.evidence * tr.hits))
            alive = alive[: st.max_tracks]
        self.died += len(self.tracks) - len(alive)
        self.tracks = alive

    def is_confirmed(self, tr: CloudTrack) -> bool:
        """Seen often enough, and ranged at least once (a base elevation used), to be a candidate."""
        return tr.hits >= self.settings.min_hits and tr.ranged

    def confirmed_at(self, t: float) -> tuple[list[CloudTrack], np.ndarray, np.ndarray]:
        """The confirmed tracks and their (x (N, 3), P (N, 3, 3)) predicted to time t."""
        keep = [k for k, tr in enumerate(self.tracks) if self.is_confirmed(tr)]
        if not keep:
            return [], np.zeros((0, 3)), np.zeros((0, 3, 3))
        x, p = self._stack(t)
        return [self.tracks[k] for k in keep], x[keep], p[keep]

    def snapshot(self, t: float) -> list[dict[str, Any]]:
        """The tracks for the dashboard and the recorder: position, 1-sigma ellipse (the filter's error and the
        centre's about the visible middle), base, growth, evidence."""
        out = []
        for tr in self.tracks:
            x, p = self.predicted(tr, t)
            major, minor, axis = _ellipse(p[:2, :2] + tr.centre_variance() * np.eye(2))
            g = tr.growth_per_min()
            out.append({"id": tr.id, "north_m": round(float(x[0]), 1), "east_m": round(float(x[1]), 1),
                        "base_agl_m": round(float(x[2]), 1), "sigma_major_m": round(major, 1),
                        "sigma_minor_m": round(minor, 1), "major_axis_deg": round(axis, 1),
                        "size_m": round(tr.size_m), "evidence": round(tr.evidence, 2), "hits": tr.hits,
                        "confirmed": self.is_confirmed(tr),
                        "age_s": round(t - tr.born_t, 1), "unseen_s": round(t - tr.last_seen_t, 1),
                        "growth_per_min": None if g is None else round(g, 3)})
        return out
