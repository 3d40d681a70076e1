"""Score the detector against tile labels: confusion matrices per subset.

Tiles are matched to detector quadrants by pixel geometry: a label grid
(rows x cols over the stored image) must line up with analysed cells of the
detector's grid after resizing and padding; otherwise the evaluation stops
with an error saying so rather than scoring the wrong tiles.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from soarguide.detector.smoothing import CountSmoother
from soarguide.evaluation.datasets import DatasetError, LabelGrid, TileDataset
from soarguide.evaluation.features import FrameFeatures
from soarguide.evaluation.metrics import Confusion
from soarguide.settings import DetectorSettings

ALIGN_TOLERANCE_PX = 2.0


@dataclass
class TileTable:
    """One row per labelled tile (parallel arrays)."""

    frame: np.ndarray        # (T,) str
    video: np.ndarray        # (T,) str
    index: np.ndarray        # (T,) int, 1-based position of the frame in name order
    row: np.ndarray
    col: np.ndarray
    label: np.ndarray        # (T,) bool
    votes: np.ndarray        # (T,) int, -1 when unknown
    lines: np.ndarray
    circles: np.ndarray
    brightness: np.ndarray   # (T,) mean gray level of the tile's frame
    glare: np.ndarray | None = None         # (T,) share of saturated pixels in the tile's frame, 0..1
    features: np.ndarray | None = None      # (T, F) tile-classifier features, when collected
    probability: np.ndarray | None = None   # (T,) tile-classifier P(cumuliform): replaces the count score
    score: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.score = self.lines + self.circles if self.probability is None else self.probability

    def weighted_score(self, line_weight: float, circle_weight: float) -> np.ndarray:
        if self.probability is not None:
            return self.probability
        return line_weight * self.lines + circle_weight * self.circles

    def subset(self, mask: np.ndarray) -> "TileTable":
        optional = {f: None if getattr(self, f) is None else getattr(self, f)[mask]
                    for f in ("glare", "features", "probability")}
        return TileTable(*(getattr(self, f)[mask] for f in (
            "frame", "video", "index", "row", "col", "label", "votes", "lines", "circles", "brightness")),
            **optional)


def align_tiles(label_grid: LabelGrid, image_size: tuple[int, int], feat: FrameFeatures) -> dict[tuple[int, int], tuple[int, int]]:
    """Map each label tile (r, c) to the detector cell covering the same pixels."""
    w, h = image_size
    scale = feat.grid.width / w
    cw_l, ch_l = w / label_grid.cols * scale, h / label_grid.rows * scale
    g = feat.grid
    mapping = {}
    for r in range(label_grid.rows - label_grid.excluded_bottom_rows):
        for c in range(label_grid.cols):
            x0, y0 = c * cw_l, r * ch_l
            dc, dr = x0 / g.cell_width, y0 / g.cell_height
            ok = (abs(cw_l - g.cell_width) <= ALIGN_TOLERANCE_PX and abs(ch_l - g.cell_height) <= ALIGN_TOLERANCE_PX
                  and abs(dc - round(dc)) * g.cell_width <= ALIGN_TOLERANCE_PX
                  and abs(dr - round(dr)) * g.cell_height <= ALIGN_TOLERANCE_PX
                  and 0 <= round(dr) < g.analysed_rows and 0 <= round(dc) < g.cols)
            if not ok:
                raise DatasetError(
                    f"labels refer to a {label_grid.rows} x {label_grid.cols} grid over {w} x {h} px images, which "
                    f"does not line up with the detector's {g.rows} x {g.cols} grid ({g.excluded_bottom_rows} "
                    f"excluded) over {g.width} x {g.height} px: set detector.grid to match the labels")
            mapping[(r, c)] = (int(round(dr)), int(round(dc)))
    return mapping


def build_table(ds: TileDataset, features: list[FrameFeatures], settings: DetectorSettings,
                smooth: bool = False, tile_arrays: list[np.ndarray] | None = None) -> TileTable:
    """One row per labelled tile; ``tile_arrays`` (per frame, (rows, cols, F)) adds classifier features."""
    cols: dict[str, list[Any]] = {k: [] for k in ("frame", "video", "index", "row", "col", "label", "votes",
                                                   "lines", "circles", "brightness")}
    gathered: list[np.ndarray] = []
    glare: list[float] = []
    smoothers: dict[str, CountSmoother] = {}
    mappings: dict[tuple[int, int], dict] = {}
    for i, (frame, feat) in enumerate(zip(ds.frames, features, strict=True), start=1):
        if feat.error:
            raise DatasetError(feat.error)
        if feat.image_size not in mappings:
            mappings[feat.image_size] = align_tiles(ds.grid, feat.image_size, feat)
        mapping = mappings[feat.image_size]
        lines, circles = feat.counts(settings.colour)
        if smooth:
            # Frames of one video in name order form a sequence.
            s = smoothers.setdefault(frame.video, CountSmoother(2 * lines.size, settings.smoothing))
            out = np.maximum(s.update(np.concatenate([lines.ravel(), circles.ravel()])), 0.0)
            lines, circles = out[:lines.size].reshape(lines.shape), out[lines.size:].reshape(lines.shape)
        for (r, c), (dr, dc) in mapping.items():
            label = int(frame.labels[r, c])
            if label < 0:
                continue
            cols["frame"].append(frame.name)
            cols["video"].append(frame.video)
            cols["index"].append(i)
            cols["row"].append(r)
            cols["col"].append(c)
            cols["label"].append(bool(label))
            cols["votes"].append(int(frame.votes[r, c]) if frame.votes is not None else -1)
            cols["lines"].append(float(lines[dr, dc]))
            cols["circles"].append(float(circles[dr, dc]))
            cols["brightness"].append(feat.mean_brightness)
            glare.append(feat.glare_fraction)
            if tile_arrays is not None:
                gathered.append(tile_arrays[i - 1][dr, dc])
    arrays = {k: np.asarray(v) for k, v in cols.items()}
    arrays["label"] = arrays["label"].astype(bool)
    arrays["glare"] = np.asarray(glare, dtype=np.float64)
    if tile_arrays is not None:
        width = tile_arrays[0].shape[-1] if tile_arrays else 0
        arrays["features"] = np.asarray(gathered, dtype=np.float64).reshape(-1, width)
    return TileTable(**arrays)


def parse_subsets(spec: str) -> list[tuple[str, int, int]] | str:
    """'video' or comma-separated 1-based frame ranges 'A-B' (inclusive), like the paper's Table 5."""
    spec = spec.strip()
    if spec in ("video", "none"):
        return spec
    out = []
    for part in spec.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", part)
        if not m or int(m.group(1)) > int(m.group(2)):
            raise DatasetError(f"--subsets {spec!r}: expected 'video' or ranges like 1-1420,1000-2500")
        out.append((f"{m.group(1)}-{m.group(2)}", int(m.group(1)), int(m.group(2))))
    return out


