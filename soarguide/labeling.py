"""Tile labels for a new camera: the state behind ``soarguide label`` (the page is ``web/label.html``).

A ``LabelSession`` holds the frames of one folder, the labels already in the output file (so a session
resumes where the last one stopped) and the detector's guesses.  Every change is written at once, the
whole file replaced atomically (temporary file, fsync, rename), so no click is lost and a crash never
leaves half a file.  The file is the shared format: ``frame,row,col,label,votes``, one line per analysed
tile (rows ``0 .. rows - excluded_bottom_rows - 1``), ``votes`` kept from an existing file for tiles not
changed here and left empty otherwise.

A frame counts as labelled once a person has acted on it: a click on one of its tiles saves that tile
and, with it, the frame's other tiles as they were shown (the detector's guess, or the file's labels);
``accept`` saves a frame as shown without a change.  Unvisited frames stay out of the file, so the
detector's guesses never pass for a person's labels.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from soarguide.sources import IMAGE_SUFFIXES


class LabelError(ValueError):
    """A request names a frame or tile that does not exist, or a label other than 0 / 1."""


@dataclass
class LabelSession:
    frames_dir: Path
    out: Path
    rows: int                 # analysed rows (the grid's rows minus its excluded bottom rows)
    cols: int
    guess: Callable[[Path], np.ndarray] | None = None    # frame path -> (rows, cols) 0/1 detector guess
    coverage: Callable[[Path], float] | None = None      # frame path -> share of its height the rows cover
    frames: list[str] = field(default_factory=list)
    labels: dict[str, np.ndarray] = field(default_factory=dict)     # saved, (rows, cols) int8
    votes: dict[tuple[str, int, int], str] = field(default_factory=dict)
    _guesses: dict[str, np.ndarray] = field(default_factory=dict)
    _heights: dict[str, float] = field(default_factory=dict)

    @classmethod
    def open(cls, frames_dir: str | Path, out: str | Path | None, rows: int, cols: int,
             guess: Callable[[Path], np.ndarray] | None = None,
             coverage: Callable[[Path], float] | None = None) -> "LabelSession":
        frames_dir = Path(frames_dir)
        if not frames_dir.is_dir():
            raise LabelError(f"{frames_dir}: not a folder")
        frames = sorted(p.name for p in frames_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not frames:
            raise LabelError(f"{frames_dir}: no images")
        out = Path(out) if out else frames_dir.resolve().parent / "labels.csv"
        session = cls(frames_dir, out, rows, cols, guess, coverage, frames)
        if out.exists():
            session._read(out)
        return session

    def _read(self, path: Path) -> None:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            missing = {"frame", "row", "col", "label"} - set(reader.fieldnames or [])
            if missing:
                raise LabelError(f"{path}: not a labels file (missing {', '.join(sorted(missing))})")
            for line, rec in enumerate(reader, start=2):
                try:
                    frame, row, col, label = rec["frame"], int(rec["row"]), int(rec["col"]), int(rec["label"])
                except (TypeError, ValueError):
                    raise LabelError(f"{path}:{line}: row, col and label must be integers") from None
                if not (0 <= row < self.rows and 0 <= col < self.cols) or label not in (0, 1):
                    raise LabelError(f"{path}:{line}: tile ({row}, {col}) label {label} does not fit a "
                                     f"{self.rows} x {self.cols} grid of 0/1 labels")
                grid = self.labels.setdefault(frame, np.full((self.rows, self.cols), -1, np.int8))
                grid[row, col] = label
                if rec.get("votes"):
                    self.votes[(frame, row, col)] = rec["votes"]

    # ------------------------------------------------------------ reads
    def _check_frame(self, frame: str) -> None:
        if frame not in self.frames:
            raise LabelError(f"no frame {frame!r} in {self.frames_dir}")

    def shown(self, frame: str) -> tuple[np.ndarray, str]:
        """The frame's labels as the page shows them and where they come from: 'file' (saved), 'guess'
        (the detector's), or 'none' (no detector: everything 0)."""
        self._check_frame(frame)
        if frame in self.labels and (self.labels[frame] >= 0).all():
            return self.labels[frame], "file"
        if self.guess is not None:
            if frame not in self._guesses:
                self._guesses[frame] = np.asarray(self.guess(self.frames_dir / frame), np.int8)
            base = self._guesses[frame].copy()
            source = "guess"
        else:
            base, source = np.zeros((self.rows, self.cols), np.int8), "none"
        if frame in self.labels:          # a partly labelled frame (from another tool): saved tiles win
            saved = self.labels[frame] >= 0
            base[saved] = self.labels[frame][saved]
        return base, source

    def grid_height(self, frame: str) -> float:
        """The share of the frame's height (from the top) that the analysed rows cover, 0..1."""
        self._check_frame(frame)
        if frame not in self._heights:     # reads the image: once per frame
            self._heights[frame] = 1.0 if self.coverage is None else float(self.coverage(self.frames_dir / frame))
        return self._heights[frame]

    def summary(self) -> dict:
        return {"frames": [{"name": f, "labelled": f in self.labels} for f in self.frames],
                "rows": self.rows, "cols": self.cols, "out": str(self.out),
                "labelled_frames": len(self.labels), "labelled_tiles": self.tile_count()}

    def tile_count(self) -> int:
        return int(sum((g >= 0).sum() for g in self.labels.values()))

    # ------------------------------------------------------------ writes
    def set(self, frame: str, row: int, col: int, label: int) -> None:
        """One tile, from a click or a script: saved with the frame's other tiles as shown."""
        self._check_frame(frame)
        integers = all(isinstance(v, int) and not isinstance(v, bool) for v in (row, col))
        if not (integers and 0 <= row < self.rows and 0 <= col < self.cols):
            raise LabelError(f"tile ({row}, {col}) is outside the {self.rows} x {self.cols} grid")
        if label not in (0, 1) or isinstance(label, bool):
            raise LabelError(f"label must be 0 or 1, got {label!r}")
        grid, _source = self.shown(frame)
        grid = grid.copy()
        if grid[row, col] != label:
            self.votes.pop((frame, row, col), None)    # a person changed it: the old vote count no longer holds
        grid[row, col] = label
        self.labels[frame] = grid
        self.save()

    def accept(self, frame: str) -> None:
        """Save the frame as shown, unchanged."""
        grid, _source = self.shown(frame)
        self.labels[frame] = grid.copy()
        self.save()

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["frame", "row", "col", "label", "votes"])
        for frame in sorted(self.labels):
            grid = self.labels[frame]
            for row in range(self.rows):
                for col in range(self.cols):
                    if grid[row, col] >= 0:
                        w.writerow([frame, row, col, int(grid[row, col]), self.votes.get((frame, row, col), "")])
        return buf.getvalue()

    def save(self) -> None:
        tmp = self.out.with_name(self.out.name + ".tmp")
        self.out.parent.mkdir(parents=True, exist_ok=True)
        with tmp.open("w", newline="") as fh:
            fh.write(self.to_csv())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.out)
