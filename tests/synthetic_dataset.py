"""A small synthetic tile-labelled data set in the drone-sky layout (1024 x 432 crops)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from soarguide.sim.render import CloudSprite, render_sky


def make_tile_dataset(root: Path, videos: int = 3, frames_per_video: int = 4, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    (root / "frames").mkdir(parents=True)
    (root / "dataset.toml").write_text("[grid]\nrows = 3\ncols = 4\nexcluded_bottom_rows = 0\n")
    lines = ["frame,row,col,label,votes"]
    for v in range(videos):
        for f in range(frames_per_video):
            name = f"VID_{v:04d}_{f * 100:05d}.jpg"
            clouds, labelled = [], set()
            for _ in range(rng.integers(1, 4)):
                r, c = int(rng.integers(0, 3)), int(rng.integers(0, 4))
                clouds.append(CloudSprite(c * 256 + 128, r * 144 + 80, 55, brightness=float(rng.uniform(0.8, 1.0))))
                labelled.add((r, c))
            if rng.random() < 0.5:
                clouds.append(CloudSprite(rng.uniform(100, 900), rng.uniform(40, 380), 80, kind="veil"))
            img = render_sky(1024, 576, clouds, seed=int(rng.integers(1 << 30)))[:432]
            cv2.imwrite(str(root / "frames" / name), img)
            for r in range(3):
                for c in range(4):
                    lab = int((r, c) in labelled)
                    lines.append(f"{name},{r},{c},{lab},{3 * lab}")
    (root / "labels.csv").write_text("\n".join(lines) + "\n")
    return root
