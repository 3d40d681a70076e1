"""Angle arithmetic in degrees: wrapping and shortest differences."""

from __future__ import annotations

import math

import numpy as np


def wrap360(deg):
    """Wrap to [0, 360).  Works on floats and arrays."""
    if isinstance(deg, (float, int)):
        # The flight model's every step: plain floats, the same floor-modulo as np.mod.
        out = math.fmod(float(deg), 360.0)
        if out < 0.0:
            out += 360.0
        return 0.0 if out >= 360.0 else out + 0.0
    out = np.mod(deg, 360.0)
    # np.mod can return 360.0 for tiny negative inputs through rounding.
    out = np.where(out >= 360.0, 0.0, out)
    return float(out) if np.ndim(out) == 0 else out


def wrap180(deg):
    """Wrap to [-180, 180)."""
    if isinstance(deg, (float, int)):
        return wrap360(float(deg) + 180.0) - 180.0
    out = wrap360(np.asarray(deg, dtype=np.float64) + 180.0) - 180.0
    return float(out) if np.ndim(out) == 0 else out


def angle_diff(a, b):
    """Signed shortest difference a - b in [-180, 180)."""
    if isinstance(a, (float, int)) and isinstance(b, (float, int)):
        return wrap180(float(a) - float(b))
    return wrap180(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def interpolate_heading(h0: float, h1: float, frac: float) -> float:
    """Heading between h0 and h1 along the shorter arc, frac in [0, 1]."""
    return wrap360(h0 + frac * angle_diff(h1, h0))
