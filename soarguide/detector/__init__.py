"""Cumuliform cloud detection: the paper's Canny + Hough method.

``create_detector(settings)`` returns the detector named by
``detector.method``; every detector has ``detect(image) -> FrameResult`` and
``reset()``.
"""

from __future__ import annotations

from soarguide.detector.canny_hough import CannyHoughDetector, FrameResult, Primitives
from soarguide.detector.frames import FrameError
from soarguide.detector.grid import Grid
from soarguide.settings import DetectorSettings

__all__ = ["CannyHoughDetector", "FrameError", "FrameResult", "Grid", "Primitives", "create_detector"]


def create_detector(settings: DetectorSettings, smoothing: bool | None = None) -> CannyHoughDetector:
    if settings.method == "canny_hough":
        return CannyHoughDetector(settings, smoothing=smoothing)
    raise ValueError(f"detector.method: unknown detector {settings.method!r}")
