"""Rank headings toward the most promising reachable clouds.

Candidates come from the sky map: per elevation band, the evidence summed
over a window of one quadrant's width (so a candidate's evidence reads as a
primitive count), taken at local maxima in azimuth.  For each candidate:

- **distance** from its elevation and the cloud base height above the
  aircraft: ``d = (cloud_base - alt) / tan(elevation)``.  Below
  ``min_elevation_deg`` (or at/above the cloud base) the distance cannot be
  told and ``fallback_distance_m`` is used, flagged ``distance_known=False``;
- **reachability**: still-air glide range ``(alt - alt_min) * glide_ratio *
  safety_margin`` (paper: 13.6 m/s at 0.367 m/s sink, about 37:1).  A target
  beyond it is never chosen: the paper's situation (b) chases a cloud it
  cannot reach and lands short;
- **score** = evidence x (1 + w_e * elevation/45 deg, capped) x
  (1 - w_d * distance/range) x (1 + w_dest * cos(angle off the destination),
  when a destination is set and the candidate lies toward it).  Higher in
  the image means nearer and gets priority (paper section 6.1).

``Ranker`` adds hysteresis: the chosen target changes only when a new one
beats it by ``hysteresis_margin`` or the old one fades or becomes unreachable.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from soarguide.angles import angle_diff
from soarguide.settings import RankingSettings
from soarguide.skymap import SkyMap

TARGET_MATCH_DEG = 12.0   # a candidate this close to the current target is the same cloud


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

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("bearing_deg", "elevation_deg", "distance_m", "evidence", "score"):
            d[k] = round(d[k], 2)
        return d


@dataclass(frozen=True)
class AircraftState:
    alt_m: float                     # above the ground
    heading_deg: float = 0.0
    destination_bearing_deg: float | None = None


def estimate_distance(elevation_deg: float, alt_m: float, s: RankingSettings) -> tuple[float, bool]:
    """(horizontal distance to the cloud in m, known?) from its elevation angle."""
    height = s.cloud_base_agl_m - alt_m
    if elevation_deg < s.min_elevation_deg or height <= 0:
        return s.fallback_distance_m, False
    return height / math.tan(math.radians(elevation_deg)), True


def glide_range_m(alt_m: float, s: RankingSettings) -> float:
    return max(0.0, alt_m - s.alt_min_m) * s.glide_ratio * s.safety_margin


def find_candidates(sky: SkyMap, quadrant_width_deg: float) -> list[tuple[float, float, float]]:
    """(bearing, elevation, evidence) at local azimuth maxima of windowed evidence, per band."""
    half = max(0, int(round(quadrant_width_deg / sky.bin_deg / 2)))
    ev = sky.evidence
    # Circular windowed sum over +-half bins, for every band at once.
    window = np.zeros_like(ev)
    for k in range(-half, half + 1):
        window += np.roll(ev, k, axis=1)
    left, right = np.roll(window, 1, axis=1), np.roll(window, -1, axis=1)
    peak = (window > 0) & (window >= left) & (window > right)
    out = []
    bands, bins = np.nonzero(peak)
    centres = sky.bin_centres()
    for b, a in zip(bands, bins):
        out.append((float(centres[a]), float(sky.elevation[b, a]), float(window[b, a])))
    return out


def rank(sky: SkyMap, aircraft: AircraftState, s: RankingSettings, quadrant_width_deg: float = 15.0) -> list[Candidate]:
    """All candidates above the evidence floor, best first (reachable before unreachable)."""
    reach = glide_range_m(aircraft.alt_m, s)
    out: list[Candidate] = []
    for bearing, elev, evidence in find_candidates(sky, quadrant_width_deg):
        if evidence < s.min_evidence:
            continue
        dist, known = estimate_distance(elev, aircraft.alt_m, s)
        reachable = known and dist <= reach
        elev_term = 1.0 + s.elevation_weight * min(max(elev, 0.0) / 45.0, 1.0)
        dist_term = max(0.0, 1.0 - s.distance_weight * min(dist / reach, 1.0)) if reach > 0 else 0.0
        dest_term = 1.0
        if aircraft.destination_bearing_deg is not None:
            off = math.cos(math.radians(angle_diff(bearing, aircraft.destination_bearing_deg)))
            dest_term += s.destination_weight * max(0.0, off)
        score = evidence * elev_term * dist_term * dest_term
        if not known:
            reason = f"elevation {elev:.1f} deg too low to tell the distance (assumed {dist:.0f} m)"
        elif not reachable:
            reason = f"{dist:.0f} m away, beyond the {reach:.0f} m glide range"
        else:
            reason = f"{evidence:.1f} primitives at {elev:.1f} deg, {dist:.0f} m of {reach:.0f} m range"
        out.append(Candidate(bearing, elev, dist, known, reachable, evidence, score, reason))
    out.sort(key=lambda c: (not c.reachable, -c.score))
    return out[: s.max_candidates]


class Ranker:
    """Ranking with hysteresis so the target heading does not flap frame to frame."""

    def __init__(self, settings: RankingSettings, quadrant_width_deg: float = 15.0) -> None:
        self.settings = settings
        self.quadrant_width_deg = quadrant_width_deg
        self.target: Candidate | None = None
        self.switches = 0

    def update(self, sky: SkyMap, aircraft: AircraftState) -> tuple[Candidate | None, list[Candidate]]:
        cands = rank(sky, aircraft, self.settings, self.quadrant_width_deg)
        reachable = [c for c in cands if c.reachable]
        best = reachable[0] if reachable else None
        current = None
        if self.target is not None:
            near = [c for c in reachable if abs(angle_diff(c.bearing_deg, self.target.bearing_deg)) <= TARGET_MATCH_DEG]
            current = max(near, key=lambda c: c.score) if near else None
        if current is not None and best is not None and best is not current:
            if best.score <= current.score * (1.0 + self.settings.hysteresis_margin):
                best = current
                best.reason += "; kept (hysteresis)"
        if best is not None and (self.target is None or
                                 abs(angle_diff(best.bearing_deg, self.target.bearing_deg)) > TARGET_MATCH_DEG):
            self.switches += 1
        if best is not None:
            best.chosen = True
        self.target = best
        return best, cands
