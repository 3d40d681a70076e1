"""The pretrained feature extractor: EfficientNet-Lite0 up to block 10, as an ONNX file.

One pass over the analysed part of a frame gives a (112, H/16, 32) feature map at 1/16 of its input, the
analysed part resized to 512 px wide keeping its aspect, the height rounded to a multiple of 16 (224 for the
1024 x 432 analysed part of a 16:9 frame, 384 for a square photo's 1024 x 768)
(``backbone_export.py`` made the file from ImageNet weights; provenance and licence beside it).  Each tile's
descriptor is the average of the feature cells it covers, weighted by how much of each cell is the tile's
and how much of it is sky (``tile_pool_weights``), so a tile cut by the horizon is judged on its sky part.

Runtime: onnxruntime with one thread when it is installed, else OpenCV's ONNX reader (slower, about 3x here);
no PyTorch.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from soarguide.detector.tile_model import ModelError

INPUT_W = 512
STRIDE = 16


def input_size(height: int, width: int) -> tuple[int, int]:
    """(rows, cols) of the backbone's input for an analysed part of ``height`` x ``width`` px: 512 wide, the
    aspect kept to the nearest multiple of 16 (the exported graph's padding is right only for those)."""
    rows = max(1, int(round(height * INPUT_W / width / STRIDE))) * STRIDE
    return rows, INPUT_W


def input_tensor(bgr: np.ndarray) -> np.ndarray:
    """(1, 3, rows, 512) float32 (``input_size``) scaled as TF-Lite's EfficientNet-Lite expects ((x - 127) / 128, RGB)
    from the analysed part of a frame, (H, W, 3) uint8 BGR, its ground already painted out
    (``horizon.paint_ground``: the network's receptive fields then see no ground texture and no horizon
    edge)."""
    rows, cols = input_size(*bgr.shape[:2])
    small = cv2.resize(bgr, (cols, rows), interpolation=cv2.INTER_AREA)
    rgb = small[:, :, ::-1].astype(np.float32)
    return np.ascontiguousarray(((rgb - 127.0) / 128.0).transpose(2, 0, 1)[None])


def sky_share_of_cells(shape: tuple[int, int], sky: np.ndarray | None) -> np.ndarray:
    """(rows / 16, cols / 16) share of each feature cell's input pixels that is sky, for an input of ``shape``
    (rows, cols) and the analysed part's sky mask ((H, W) bool; None: all sky)."""
    rows, cols = shape
    if sky is None:
        return np.ones((rows // STRIDE, cols // STRIDE))
    m = cv2.resize(sky.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
    return m.reshape(rows // STRIDE, STRIDE, cols // STRIDE, STRIDE).mean(axis=(1, 3))


def tile_pool_weights(rows: int, cols: int, sky_cells: np.ndarray) -> np.ndarray:
    """(rows * cols, Hf * Wf) weights, each row summing to 1 (or 0 for a tile with no sky): a tile's share of
    each feature cell's input area times the cell's sky share.  Tiles are an even rows x cols grid over the
    input."""
    hf, wf = sky_cells.shape
    th, tw = hf * STRIDE / rows, wf * STRIDE / cols

    def overlap(n_cells: int, n_tiles: int, tile: float) -> np.ndarray:
        lo = np.arange(n_cells)[None, :] * STRIDE
        t0 = np.arange(n_tiles)[:, None] * tile
        return np.clip(np.minimum(lo + STRIDE, t0 + tile) - np.maximum(lo, t0), 0, None) / STRIDE

    oy, ox = overlap(hf, rows, th), overlap(wf, cols, tw)           # (rows, hf), (cols, wf)
    w = (oy[:, None, :, None] * ox[None, :, None, :]) * sky_cells[None, None]
    w = w.reshape(rows * cols, hf * wf)
    total = w.sum(axis=1, keepdims=True)
    return np.divide(w, total, out=np.zeros_like(w), where=total > 1e-9)


class Backbone:
    """``features(tensor) -> (C, Hf, Wf)``; one thread (the aircraft's detector runs in one executor worker)."""

    def __init__(self, path: Path, sha256: str | None = None, threads: int = 1) -> None:
        if not path.is_file():
            raise ModelError(f"{path}: backbone file not found")
        data = path.read_bytes()
        if sha256 and hashlib.sha256(data).hexdigest() != sha256:
            raise ModelError(f"{path}: backbone file differs from the one the head was trained on (sha256)")
        self.path = path
        try:
            import onnxruntime as ort
        except ImportError:
            ort = None
        if ort is not None:
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
            opts.log_severity_level = 3
            self._session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
            self.runtime = f"onnxruntime {ort.__version__}"
            self._net = None
        else:
            self._session = None
            try:
                self._net = cv2.dnn.readNetFromONNX(str(path))
            except cv2.error as exc:
                raise ModelError(f"{path}: OpenCV cannot read the backbone: {exc}") from None
            self.runtime = f"opencv-dnn {cv2.__version__}"

    def features(self, tensor: np.ndarray) -> np.ndarray:
        if self._session is not None:
            out = self._session.run(None, {"image": tensor})[0]
        else:
            self._net.setInput(tensor)
            out = self._net.forward()
        return out[0]