def confusion_at(table: TileTable, threshold: float, line_weight: float = 1.0, circle_weight: float = 1.0,
                 mask: np.ndarray | None = None) -> Confusion:
    pred = table.weighted_score(line_weight, circle_weight) > threshold
    if mask is None:
        return Confusion.from_arrays(table.label, pred)
    return Confusion.from_arrays(table.label[mask], pred[mask])


def subset_masks(table: TileTable, spec: str) -> dict[str, np.ndarray]:
    parsed = parse_subsets(spec)
    if parsed == "none":
        return {}
    if parsed == "video":
        return {v: table.video == v for v in sorted(set(table.video.tolist()))}
    return {name: (table.index >= lo) & (table.index <= hi) for name, lo, hi in parsed}


BRIGHTNESS_BANDS = ((0.0, 110.0, "dark (<110)"), (110.0, 150.0, "medium (110-150)"), (150.0, 256.0, "bright (>=150)"))


GLARE_SHARE = 0.01   # a frame with at least 1 % saturated pixels has the sun or its glare in view


def condition_masks(table: TileTable) -> dict[str, np.ndarray]:
    """Tiles grouped by their frame's conditions (mean brightness; sun or glare in view): where the method fails."""
    out = {name: (table.brightness >= lo) & (table.brightness < hi) for lo, hi, name in BRIGHTNESS_BANDS}
    if table.glare is not None:
        out["glare (>= 1 % saturated)"] = table.glare >= GLARE_SHARE
        out["no glare"] = table.glare < GLARE_SHARE
    return out


def threshold_sweep(table: TileTable, thresholds: np.ndarray, line_weight: float = 1.0,
                    circle_weight: float = 1.0) -> dict[str, np.ndarray]:
    """TPR, TNR, BA and FPR at each threshold (vectorised)."""
    score = table.weighted_score(line_weight, circle_weight)
    pred = score[None, :] > thresholds[:, None]
    pos = table.label[None, :]
    tp = (pred & pos).sum(1)
    tn = (~pred & ~pos).sum(1)
    p = max(int(table.label.sum()), 1)
    n = max(int((~table.label).sum()), 1)
    tpr, tnr = tp / p, tn / n
    return {"threshold": thresholds, "tpr": tpr, "tnr": tnr, "ba": (tpr + tnr) / 2, "fpr": 1 - tnr}
