"""Thermals and clouds around the start S (metres east, north of S)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from soarguide.simulation.scenario import Scenario


@dataclass
class Thermal:
    x: float
    y: float
    radius_m: float
    climb_mps: float
    top_m: float
    used: bool = False


@dataclass
class Cloud:
    x: float
    y: float
    strength: float
    thermal: int | None = None   # index into World.thermals, None for a cloud without lift


@dataclass
class World:
    finish: tuple[float, float]
    cloud_base_agl_m: float
    thermals: list[Thermal] = field(default_factory=list)
    clouds: list[Cloud] = field(default_factory=list)
    veils: list[Cloud] = field(default_factory=list)   # rendered only: no evidence in the idealised perception

    def cloud_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(east, north, strength) of all clouds as arrays, cached (clouds do not move)."""
        cached = getattr(self, "_cloud_arrays", None)
        if cached is None or len(cached[0]) != len(self.clouds):
            cached = (np.array([c.x for c in self.clouds], dtype=np.float64),
                      np.array([c.y for c in self.clouds], dtype=np.float64),
                      np.array([c.strength for c in self.clouds], dtype=np.float64))
            self._cloud_arrays = cached
        return cached

    def distance_to_finish(self, x: float, y: float) -> float:
        return math.hypot(self.finish[0] - x, self.finish[1] - y)


def world_from_scenario(sc: Scenario, rng: np.random.Generator | None = None) -> World:
    """The scenario's world; with ``rng`` the climb rates are drawn from their spreads."""
    w = World((sc.finish_east_m, sc.finish_north_m), sc.cloud_base_agl_m)
    for spec in sc.thermals:
        tt = sc.thermal_type(spec.type)
        climb = tt.climb_mps if rng is None else max(0.0, rng.normal(tt.climb_mps, tt.climb_sd_mps))
        w.thermals.append(Thermal(spec.east_m, spec.north_m, spec.radius_m, climb, tt.top_m))
        if spec.cloud:
            w.clouds.append(Cloud(spec.east_m, spec.north_m, spec.cloud_strength, len(w.thermals) - 1))
    for c in sc.clouds:
        w.clouds.append(Cloud(c.east_m, c.north_m, c.strength, None))
    for v in sc.veils:
        w.veils.append(Cloud(v.east_m, v.north_m, v.strength, None))
    return w


def random_world(sc: Scenario, rng: np.random.Generator) -> World:
    """A random sky around S and F: thermals of both types, most marked by a
    cumulus, some unmarked, and some clouds with no thermal under them."""
    sky = sc.sky
    fx, fy = sc.finish_east_m, sc.finish_north_m
    x0, x1 = min(0.0, fx) - sky.margin_m, max(0.0, fx) + sky.margin_m
    y0, y1 = min(0.0, fy) - sky.margin_m, max(0.0, fy) + sky.margin_m
    area_km2 = (x1 - x0) * (y1 - y0) / 1e6
    w = World((fx, fy), sc.cloud_base_agl_m)
    for _ in range(rng.poisson(sky.thermal_density_per_km2 * area_km2)):
        kind = 2 if rng.random() < sky.type2_share else 1
        tt = sc.thermal_type(kind)
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        w.thermals.append(Thermal(x, y, sky.thermal_radius_m, max(0.0, rng.normal(tt.climb_mps, tt.climb_sd_mps)),
                                  tt.top_m))
        if rng.random() < sky.marked_share:
            strength = max(0.0, rng.normal(sky.cloud_strength_mean, sky.cloud_strength_sd))
            w.clouds.append(Cloud(x, y, strength, len(w.thermals) - 1))
    for _ in range(rng.poisson(sky.lone_cloud_density_per_km2 * area_km2)):
        strength = max(0.0, rng.normal(sky.cloud_strength_mean, sky.cloud_strength_sd))
        w.clouds.append(Cloud(rng.uniform(x0, x1), rng.uniform(y0, y1), strength, None))
    return w
