"""How a tracked cloud is searched, and what that search costs and covers.

One place for the search's geometry, so that the ranking (how likely a
divert is to find the core, and whether the height left pays for the search)
and guidance (which circles it flies) plan the same circles:

- circles ``step_m`` apart around the aim, the first at half a step, out to
  ``sigmas`` x the error ellipse's major axis, at most ``max_radius_m``;
- each circle flown for ``RING_PATH_FACTOR`` x its circumference (the
  guidance times each circle so: the turn onto it and the wind's uneven
  ground speed make a flown circle a little longer than a drawn one);
- a circle at radius r sweeps the band r +- step/2 (the step is twice the
  distance at which ArduSoar's trigger feels a core), so the search covers a
  disc of its last circle's radius plus half a step;
- only the circles the height left at the aim pays for are planned: a search
  that would glide the aircraft to the floor on its third circle is a search
  of two; nor those the diversion's time limit would cut off.

Lengths in metres of flown path; a ``budget_m`` is the still-air path the
height left allows (height x glide ratio).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RING_PATH_FACTOR = 1.1   # flown path per circle over its circumference (guidance's ring timing uses the same)


@dataclass(frozen=True)
class SearchPlan:
    step_m: float = 80.0          # radius step between circles
    sigmas: float = 2.0           # out to this many sigma of the ellipse's major axis
    max_radius_m: float = 450.0   # the widest circle
    max_time_s: float = math.inf  # the whole diversion's time limit (guidance.divert_timeout_s): circles that
                                  # would end after it are not planned, since guidance would not fly them


def ring_path_m(radius_m: float) -> float:
    """Flown path of one search circle, m."""
    return RING_PATH_FACTOR * 2.0 * math.pi * radius_m


def plan_rings(sigma_major_m: float, plan: SearchPlan, budget_m: float = math.inf) -> list[float]:
    """Radii of the circles to fly, m, innermost first: out to ``plan.sigmas`` x ``sigma_major_m`` (at most
    ``plan.max_radius_m``), and only as many as ``budget_m`` of path pays for (possibly none)."""
    reach = min(plan.sigmas * sigma_major_m, plan.max_radius_m)
    rings: list[float] = []
    r, spent = plan.step_m / 2.0, 0.0
    while True:
        spent += ring_path_m(r)
        if spent > budget_m:
            break
        rings.append(r)
        if r + plan.step_m / 2.0 >= reach or r + plan.step_m > plan.max_radius_m:
            break
        r += plan.step_m
    return rings


def covered_radius_m(rings: list[float], plan: SearchPlan) -> float:
    """Radius of the disc the circles sweep, m (0: no circle)."""
    return rings[-1] + plan.step_m / 2.0 if rings else 0.0


def find_probability(rings: list[float], plan: SearchPlan, sigma_major_m: float, sigma_minor_m: float) -> float:
    """Chance the core lies inside the swept disc: a round Gaussian of the ellipse's geometric-mean sigma."""
    cover = covered_radius_m(rings, plan)
    var = max(sigma_major_m * sigma_minor_m, 1.0)
    return 1.0 - math.exp(-cover ** 2 / (2.0 * var))


__all__ = ["RING_PATH_FACTOR", "SearchPlan", "covered_radius_m", "find_probability", "plan_rings", "ring_path_m"]
