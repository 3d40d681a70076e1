"""Thermals and clouds around the start S (metres east, north of S)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from soarguide.sim.scenario import Scenario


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
