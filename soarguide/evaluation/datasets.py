"""Labelled data sets for evaluation and calibration.

Two layouts:

- **tile-labelled frames**: ``frames/`` (images), ``labels.csv`` with columns
  ``frame,row,col,label`` (optionally ``votes``), and an optional
  ``dataset.toml`` with a ``[grid]`` table (rows, cols, excluded_bottom_rows)
  stating the grid the labels refer to.  Frames without labels are ignored;
  labels for missing frames are an error naming them.
- **class folders** (the SWIMCAT layout): one sub-folder of images per class.

The *video* of a frame is the part of its file stem before the last ``_``
(``DJI_0255_00100.jpg`` -> ``DJI_0255``); folds are grouped by it.
"""

from __future__ import annotations

import csv
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from soarguide.sources import IMAGE_SUFFIXES


class DatasetError(ValueError):
    """The data set is malformed; the message names the file and line."""


@dataclass(frozen=True)
class LabelGrid:
    rows: int
    cols: int
    excluded_bottom_rows: int = 0


@dataclass
class LabelledFrame:
    name: str
    path: Path
    labels: np.ndarray          # (rows, cols) int8: 1, 0, or -1 for "no label"
    votes: np.ndarray | None    # (rows, cols) int8 or None

    @property
    def video(self) -> str:
        return video_of(self.name)


@dataclass
class TileDataset:
    root: Path
    grid: LabelGrid
    frames: list[LabelledFrame] = field(default_factory=list)
    unlabelled_frames: int = 0

    @property
    def videos(self) -> list[str]:
        return sorted({f.video for f in self.frames})

    def tile_count(self) -> int:
        return int(sum((f.labels >= 0).sum() for f in self.frames))


def video_of(frame_name: str) -> str:
    stem = Path(frame_name).stem
    return stem.rsplit("_", 1)[0] if "_" in stem else stem


def _read_grid(root: Path) -> LabelGrid | None:
    path = root / "dataset.toml"
    if not path.exists():
        return None
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid TOML: {exc}") from None
    grid = data.get("grid")
    if not isinstance(grid, dict):
        raise DatasetError(f"{path}: needs a [grid] table with rows, cols, excluded_bottom_rows")
    try:
        g = LabelGrid(int(grid["rows"]), int(grid["cols"]), int(grid.get("excluded_bottom_rows", 0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: [grid] needs integer rows and cols ({exc})") from None
    if g.rows < 1 or g.cols < 1 or not 0 <= g.excluded_bottom_rows < g.rows:
        raise DatasetError(f"{path}: [grid] rows and cols must be positive, excluded_bottom_rows < rows")
    return g


def load_tile_dataset(root: str | Path, default_grid: LabelGrid | None = None) -> TileDataset:
    """Load and validate a tile-labelled data set."""
    root = Path(root)
    labels_path = root / "labels.csv"
    frames_dir = root / "frames"
    if not labels_path.is_file():
        raise DatasetError(f"{root}: no labels.csv (expected frames/ and labels.csv)")
    if not frames_dir.is_dir():
        raise DatasetError(f"{root}: no frames/ folder")
    grid = _read_grid(root) or default_grid
    rows_seen: dict[str, dict[tuple[int, int], tuple[int, int | None]]] = {}
    with open(labels_path, newline="") as fh:
        reader = csv.DictReader(fh)
        header = reader.fieldnames or []
        missing = [c for c in ("frame", "row", "col", "label") if c not in header]
        if missing:
            raise DatasetError(f"{labels_path}:1: missing column(s) {', '.join(missing)} "
                               f"(expected frame,row,col,label)")
        has_votes = "votes" in header
        for line_no, rec in enumerate(reader, start=2):
            try:
                frame = (rec["frame"] or "").strip()
                row, col = int(rec["row"]), int(rec["col"])
                label_text = (rec["label"] or "").strip()
            except (TypeError, ValueError):
                raise DatasetError(f"{labels_path}:{line_no}: row and col must be integers") from None
            if not frame:
                raise DatasetError(f"{labels_path}:{line_no}: empty frame name")
            if label_text not in ("0", "1"):
                raise DatasetError(f"{labels_path}:{line_no}: label must be 0 or 1, got {label_text!r}")
            votes = None
            if has_votes and (rec.get("votes") or "").strip():
                try:
                    votes = int(rec["votes"])
                except ValueError:
                    raise DatasetError(f"{labels_path}:{line_no}: votes must be an integer") from None
            if row < 0 or col < 0 or (grid and (row >= grid.rows or col >= grid.cols)):
                raise DatasetError(f"{labels_path}:{line_no}: tile ({row}, {col}) is outside the "
                                   f"{grid.rows if grid else '?'} x {grid.cols if grid else '?'} grid")
            tiles = rows_seen.setdefault(frame, {})
            if (row, col) in tiles:
                raise DatasetError(f"{labels_path}:{line_no}: duplicate label for {frame} tile ({row}, {col})")
            tiles[(row, col)] = (int(label_text), votes)
    if not rows_seen:
        raise DatasetError(f"{labels_path}: no labels")
    if grid is None:
        grid = LabelGrid(max(r for t in rows_seen.values() for r, _ in t) + 1,
                         max(c for t in rows_seen.values() for _, c in t) + 1)
    missing_frames = sorted(name for name in rows_seen if not (frames_dir / name).is_file())
    if missing_frames:
        shown = ", ".join(missing_frames[:5]) + (" ..." if len(missing_frames) > 5 else "")
        raise DatasetError(f"{labels_path}: labels for {len(missing_frames)} missing frame(s): {shown}")
    ds = TileDataset(root, grid)
    for name in sorted(rows_seen):
        labels = np.full((grid.rows, grid.cols), -1, dtype=np.int8)
        votes = np.full((grid.rows, grid.cols), -1, dtype=np.int8)
        any_votes = False
        for (r, c), (lab, v) in rows_seen[name].items():
            labels[r, c] = lab
            if v is not None:
                votes[r, c] = v
                any_votes = True
        ds.frames.append(LabelledFrame(name, frames_dir / name, labels, votes if any_votes else None))
    all_images = [p for p in frames_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
    ds.unlabelled_frames = len(all_images) - len(ds.frames)
    return ds


@dataclass
class ClassDataset:
    root: Path
    classes: dict[str, list[Path]]


def load_class_dataset(root: str | Path) -> ClassDataset:
    root = Path(root)
    classes: dict[str, list[Path]] = {}
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        images = sorted(p for p in sub.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if images:
            classes[sub.name] = images
    if not classes:
        raise DatasetError(f"{root}: no class folders with images")
    return ClassDataset(root, classes)


def is_tile_dataset(root: str | Path) -> bool:
    return (Path(root) / "labels.csv").is_file()
