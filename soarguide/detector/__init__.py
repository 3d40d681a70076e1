"""Cumuliform cloud detection: the paper's Canny + Hough method, the learned tile classifier, the tile CNN and
the pretrained-feature detector (EfficientNet-Lite0 features, ``pretrained.py``).

``create_detector(settings)`` returns the detector named by
``detector.method``; every detector has ``name``, ``detect(image, horizon=None) ->
FrameResult`` (with the camera's horizon at capture time, only the sky is analysed: ``horizon.py``) and
``reset()``.  A tile classifier whose model file cannot
be used falls back to the paper's method with a warning naming the file
(``fallback_reason`` on the returned detector says why).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Union

from soarguide.detector.canny_hough import CannyHoughDetector, FrameResult, Primitives
from soarguide.detector.frames import FrameError
from soarguide.detector.grid import Grid
from soarguide.detector.pretrained import PretrainedDetector, PretrainedModel, load_pretrained
from soarguide.detector.tile_classifier import TileClassifierDetector
from soarguide.detector.tile_cnn import TileCnn, TileCnnDetector
from soarguide.detector.tile_model import ModelError, load_model, read_model_doc
from soarguide.resources import shipped_path
from soarguide.settings import DetectorSettings

__all__ = ["CannyHoughDetector", "Detector", "FrameError", "FrameResult", "Grid", "ModelError", "Primitives",
           "TileClassifierDetector", "TileCnn", "TileCnnDetector", "create_detector", "load_cnn",
           "resolve_model_path"]

Detector = Union[CannyHoughDetector, TileClassifierDetector, TileCnnDetector, PretrainedDetector]
log = logging.getLogger("soarguide.detector")


MODELS_DIR = Path("config") / "models"


def resolve_model_path(name: str) -> Path:
    """The model file a configured name or path means.

    A bare name (no folder, no suffix, e.g. ``tile-classifier-drone-sky``)
    is ``config/models/NAME.json``; any path is taken as given.  Relative
    ones are looked up in the working directory, then among the files
    soarguide ships (``soarguide.resources``, the same in a checkout and a
    wheel install).  When nothing exists the first candidate is returned, so
    the error names what was looked for.
    """
    path = Path(name).expanduser()
    if path.is_absolute():
        return path
    bare = len(path.parts) == 1 and not path.suffix
    relative = MODELS_DIR / f"{name}.json" if bare else path
    return next((c for c in (relative, shipped_path(relative)) if c.exists()), relative)


_FALLBACKS_SAID: set[tuple[str, str]] = set()   # (method, error) already warned about in this process


def create_detector(settings: DetectorSettings, smoothing: bool | None = None) -> Detector:
    """The configured detector; ``smoothing`` (paper method only) overrides ``detector.smoothing.enabled``."""
    if settings.method == "canny_hough":
        return CannyHoughDetector(settings, smoothing=smoothing)
    learned = {"tile_classifier": (settings.classifier.model, load_model, TileClassifierDetector),
               "tile_cnn": (settings.classifier.cnn_model, load_cnn, TileCnnDetector),
               "pretrained": (settings.classifier.pretrained_model, load_pretrained_model, PretrainedDetector)}
    if settings.method not in learned:
        raise ValueError(f"detector.method: unknown detector {settings.method!r}")
    name, load, detector_class = learned[settings.method]
    path = resolve_model_path(name)
    try:
        return detector_class(settings, load(path), source=str(path))
    except ModelError as exc:
        if (settings.method, str(exc)) not in _FALLBACKS_SAID:
            # Said once per process: a command builds more than one detector (detect: stills and videos).
            _FALLBACKS_SAID.add((settings.method, str(exc)))
            log.warning("event=detector_fallback detector=%s error=%r using=canny_hough", settings.method, str(exc))
        fallback = CannyHoughDetector(settings, smoothing=smoothing)
        fallback.fallback_reason = str(exc)
        return fallback


def load_pretrained_model(path: Path) -> PretrainedModel:
    """A pretrained-feature head and its backbone, checked (digest, self-check scores); ModelError naming the
    file."""
    return load_pretrained(path, read_model_doc)


def load_cnn(path: Path) -> TileCnn:
    """A tile CNN model file, checked (format, shapes, self-check logits); ModelError naming the file."""
    return TileCnn.from_doc(read_model_doc(path), str(path))
