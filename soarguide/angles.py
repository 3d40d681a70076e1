"""Angle arithmetic in degrees: wrapping and shortest differences."""

from __future__ import annotations

import numpy as np


def wrap360(deg):
    """Wrap to [0, 360).  Works on floats and arrays."""
    out = np.mod(deg, 360.0)
    # np.mod can return 360.0 for tiny negative inputs through rounding.
    out = np.where(out >= 360.0, 0.0, out)
    return float(out) if np.ndim(out) == 0 else out


def wrap180(deg):
    """Wrap to [-180, 180)."""
    out = wrap360(np.asarray(deg, dtype=np.float64) + 180.0) - 180.0
    return float(out) if np.ndim(out) == 0 else out


def angle_diff(a, b):
    """Signed shortest difference a - b in [-180, 180)."""
    return wrap180(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def interpolate_heading(h0: float, h1: float, frac: float) -> float:
    """Heading between h0 and h1 along the shorter arc, frac in [0, 1]."""
    return wrap360(h0 + frac * angle_diff(h1, h0))
