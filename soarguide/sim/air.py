"""The convective air of a soaring day: Allen's updrafts, wind, lean, drift and cloud life cycles.

Pure functions over numpy arrays for the updraft model, and one
``Atmosphere`` holding a day's thermal columns.  Heights are metres above
the ground, positions metres north and east of the start S, times flight
seconds.  Sources (see ``../shared/notes/soaring-reference.md``):

- **Updraft profile**: Allen (2006), AIAA 2006-1510, as in his MATLAB
  ``run_model2_3`` (NASA DFRC, 2005): mean radius (Eq. 12), mean updraft
  (Eq. 11), peak (Eq. 15), the smooth shape (Eq. 16) with the code's 7-row
  shape table, the downdraft ring for 0.5 < z/zi <= 0.9 and the
  environment sink from mass balance.  Only the nearest updraft acts, as in
  Allen's code.  ``wgain`` and ``rgain`` perturb each updraft (NREL/SSRS
  draws U(0.7, 1.3) and U(0.8, 1.2): an implementation's choice, not the
  paper's).
- **Lean**: the column rises from a fixed ground trigger and leans
  downwind with height at the wind speed over its rise speed (ArduPilot
  SITL, ``SIM_Aircraft.cpp`` ``get_local_updraft``: offset = wind x height
  / W).  Its cloud sits at the column's top, zi, so on a windy day the lift
  at the aircraft's height is *upwind* of the cloud (FAA Glider Flying
  Handbook pp. 10-4, 9-8, quoted in the reference sheet).
- **Life cycle** (Stull 1985: active clouds are fed by a thermal, passive
  ones are decaying remnants cut off from it): a column lifts from its
  birth for ``lift_share`` of its life; its cloud forms at
  ``cloud_on_share`` and lives to the end; once the lift stops the cloud is
  passive and drifts with the wind.  Lifetimes are log-normal (shallow Cu
  mean about 9 min, Cu humilis 5-40 min: a secondary source, so the
  scenario's figure is marked unverified).  Lift ramps in and out over
  ``RAMP_S``, so a thermal does not switch on and off in one step.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

# Allen's shape table (run_model2_3): r1/r2 and (ka, kb, kc, kd) of Eq. 16.
R1R2_SHAPE = np.array([0.14, 0.25, 0.36, 0.47, 0.58, 0.69, 0.80])
K_SHAPE = np.array([[1.5352, 2.5826, -0.0113, -0.1950],
                    [1.5265, 3.6054, -0.0176, -0.1265],
                    [1.4866, 4.8356, -0.0320, -0.0818],
                    [1.2042, 7.7904, 0.0848, -0.0445],
                    [0.8816, 13.9720, 0.3404, -0.0216],
                    [0.7067, 23.9940, 0.5689, -0.0099],
                    [0.6189, 42.7965, 0.7157, -0.0033]])
_SHAPE_MIDS = 0.5 * (R1R2_SHAPE[1:] + R1R2_SHAPE[:-1])
_SHAPE_ROWS = [tuple(float(v) for v in row) for row in K_SHAPE]
_SHAPE_MID_LIST = [float(v) for v in _SHAPE_MIDS]
RAMP_S = 60.0          # lift fades in and out over a minute (a modelling choice, stated)
MIN_RADIUS_M = 10.0    # Allen: "limit small updrafts to 20 m diameter"
NEARBY_REFRESH_S = 10.0   # the flight model's cache of nearby columns (a speed-up, no effect on the air)
NEARBY_MOVE_M = 300.0
NEARBY_RADIUS_M = 1500.0  # far beyond any updraft's reach (r2 < 250 m below 3 km)
INDEX_CELL_M = 1000.0     # the spatial index's cell (a speed-up: the exact test runs on the cells' columns only)


def mean_radius_m(z_m: np.ndarray | float, zi_m: float) -> np.ndarray:
    """Allen Eq. 12: mean outer updraft radius r2 (m) at height z, floor 10 m.  Shapes follow z."""
    zzi = np.clip(np.asarray(z_m, dtype=np.float64) / zi_m, 1e-6, None)
    return np.maximum(0.102 * np.cbrt(zzi) * (1.0 - 0.25 * zzi) * zi_m, MIN_RADIUS_M)


def mean_updraft_mps(z_m: np.ndarray | float, zi_m: float, wstar_mps: float) -> np.ndarray:
    """Allen Eq. 11: mean updraft w-bar (m/s) at height z; zero at and above 0.91 zi."""
    zzi = np.clip(np.asarray(z_m, dtype=np.float64) / zi_m, 0.0, None)
    return np.maximum(np.cbrt(zzi) * (1.0 - 1.1 * zzi) * wstar_mps, 0.0)


def updraft_mps(r_m: np.ndarray, z_m: np.ndarray | float, zi_m: float, wstar_mps: float,
                wgain: np.ndarray | float = 1.0, rgain: np.ndarray | float = 1.0,
                env_sink_mps: float = 0.0) -> np.ndarray:
    """Allen's updraft w (m/s, up positive) at distance ``r_m`` from the core, height ``z_m``.

    All array arguments broadcast together.  ``env_sink_mps`` (<= 0) is the
    environment sink between updrafts (``environment_sink_mps``); Allen
    stretches the updraft to blend with it outside the core.
    """
    if all(isinstance(v, (float, int)) for v in (r_m, z_m, wgain, rgain)):
        return _updraft_point(float(r_m), float(z_m), zi_m, wstar_mps, float(wgain), float(rgain), env_sink_mps)
    r = np.asarray(r_m, dtype=np.float64)
    z = np.asarray(z_m, dtype=np.float64)
    zzi = z / zi_m
    r2 = np.maximum(mean_radius_m(z, zi_m) * rgain, MIN_RADIUS_M)
    r1r2 = np.where(r2 < 600.0, 0.0011 * r2 + 0.14, 0.8)
    r1 = r1r2 * r2
    wt = mean_updraft_mps(z, zi_m, wstar_mps) * wgain
    wc = 3.0 * wt * (r2 ** 3 - r2 ** 2 * r1) / (r2 ** 3 - r1 ** 3)
    # The shape row whose r1/r2 is nearest (Allen's code picks by midpoints).
    mids = 0.5 * (R1R2_SHAPE[1:] + R1R2_SHAPE[:-1])
    ka, kb, kc, kd = K_SHAPE[np.searchsorted(mids, r1r2)].T if np.ndim(r1r2) else K_SHAPE[int(np.searchsorted(mids, r1r2))]
    rr2 = r / r2
    ws = np.where(zzi < 1.0, np.maximum(1.0 / (1.0 + (ka * np.abs(rr2 + kc)) ** kb) + kd * rr2, 0.0), 0.0)
    ring = np.where((r > r1) & (rr2 < 2.0), (math.pi / 6.0) * np.sin(math.pi * rr2), 0.0)
    swd = np.where((zzi > 0.5) & (zzi <= 0.9), 2.5 * (zzi - 0.5), 0.0)
    wd = np.minimum(swd * ring, 0.0)
    w2 = ws * wc + wd * wt
    with np.errstate(invalid="ignore", divide="ignore"):
        stretched = np.where(wc > 0, w2 * (1.0 - env_sink_mps / wc) + env_sink_mps, env_sink_mps)
    return np.where(r > r1, stretched, w2)


def _updraft_point(r: float, z: float, zi: float, wstar: float, wgain: float, rgain: float, env: float) -> float:
    """``updraft_mps`` for one point in plain floats (the flight model's every step): the same equations."""
    zzi = max(z / zi, 0.0)
    cz = zzi ** (1.0 / 3.0)
    r2 = max(max(0.102 * max(cz, 1e-2) * (1.0 - 0.25 * zzi) * zi, MIN_RADIUS_M) * rgain, MIN_RADIUS_M)
    r1r2 = 0.0011 * r2 + 0.14 if r2 < 600.0 else 0.8
    r1 = r1r2 * r2
    wt = max(cz * (1.0 - 1.1 * zzi) * wstar, 0.0) * wgain
    wc = 3.0 * wt * (r2 ** 3 - r2 ** 2 * r1) / (r2 ** 3 - r1 ** 3)
    ka, kb, kc, kd = _SHAPE_ROWS[bisect.bisect_left(_SHAPE_MID_LIST, r1r2)]   # np.searchsorted's 'left' rule
    rr2 = r / r2
    ws = max(1.0 / (1.0 + (ka * abs(rr2 + kc)) ** kb) + kd * rr2, 0.0) if zzi < 1.0 else 0.0
    ring = (math.pi / 6.0) * math.sin(math.pi * rr2) if (r > r1 and rr2 < 2.0) else 0.0
    swd = 2.5 * (zzi - 0.5) if 0.5 < zzi <= 0.9 else 0.0
    w2 = ws * wc + min(swd * ring, 0.0) * wt
    if r <= r1:
        return w2
    return w2 * (1.0 - env / wc) + env if wc > 0 else env


def cloud_size_factor(t_s: np.ndarray | float, cloud_on_s: np.ndarray, lift_end_s: np.ndarray,
                      end_s: np.ndarray) -> np.ndarray:
    """A cloud's diameter over its full size at time t: it grows from 0.3 to 1 while its column lifts, then
    its area shrinks linearly to nothing (a passive cloud evaporating)."""
    grow = np.clip((t_s - cloud_on_s) / np.maximum(lift_end_s - cloud_on_s, 1.0), 0.3, 1.0)
    decay = np.clip((end_s - t_s) / np.maximum(end_s - lift_end_s, 1.0), 0.0, 1.0)
    return np.where(t_s < lift_end_s, grow, np.sqrt(decay))


def environment_sink_mps(z_m: float, zi_m: float, wstar_mps: float, thermals_per_km2: float) -> float:
    """Allen's environment sink (m/s, <= 0): what rises in the updrafts sinks around them.

    we = -At w-bar (1 - swd) / (A - At), At = N pi r-bar^2 per unit area A.
    """
    share = thermals_per_km2 * 1e-6 * math.pi * float(mean_radius_m(z_m, zi_m)) ** 2
    if share >= 1.0:
        raise ValueError("thermal density too high: updrafts would cover the whole sky")
    zzi = z_m / zi_m
    swd = 2.5 * (zzi - 0.5) if 0.5 < zzi <= 0.9 else 0.0
    return min(0.0, -share * float(mean_updraft_mps(z_m, zi_m, wstar_mps)) * (1.0 - swd) / (1.0 - share))


@dataclass
class Columns:
    """The day's thermal columns, one row each (arrays of length n)."""

    trigger_n: np.ndarray      # ground trigger, m north of S
    trigger_e: np.ndarray
    born_s: np.ndarray         # flight time the column starts lifting
    life_s: np.ndarray         # its whole life, lift and cloud
    lift_share: np.ndarray     # share of the life with lift
    cloud_on_share: np.ndarray  # share of the life before the cloud forms (inf: a blue thermal)
    wgain: np.ndarray
    rgain: np.ndarray
    cloud_diameter_m: np.ndarray

    def __len__(self) -> int:
        return len(self.born_s)

    @property
    def lift_end_s(self) -> np.ndarray:
        return self.born_s + self.lift_share * self.life_s

    @property
    def end_s(self) -> np.ndarray:
        return self.born_s + self.life_s


@dataclass
class Atmosphere:
    """A convective day: boundary layer depth (= cloud base) ``zi_m``, ``wstar_mps``, a uniform wind."""

    zi_m: float
    wstar_mps: float
    wind_n_mps: float
    wind_e_mps: float
    columns: Columns
    env_sink_mps: float = 0.0
    rise_mps: float = 2.5      # a column's rise speed for its lean (SITL: the thermal strength W)
    # 'plume': a fixed ground trigger, the column leaning downwind at wind / rise (ArduPilot SITL); 'drift': the
    # column and its cloud drift with the wind together from the trigger at birth, no lean in a uniform wind.
    lean: str = "plume"

    def __post_init__(self) -> None:
        c = self.columns
        self._lift_end = c.lift_end_s
        self._end = c.end_s
        self._cloud_on = c.born_s + c.cloud_on_share * c.life_s
        self._rise = self.rise_mps * np.maximum(c.wgain, 0.3)
        self._nearby_key: dict[float, tuple[float, float, float]] = {}
        self._nearby_idx: dict[float, np.ndarray] = {}
        self._rows_of: np.ndarray | None = None
        self._rows: tuple[np.ndarray, ...] = ()
        self._build_index()

    def _build_index(self) -> None:
        """Columns bucketed on a grid by an *anchor*: a plume's ground trigger (what ``_nearby``'s test measures
        from), a drifting thermal's position extrapolated to t = 0 (all drift at the wind's speed, so the
        query point moves back instead)."""
        c = self.columns
        if self.lean == "drift":
            an, ae = c.trigger_n - self.wind_n_mps * c.born_s, c.trigger_e - self.wind_e_mps * c.born_s
        else:
            an, ae = c.trigger_n, c.trigger_e
        kn, ke = np.floor(an / INDEX_CELL_M).astype(np.int64), np.floor(ae / INDEX_CELL_M).astype(np.int64)
        order = np.lexsort((ke, kn))
        keys = np.stack([kn[order], ke[order]], axis=1)
        self._cells: dict[tuple[int, int], np.ndarray] = {}
        if len(order):
            starts = np.flatnonzero(np.r_[True, np.any(keys[1:] != keys[:-1], axis=1)])
            for a, b in zip(starts, np.r_[starts[1:], len(order)]):
                self._cells[(int(keys[a, 0]), int(keys[a, 1]))] = np.sort(order[a:b])

    def _candidates(self, north_m: float, east_m: float, t_s: float, reach_m: float) -> np.ndarray:
        """Indices of every column whose anchor lies in a grid cell within ``reach_m`` of the point: a superset
        of those within ``reach_m``, in increasing order.  A drifting column born after t = 0 is anchored where
        it would have been at t = 0, and reached by its trigger only after its birth, where the exact test
        measures it: the anchor distance equals the test's for a column already born, and differs by at most the
        wind's run over the refresh period for one about to be (``_nearby`` looks that far ahead)."""
        r = reach_m
        if self.lean == "drift":
            north_m, east_m = north_m - self.wind_n_mps * t_s, east_m - self.wind_e_mps * t_s
            r += math.hypot(self.wind_n_mps, self.wind_e_mps) * NEARBY_REFRESH_S
        n0, n1 = int(math.floor((north_m - r) / INDEX_CELL_M)), int(math.floor((north_m + r) / INDEX_CELL_M))
        e0, e1 = int(math.floor((east_m - r) / INDEX_CELL_M)), int(math.floor((east_m + r) / INDEX_CELL_M))
        parts = [self._cells[k] for i in range(n0, n1 + 1) for j in range(e0, e1 + 1)
                 if (k := (i, j)) in self._cells]
        return np.sort(np.concatenate(parts)) if parts else np.zeros(0, np.int64)

    # ------------------------------------------------------------ geometry
    def _offset_s(self, born_s: np.ndarray, rise_mps: np.ndarray, z_m: float, t_s: float) -> np.ndarray:
        """Seconds of wind that carry columns (their birth times and rise speeds) from their trigger at height z
        and time t: the lean z / rise of a fixed-source plume, or the time since birth of a drifting thermal."""
        if self.lean == "drift":
            return np.maximum(t_s - born_s, 0.0)
        return z_m / rise_mps

    def core_at(self, z_m: float, t_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(north, east) of every column's core at height z and time t: the trigger plus its downwind offset."""
        off = self._offset_s(self.columns.born_s, self._rise, z_m, t_s)
        return (self.columns.trigger_n + self.wind_n_mps * off, self.columns.trigger_e + self.wind_e_mps * off)

    def _nearby(self, north_m: float, east_m: float, t_s: float, radius_m: float = NEARBY_RADIUS_M) -> np.ndarray:
        """Columns that may lift within ``radius_m`` of the point in the next ``NEARBY_REFRESH_S`` (cached per
        radius).

        The flight model asks every step; the set only changes as the aircraft moves a few hundred
        metres or a column is born or dies, so it is rebuilt every NEARBY_REFRESH_S or NEARBY_MOVE_M.
        """
        key = self._nearby_key.get(radius_m)
        # Only forward in time: every strategy flies the same day's air in turn from the same start, and a set
        # cached late in one flight does not hold early in the next.
        if key is not None and key[0] <= t_s < key[0] + NEARBY_REFRESH_S and math.hypot(north_m - key[1], east_m - key[2]) < NEARBY_MOVE_M:
            return self._nearby_idx[radius_m]
        c = self.columns
        wind = math.hypot(self.wind_n_mps, self.wind_e_mps)
        if self.lean == "drift":
            bound = radius_m + NEARBY_MOVE_M + wind * NEARBY_REFRESH_S
        else:
            bound = radius_m + NEARBY_MOVE_M + wind * float(self.zi_m / self._rise.min() if len(c) else 0.0)
        # The exact test below on the spatial index's candidates only: the same set as over every column.
        idx = self._candidates(north_m, east_m, t_s, bound)
        live = (c.born_s[idx] <= t_s + NEARBY_REFRESH_S) & (self._lift_end[idx] >= t_s)
        if self.lean == "drift":
            # Where each column is now; it moves by the wind's run over the refresh period.
            off = np.maximum(t_s - c.born_s[idx], 0.0)
            pn, pe = c.trigger_n[idx] + self.wind_n_mps * off, c.trigger_e[idx] + self.wind_e_mps * off
            reach = radius_m + NEARBY_MOVE_M + wind * NEARBY_REFRESH_S
        else:
            pn, pe = c.trigger_n[idx], c.trigger_e[idx]
            reach = radius_m + NEARBY_MOVE_M + wind * self.zi_m / self._rise[idx]
        near = live & (np.hypot(pn - north_m, pe - east_m) < reach)
        self._nearby_idx[radius_m] = idx[near]
        self._nearby_key[radius_m] = (t_s, north_m, east_m)
        return self._nearby_idx[radius_m]

    def vertical_wind_mps(self, north_m: float, east_m: float, z_m: float, t_s: float) -> float:
        """Air's vertical speed at a point (m/s, up positive): the nearest lifting column, Allen's profile."""
        if z_m <= 0.0:
            return 0.0
        env = self.env_sink_mps
        env = env * max(0.0, 1.0 - z_m / self.zi_m) if z_m < self.zi_m else 0.0
        idx = self._nearby(north_m, east_m, t_s)
        if len(idx) == 0:
            return env
        c = self.columns
        cn, ce, ramp = self._cores(idx, z_m, t_s, keep=True)
        d2 = np.where(ramp > 0.0, (cn - north_m) ** 2 + (ce - east_m) ** 2, np.inf)
        k = int(np.argmin(d2))
        if not np.isfinite(d2[k]):
            return env
        i = idx[k]
        return float(updraft_mps(math.sqrt(d2[k]), z_m, self.zi_m, self.wstar_mps, c.wgain[i] * ramp[k],
                                 c.rgain[i], env))

    def nearest_core(self, north_m: float, east_m: float, z_m: float, t_s: float,
                     within_r2: float = 2.0) -> tuple[float, float] | None:
        """The core (north, east) of the nearest lifting column within ``within_r2`` outer radii, or None."""
        idx = self._nearby(north_m, east_m, t_s)
        if len(idx) == 0:
            return None
        cn, ce, live = self._cores(idx, z_m, t_s, keep=True)
        d = np.where(live > 0.0, np.hypot(cn - north_m, ce - east_m), np.inf)
        k = int(np.argmin(d))
        r2 = float(mean_radius_m(z_m, self.zi_m)) * self.columns.rgain[idx[k]]
        return (float(cn[k]), float(ce[k])) if d[k] < within_r2 * r2 else None

    def _cores(self, idx: np.ndarray, z_m: float, t_s: float,
               keep: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(north, east, lift envelope) of columns ``idx`` at height z and time t."""
        if idx is self._rows_of:
            rows = self._rows
        else:
            c = self.columns
            rows = (c.trigger_n[idx], c.trigger_e[idx], c.born_s[idx], self._lift_end[idx], self._rise[idx])
            if keep:
                # The flight model asks for the same nearby set every step until it is rebuilt: its rows are
                # gathered once.
                self._rows, self._rows_of = rows, idx
        trigger_n, trigger_e, born, lift_end, rise = rows
        off = self._offset_s(born, rise, z_m, t_s)
        # np.minimum(np.maximum(.)) is np.clip's arithmetic without its wrapper's cost.
        ramp = np.minimum(np.minimum(np.maximum((t_s - born) / RAMP_S, 0.0), 1.0),
                          np.minimum(np.maximum((lift_end - t_s) / RAMP_S, 0.0), 1.0))
        return trigger_n + self.wind_n_mps * off, trigger_e + self.wind_e_mps * off, ramp

    def clouds(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Clouds in the sky at time t: (north, east, diameter m, active?, column index).

        A cloud forms at its column's top and stays there while the column
        lifts (growing, ``active``); after the lift stops it drifts with the
        wind and shrinks to nothing by the end of its life (passive).
        """
        c = self.columns
        vis = (t_s >= self._cloud_on) & (t_s < self._end)
        idx = np.nonzero(vis)[0]
        active = t_s < self._lift_end[idx]
        if self.lean == "drift":
            # The cloud drifts with its column all its life, and on after the lift stops.
            tn, te = self.core_at(self.zi_m, t_s)
            n, e = tn[idx], te[idx]
        else:
            tn, te = self.core_at(self.zi_m)
            drift_s = np.maximum(t_s - self._lift_end[idx], 0.0)
            n = tn[idx] + self.wind_n_mps * drift_s
            e = te[idx] + self.wind_e_mps * drift_s
        size = c.cloud_diameter_m[idx] * cloud_size_factor(t_s, self._cloud_on[idx], self._lift_end[idx], self._end[idx])
        return n, e, size, active, idx

    def core_of(self, column: int, z_m: float, t_s: float) -> tuple[float, float]:
        """(north, east) of one column's core at height z and time t."""
        cn, ce, _ = self._cores(np.array([column]), z_m, t_s)
        return float(cn[0]), float(ce[0])

    def cloud_visible(self, idx: np.ndarray, t_s: float) -> np.ndarray:
        """(len(idx),) bool: the column carries a visible cloud at time t."""
        return (t_s >= self._cloud_on[idx]) & (t_s < self._end[idx])

    def lifting_cores(self, t_s: float, z_m: float, near: tuple[float, float],
                      radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(north, east, column index) of the cores lifting at time t at height z within ``radius_m`` of
        ``near``: what an oracle knows."""
        idx = self._nearby(near[0], near[1], t_s, radius_m)
        cn, ce, ramp = self._cores(idx, z_m, t_s)
        m = ramp > 0.0
        return cn[m], ce[m], idx[m]
