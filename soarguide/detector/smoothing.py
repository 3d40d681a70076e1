"""Per-quadrant Kalman smoothing of primitive counts (paper section 3.3 and 4).

The paper smooths the line and the circle count of every quadrant with its
own Kalman filter.  The original code used a constant-velocity model per
count (state: count and its rate; dt 0.1, white process noise 0.1,
measurement variance 5, initial state 2 with variance 1000); those are the
defaults in ``[detector.smoothing]``.

All filters share the same model and are updated on every frame, so they are
stacked into one filterpy ``KalmanFilter`` with block-diagonal matrices:
independent filters mathematically, one predict/update per frame in cost
(about 70 us for 24 counts) instead of 24 Python-level filter calls.
"""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from soarguide.settings import SmoothingSettings


class CountSmoother:
    """Kalman-smooths ``n`` independent counts, one measurement vector per frame."""

    def __init__(self, n: int, settings: SmoothingSettings) -> None:
        if n < 1:
            raise ValueError("CountSmoother needs at least one count")
        self.n = n
        self.settings = settings
        self._filter = self._make_filter()

    def _make_filter(self) -> KalmanFilter:
        s, n = self.settings, self.n
        kf = KalmanFilter(dim_x=2 * n, dim_z=n)
        eye = np.eye(n)
        kf.F = np.kron(eye, np.array([[1.0, 1.0], [0.0, 1.0]]))
        kf.H = np.kron(eye, np.array([[1.0, 0.0]]))
        kf.Q = np.kron(eye, Q_discrete_white_noise(dim=2, dt=s.dt, var=s.process_noise_var))
        kf.R = eye * s.measurement_var
        kf.P = np.eye(2 * n) * s.initial_var
        kf.x = np.kron(np.ones((n, 1)), np.array([[s.initial_count], [0.0]]))
        return kf

    def reset(self) -> None:
        """Forget the past: call at the start of a new sequence."""
        self._filter = self._make_filter()

    def update(self, counts: np.ndarray) -> np.ndarray:
        """Feed one frame's raw counts (n,) and return the smoothed counts (n,)."""
        z = np.asarray(counts, dtype=np.float64).reshape(self.n, 1)
        self._filter.predict()
        self._filter.update(z)
        return self._filter.x[0::2, 0].copy()
