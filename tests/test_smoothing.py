"""Kalman smoothing of counts (filterpy), matching the original implementation."""

import numpy as np
import pytest

from soarguide.detector.smoothing import CountSmoother
from soarguide.settings import SmoothingSettings


def test_first_update_with_zero_matches_the_reference_counts():
    # The original stored 0.0050 for an empty first frame: x0 = 2, P0 = 1000, R = 5.
    s = CountSmoother(3, SmoothingSettings())
    assert s.update(np.zeros(3)) == pytest.approx([0.005, 0.005, 0.005], abs=5e-4)


def test_converges_to_a_constant_count_and_damps_noise():
    rng = np.random.default_rng(0)
    s = CountSmoother(1, SmoothingSettings())
    raw = 10 + rng.normal(0, 2, 200)
    out = np.array([s.update(np.array([z]))[0] for z in raw])
    assert abs(out[-50:].mean() - 10) < 1.0
    assert out[-100:].std() < raw[-100:].std() / 2


def test_channels_are_independent():
    s = CountSmoother(2, SmoothingSettings())
    for _ in range(60):
        out = s.update(np.array([0.0, 20.0]))
    assert out[0] == pytest.approx(0.0, abs=0.5)
    assert out[1] == pytest.approx(20.0, abs=0.5)


def test_reset_forgets_the_past():
    s = CountSmoother(1, SmoothingSettings())
    for _ in range(50):
        s.update(np.array([30.0]))
    s.reset()
    assert s.update(np.array([0.0]))[0] == pytest.approx(0.005, abs=5e-4)
