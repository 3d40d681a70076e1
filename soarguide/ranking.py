"""Rank headings toward the most promising reachable clouds.

Candidates come from the sky map: per elevation band, the evidence summed
over a window of one quadrant's width (so a candidate's evidence reads as a
primitive count), taken at local maxima in azimuth.  For each candidate:

- **distance** from its elevation and the cloud base height above the
  aircraft: ``d = (cloud_base - alt) / tan(elevation)``, computed from where
  the aircraft was when it saw the cloud and re-projected to where it is now.  Below
  ``min_elevation_deg`` (or at/above the cloud base) the distance cannot be
  told and ``fallback_distance_m`` is used, flagged ``distance_known=False``;
- **the cloud's base**: peaks of several bands at one bearing are one cloud
  seen over several rows; its distance comes from the lowest band holding
  a good share of its evidence (its base), not from its body higher up;
- **reachability** as a chance, not a hard rule: the base lies anywhere in
  its band's elevation span, so its distance is uncertain by what a
  quadrant row allows; the share of that span within the still-air glide
  range ``(alt - alt_min) * glide_ratio * safety_margin`` (paper: 13.6 m/s
  at 0.367 m/s sink, about 37:1) is the chance of arriving above the floor.
  Below ``min_reach_probability`` a target is never chosen: the paper's
  situation (b) chases a cloud it cannot reach and lands short;
- **score** = evidence x (1 + w_e * elevation/45 deg, capped) x
  (1 - w_d * distance/range) x (1 + w_dest * cos(angle off the destination),
  when a destination is set and the candidate lies toward it) x the chance
  of reaching it (an expected value: a likely-reachable cloud beats a
  slightly stronger doubtful one).  Higher in
  the image means nearer and gets priority (paper section 6.1).

With cloud tracks (``ranking.source = "tracks"``, when the sky
map has a tracker) each confirmed track is a candidate at its estimated
position (``rank_tracks``): distance and bearing from where the aircraft is
now, elevation of its estimated base, and, instead of a band's span, the
track's position covariance: the chance of reaching it is the normal CDF of
(reach - distance) over the distance's sigma along the line of sight; the
chance of finding its core is the share of its error ellipse its search
covers (a round Gaussian of the ellipse's geometric-mean sigma), the search
being the circles the height left on arrival pays for
(``soarguide.search_plan``); the chance it still lifts comes from its growth (a
logistic of its size trend, ``GROWTH_SCALE_PER_MIN``; 0.5 while unknown).  The
score multiplies all three into the grid's score terms.

Reach knows the wind when the autopilot sends an estimate: the still-air
range is scaled by the ground speed along each candidate's bearing over the
airspeed (``cruise_speed_mps``), the wind triangle a glide computer solves.

``Ranker`` adds hysteresis: the chosen target changes only when a new one
beats it by ``hysteresis_margin`` or the old one fades or becomes unreachable.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np

from soarguide.angles import angle_diff
from soarguide.cloud_tracks import CloudTracker
from soarguide.search_plan import SearchPlan, plan_rings
from soarguide.search_plan import find_probability as search_find_probability
from soarguide.settings import RankingSettings
from soarguide.skymap import SkyMap

TARGET_MATCH_DEG = 12.0   # a candidate this close to the current target is the same cloud
BLOB_SHARE = 0.3         # bins with this share of a peak's densest bin belong to its cloud (for its bearing)
BASE_SHARE = 0.3          # a band with this share of a cloud's strongest band's evidence can hold its base
GROWTH_SCALE_PER_MIN = 0.1   # a track growing 10 %/min in apparent size is about 73 % likely to be active


@dataclass
class Candidate:
    bearing_deg: float
    elevation_deg: float
    distance_m: float
    distance_known: bool
    reachable: bool
    evidence: float
    score: float
    reason: str
    chosen: bool = False
    distance_far_m: float = 0.0     # the farthest the seeing quadrant allows (its lowest elevation)
    reach_probability: float = 1.0  # chance the base lies within the glide range (its elevation span)
    track_id: int | None = None     # the cloud track this candidate is (None: a sky-map peak)
    north_m: float | None = None    # the track's estimated position now
    east_m: float | None = None
    sigma_major_m: float = 0.0      # its position's 1-sigma error ellipse
    sigma_minor_m: float = 0.0
    base_agl_m: float | None = None
    find_probability: float = 1.0   # chance the search finds its core (the share of its ellipse searched)
    lift_probability: float = 1.0   # chance it still lifts (from its growth)
    placed: bool = True             # its position is known well enough to be a target (max_target_sigma_m)
    search_rings_m: tuple[float, ...] = ()   # a track's search circles the height left on arrival pays for

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("bearing_deg", "elevation_deg", "distance_m", "evidence", "score", "distance_far_m",
                  "north_m", "east_m", "sigma_major_m", "sigma_minor_m", "base_agl_m", "find_probability",
                  "lift_probability"):
            if d[k] is not None:
                d[k] = round(d[k], 2)
        return d


@dataclass(frozen=True)
class AircraftState:
    alt_m: float                     # above the ground
    heading_deg: float = 0.0
    destination_bearing_deg: float | None = None
    north_m: float = 0.0             # local position (same frame as the sky map's viewpoints)
    east_m: float = 0.0
    wind_ne_mps: tuple[float, float] | None = None   # the autopilot's wind estimate (blowing toward); None: still air


def estimate_distance(elevation_deg: float, alt_m: float, s: RankingSettings) -> tuple[float, bool]:
    """(horizontal distance to the cloud in m, known?) from its elevation angle."""
    height = s.cloud_base_agl_m - alt_m
    if elevation_deg < s.min_elevation_deg or height <= 0:
        return s.fallback_distance_m, False
    return height / math.tan(math.radians(elevation_deg)), True


def glide_range_m(alt_m: float, s: RankingSettings) -> float:
    """The still-air glide range above the floor, with the safety margin, m."""
    return max(0.0, alt_m - s.alt_min_m) * s.glide_ratio * s.safety_margin


def ground_speed_along(bearing_deg: float, airspeed_mps: float, wind_ne_mps: tuple[float, float] | None) -> float:
    """Ground speed flying along ``bearing_deg`` at ``airspeed_mps`` in the wind, m/s (0: no way made).

    The heading is crabbed into the crosswind so the track holds the bearing: the crosswind takes its share of
    the airspeed and the along-track wind adds (a glide computer's wind triangle)."""
    if wind_ne_mps is None:
        return airspeed_mps
    b = math.radians(bearing_deg)
    un, ue = math.cos(b), math.sin(b)
    along = wind_ne_mps[0] * un + wind_ne_mps[1] * ue
    cross = wind_ne_mps[1] * un - wind_ne_mps[0] * ue
    if abs(cross) >= airspeed_mps:
        return 0.0
    return max(0.0, math.sqrt(airspeed_mps ** 2 - cross ** 2) + along)


def glide_range_along_m(aircraft: AircraftState, s: RankingSettings, bearing_deg: float) -> float:
    """The glide range over the ground along ``bearing_deg``, m: the still-air range scaled by ground speed over
    airspeed (the height lost per second is the polar's, the ground covered per second the wind's), so a
    cloud upwind is nearer the edge of reach than the same cloud downwind.  Still air without an estimate."""
    still = glide_range_m(aircraft.alt_m, s)
    return still * ground_speed_along(bearing_deg, s.cruise_speed_mps, aircraft.wind_ne_mps) / s.cruise_speed_mps


@dataclass(frozen=True)
class Sighting:
    """One cloud in the sky map: an azimuth peak, placed by the lowest band that holds its base."""

    bearing_deg: float
    evidence: float                  # the strongest band's windowed evidence (primitive-equivalents)
    elevation_deg: float             # the base band's evidence elevation (middle of what it covered)
    elevation_low_deg: float         # ... its lowest: the farthest the base can be
    elevation_high_deg: float        # ... its highest: the nearest
    viewpoint: tuple[float, float, float]


def _blob_bearing(row: np.ndarray, peak: int, half: int) -> float:
    """Bearing of the evidence blob around ``peak`` in one band: the evidence-weighted circular mean over
    the contiguous bins holding at least BLOB_SHARE of the peak window's densest bin (up to two quadrant
    widths each way).  A cloud filling two quadrants is a plateau; its middle, not the plateau's first
    window, is its bearing."""
    n = len(row)
    core = row[(peak + np.arange(-half, half + 1)) % n]
    floor = BLOB_SHARE * float(core.max())
    lo = hi = 0
    while lo < 4 * half + 1 and row[(peak - lo - 1) % n] >= floor and row[(peak - lo - 1) % n] > 0:
        lo += 1
    while hi < 4 * half + 1 and row[(peak + hi + 1) % n] >= floor and row[(peak + hi + 1) % n] > 0:
        hi += 1
    k = (peak + np.arange(-lo, hi + 1)) % n
    wk = row[k]
    a = np.radians((k + 0.5) * 360.0 / n)
    return float(np.degrees(np.arctan2((wk * np.sin(a)).sum(), (wk * np.cos(a)).sum())) % 360.0)


def find_candidates(sky: SkyMap, quadrant_width_deg: float, base_share: float = BASE_SHARE,
                    min_evidence: float = 0.0) -> list[Sighting]:
    """Clouds at local azimuth maxima of windowed evidence.

    The window is one quadrant wide, so evidence reads as a primitive count.
    Peaks are found per band on a triangular-weighted window; peaks are
    grouped by their window's evidence-weighted bearing, and a kept cloud's
    bearing is that of its whole evidence blob (``_blob_bearing``, sub-bin
    accurate, the middle of a plateau).  Peaks of different bands
    within half a quadrant of each other are one cloud seen over several
    rows: its distance comes from its *base*, the lowest band holding at
    least ``base_share`` of the strongest band's evidence, not from the
    cloud's body higher in the frame.  Clouds whose strongest band is under
    ``min_evidence`` are left out.
    """
    half = max(0, int(round(quadrant_width_deg / sky.bin_deg / 2)))
    ev = sky.evidence
    offsets = np.arange(-half, half + 1)
    n = sky.n_az
    idx = (np.arange(n)[:, None] + offsets[None, :]) % n          # (n_az, window)
    gathered = ev[:, idx]                                          # (n_el, n_az, window)
    window = gathered.sum(axis=2)
    tri = (gathered * (half + 1 - np.abs(offsets))[None, None, :]).sum(axis=2)
    peak = (window > 1e-9) & (tri > np.roll(tri, 1, axis=1)) & (tri >= np.roll(tri, -1, axis=1))
    bands, bins = np.nonzero(peak)
    if len(bands) == 0:
        return []
    w = gathered[bands, bins]                                      # (P, window)
    wsum = np.maximum(w.sum(1), 1e-12)
    ang = np.radians(sky.bin_centres()[idx[bins]])
    # The window's mean bearing groups peaks into clouds; the blob's (dearer) places each cloud kept.
    bearing = np.degrees(np.arctan2((w * np.sin(ang)).sum(1), (w * np.cos(ang)).sum(1))) % 360.0

    def mean_of(cells: np.ndarray) -> np.ndarray:
        return (w * cells[bands[:, None], idx[bins]]).sum(1) / wsum

    elev, low, high = mean_of(sky.elevation), mean_of(sky.elevation_low), mean_of(sky.elevation_high)
    strength = window[bands, bins]
    out: list[Sighting] = []
    used = np.zeros(len(bands), bool)
    for k in np.argsort(-strength):            # strongest first; its neighbours in azimuth join it
        if used[k]:
            continue
        group = np.nonzero(~used & (np.abs((bearing - bearing[k] + 180.0) % 360.0 - 180.0)
                                    <= quadrant_width_deg / 2.0))[0]
        if strength[k] < min_evidence:
            break                               # strongest first: every cloud left is weaker still
        used[group] = True
        solid = group[strength[group] >= base_share * strength[k]]
        base = solid[np.argmin(bands[solid])]
        vp = tuple(float(v) for v in sky.origin[:, bands[base], bins[base]])
        out.append(Sighting(_blob_bearing(ev[bands[base]], int(bins[base]), half), float(strength[k]),
                            float(elev[base]), float(low[base]), float(high[base]), vp))  # type: ignore[arg-type]
    return out


def reach_probability(sighting: Sighting, aircraft: AircraftState, s: RankingSettings, reach_m: float) -> float:
    """Chance the cloud's base lies within ``reach_m``: the base is anywhere in its band's elevation span
    (uniform in elevation), so the distance is uncertain by what one quadrant row allows.  The distance
    from here is taken piecewise linear in elevation between the span's ends and middle."""
    lo, hi = sighting.elevation_low_deg, max(sighting.elevation_high_deg, sighting.elevation_low_deg)
    elev = [lo, 0.5 * (lo + hi), hi] if hi - lo > 1e-6 else [lo]
    dist = []
    for e in elev:
        _, d, known = reproject(sighting.bearing_deg, e, sighting.viewpoint, aircraft, s)
        dist.append(d if known else math.inf)
    if len(elev) == 1:
        return 1.0 if dist[0] <= reach_m else 0.0
    inside = 0.0
    for (e0, d0), (e1, d1) in zip(zip(elev, dist), zip(elev[1:], dist[1:])):
        if d0 <= reach_m and d1 <= reach_m:
            inside += e1 - e0
        elif (d0 <= reach_m) != (d1 <= reach_m) and math.isfinite(d0) and math.isfinite(d1):
            f = (reach_m - d0) / (d1 - d0)          # where along this piece the distance crosses the reach
            inside += (e1 - e0) * (f if d0 <= reach_m else 1.0 - f)
    return inside / (hi - lo)


def reproject(bearing_deg: float, elevation_deg: float, viewpoint: tuple[float, float, float],
              aircraft: AircraftState, s: RankingSettings) -> tuple[float, float, bool]:
    """(bearing, distance, known) of a sighting made from ``viewpoint``, seen from the aircraft now.

    The cloud's ground position is the viewpoint plus the distance its
    elevation implies; from the aircraft's present position that gives a new
    bearing and distance.  When the distance could not be told, the bearing
    is kept and the fallback distance used.
    """
    vn, ve, valt = viewpoint
    d0, known = estimate_distance(elevation_deg, valt, s)
    if not known:
        return bearing_deg, d0, False
    b = math.radians(bearing_deg)
    cn, ce = vn + d0 * math.cos(b), ve + d0 * math.sin(b)
    dn, de = cn - aircraft.north_m, ce - aircraft.east_m
    return math.degrees(math.atan2(de, dn)) % 360.0, math.hypot(dn, de), True


def _score_terms(evidence: float, elev: float, dist: float, bearing: float, reach: float, aircraft: AircraftState,
                 s: RankingSettings) -> float:
    """The grid's and the tracks' shared terms: evidence x elevation x distance x destination."""
    elev_term = 1.0 + s.elevation_weight * min(max(elev, 0.0) / 45.0, 1.0)
    dist_term = max(0.0, 1.0 - s.distance_weight * min(dist / reach, 1.0)) if reach > 0 else 0.0
    dest_term = 1.0
    if aircraft.destination_bearing_deg is not None:
        off = math.cos(math.radians(angle_diff(bearing, aircraft.destination_bearing_deg)))
        dest_term += s.destination_weight * max(0.0, off)
    return evidence * elev_term * dist_term * dest_term


def _axes(pnn: np.ndarray, pne: np.ndarray, pee: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(semi-major, semi-minor) 1-sigma axes of 2x2 covariances, from their eigenvalues in closed form."""
    mid, rad = 0.5 * (pnn + pee), np.sqrt(np.maximum(0.25 * (pnn - pee) ** 2 + pne ** 2, 0.0))
    return np.sqrt(np.maximum(mid + rad, 0.0)), np.sqrt(np.maximum(mid - rad, 0.0))


def _normal_cdf(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def rank_tracks(tracker: CloudTracker, aircraft: AircraftState, s: RankingSettings, t: float,
                search: SearchPlan | None = None,
                exclude: Callable[[Candidate], bool] | None = None) -> list[Candidate]:
    """The confirmed cloud tracks as candidates at time t, best first (reachable before unreachable).

    Each one's reach is the glide range over the ground along its bearing (the wind's share, when the
    autopilot sends an estimate); with a ``search`` plan, the circles planned around it are those the height
    left on arrival pays for, and its chance of being found is the share of its ellipse they sweep.  A cloud
    with no height left to search even its first circle is not reachable."""
    out: list[Candidate] = []
    tracks, xs, ps = tracker.confirmed_at(t)
    if not tracks:
        return out
    dn, de = xs[:, 0] - aircraft.north_m, xs[:, 1] - aircraft.east_m
    dists = np.hypot(dn, de)
    un, ue = dn / np.maximum(dists, 1e-6), de / np.maximum(dists, 1e-6)
    # Placed (a target at all) is the filter's own error, what more sightings sharpen; everything decided from
    # where the cloud is (reach, find, the search) adds the centre's error about the visible middle, which they
    # do not (cloud_tracks.CENTRE_SHARE_OF_SIZE).
    filter_majors, _ = _axes(ps[:, 0, 0], ps[:, 0, 1], ps[:, 1, 1])
    centre = np.array([tr.centre_variance() for tr in tracks])
    pnn, pne, pee = ps[:, 0, 0] + centre, ps[:, 0, 1], ps[:, 1, 1] + centre
    sigma_ds = np.sqrt(np.maximum(un * un * pnn + 2 * un * ue * pne + ue * ue * pee, 1.0))
    majors, minors = _axes(pnn, pne, pee)
    for k, tr in enumerate(tracks):
        if tr.evidence < s.min_evidence:
            continue
        x = xs[k]
        dist, sigma_d, major, minor = float(dists[k]), float(sigma_ds[k]), float(majors[k]), float(minors[k])
        bearing = math.degrees(math.atan2(float(de[k]), float(dn[k]))) % 360.0
        reach = glide_range_along_m(aircraft, s, bearing)
        p_reach = _normal_cdf((reach - dist) / sigma_d)
        rings: list[float] = []
        p_find = 1.0
        if search is not None:
            # The path the height left at the cloud pays for: the ground still in reach there, flown back
            # into air path at the ground speed's ratio (circles are flown round, the wind on every side).
            vg = ground_speed_along(bearing, s.cruise_speed_mps, aircraft.wind_ne_mps)
            left_m = max(0.0, reach - dist) * (s.cruise_speed_mps / vg) if vg > 0 else 0.0
            # ... and the time the diversion's limit leaves after the approach, flown at the airspeed.
            time_left_s = search.max_time_s - dist / vg if vg > 0 else 0.0
            left_m = min(left_m, max(0.0, time_left_s) * s.cruise_speed_mps)
            rings = plan_rings(major, search, left_m)
            p_find = search_find_probability(rings, search, major, minor)
        g = tr.growth_per_min()
        p_lift = 0.5 if g is None else 1.0 / (1.0 + math.exp(-g / GROWTH_SCALE_PER_MIN))
        base = float(x[2])
        elev = math.degrees(math.atan2(base - aircraft.alt_m, max(dist, 1.0)))
        filter_major = float(filter_majors[k])
        known = filter_major <= s.max_target_sigma_m
        searchable = search is None or bool(rings)
        reachable = p_reach >= s.min_reach_probability and base > aircraft.alt_m and known and searchable
        score = _score_terms(tr.evidence, elev, dist, bearing, reach, aircraft, s) * p_reach * p_find * p_lift
        where = f"track {tr.id}: {dist:.0f} m away (+-{sigma_d:.0f} m), base {base:.0f} m"
        if not known:
            reason = f"not yet placed well enough: {where}, position +-{filter_major:.0f} m (a target needs " \
                     f"+-{s.max_target_sigma_m:.0f} m)"
        elif p_reach < s.min_reach_probability or base <= aircraft.alt_m:
            reason = f"not reachable: {where}; {p_reach:.0%} chance within the {reach:.0f} m glide range " \
                     f"(needs {s.min_reach_probability:.0%})"
        elif not searchable:
            reason = f"not reachable: {where}; no height left on arrival to search even the first circle"
        else:
            searched = f", {len(rings)} search circle(s) out to {rings[-1]:.0f} m" if rings else ""
            reason = (f"evidence {tr.evidence:.1f}, {where}, {p_reach:.0%} reach, {p_find:.0%} find{searched}, "
                      f"{p_lift:.0%} still lifting")
        cand = Candidate(bearing, elev, dist, True, reachable, tr.evidence, score, reason,
                         distance_far_m=dist + 2.0 * sigma_d, reach_probability=round(p_reach, 3), track_id=tr.id,
                         north_m=float(x[0]), east_m=float(x[1]), sigma_major_m=major, sigma_minor_m=minor,
                         base_agl_m=base, find_probability=round(p_find, 3), lift_probability=round(p_lift, 3),
                         placed=known, search_rings_m=tuple(rings))
        if exclude is not None and exclude(cand):
            continue
        out.append(cand)
    out.sort(key=lambda c: (not c.reachable, -c.score))
    return out[: s.max_candidates]


def rank(sky: SkyMap, aircraft: AircraftState, s: RankingSettings, quadrant_width_deg: float = 15.0,
         exclude: Callable[[Candidate], bool] | None = None, search: SearchPlan | None = None) -> list[Candidate]:
    """All candidates above the evidence floor, best first (reachable before unreachable).

    ``exclude`` drops candidates the caller knows are useless (a thermal just
    used, a cloud already visited without lift, outside a geofence).  From
    the sky map's tracks when ``s.source`` is 'tracks' and the map has a
    tracker; from its bins otherwise.
    """
    if s.source == "tracks" and sky.tracks is not None:
        return rank_tracks(sky.tracks, aircraft, s, sky.track_time(), search, exclude)
    out: list[Candidate] = []
    for sight in find_candidates(sky, quadrant_width_deg, min_evidence=s.min_evidence):
        evidence, elev = sight.evidence, sight.elevation_deg
        if evidence < s.min_evidence:
            continue
        bearing, dist, known = reproject(sight.bearing_deg, elev, sight.viewpoint, aircraft, s)
        reach = glide_range_along_m(aircraft, s, bearing)
        _, far, far_known = reproject(sight.bearing_deg, sight.elevation_low_deg, sight.viewpoint, aircraft, s)
        # The risk of arriving too low: the chance the base lies within the (safety-margined) glide range.
        p_reach = reach_probability(sight, aircraft, s, reach) if known else 0.0
        reachable = known and p_reach >= s.min_reach_probability
        score = _score_terms(evidence, elev, dist, bearing, reach, aircraft, s) * p_reach
        far_m = max(dist, far) if far_known else dist
        # Words for what the numbers are, whichever detector runs: the sky map's evidence is in units of the
        # detection threshold (the paper's line + circle count, or a learned probability scaled so that its
        # threshold is the same 7), so it is said against the evidence floor; the reach is a chance over
        # where in its elevation band the base may be, and the band's lower edge may be too low to range.
        strength = f"evidence {evidence:.1f} ({evidence / s.min_evidence:.1f}x the floor)" if s.min_evidence > 0 \
            else f"evidence {evidence:.1f}"
        extent = f"up to {far_m:.0f} m" if far_known else "its band's lower edge too low to range, so maybe much farther"
        if not known:
            reason = f"elevation {elev:.1f} deg too low to tell the distance (assumed {dist:.0f} m)"
        elif not reachable:
            reason = (f"not reachable: {dist:.0f} m away ({extent}); only {p_reach:.0%} chance the base is within "
                      f"the {reach:.0f} m glide range (needs {s.min_reach_probability:.0%})")
        else:
            reason = (f"{strength}, base at {elev:.1f} deg elevation, {dist:.0f} m away ({extent}; "
                      f"{p_reach:.0%} chance within the {reach:.0f} m glide range)")
        cand = Candidate(bearing, elev, dist, known, reachable, evidence, score, reason, distance_far_m=far_m,
                         reach_probability=round(p_reach, 3))
        if exclude is not None and exclude(cand):
            continue
        out.append(cand)
    out.sort(key=lambda c: (not c.reachable, -c.score))
    return out[: s.max_candidates]


class Ranker:
    """Ranking with hysteresis so the target heading does not flap frame to frame."""

    def __init__(self, settings: RankingSettings, quadrant_width_deg: float = 15.0,
                 search: SearchPlan | None = None) -> None:
        self.settings = settings
        self.quadrant_width_deg = quadrant_width_deg
        self.search = search
        self.target: Candidate | None = None
        self.switches = 0

    def update(self, sky: SkyMap, aircraft: AircraftState,
               exclude: Callable[[Candidate], bool] | None = None) -> tuple[Candidate | None, list[Candidate]]:
        cands = rank(sky, aircraft, self.settings, self.quadrant_width_deg, exclude, self.search)
        reachable = [c for c in cands if c.reachable]
        best = reachable[0] if reachable else None
        current = None
        if self.target is not None:
            near = [c for c in reachable if self._same(c, self.target)]
            current = max(near, key=lambda c: c.score) if near else None
        if current is not None and best is not None and best is not current:
            if best.score <= current.score * (1.0 + self.settings.hysteresis_margin):
                best = current
                best.reason += "; kept (hysteresis)"
        if best is not None and (self.target is None or not self._same(best, self.target)):
            self.switches += 1
        if best is not None:
            best.chosen = True
        self.target = best
        return best, cands

    @staticmethod
    def _same(a: Candidate, b: Candidate) -> bool:
        """One cloud: the same track, or (sky-map peaks) within TARGET_MATCH_DEG of bearing."""
        if a.track_id is not None or b.track_id is not None:
            return a.track_id == b.track_id
        return abs(angle_diff(a.bearing_deg, b.bearing_deg)) <= TARGET_MATCH_DEG
