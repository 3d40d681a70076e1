"""The pretrained-feature detector: the shipped ONNX backbone and head, their checks, the sky-weighted pooling,
and (with the shared data) the model file's frozen figures reproduced by this runtime."""

from __future__ import annotations

import builtins
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from soarguide.detector import ModelError, create_detector, load_pretrained_model, resolve_model_path
from soarguide.detector.backbone import input_size, sky_share_of_cells, tile_pool_weights
from soarguide.detector.pretrained import PretrainedDetector, frame_probabilities, self_check_frame
from soarguide.settings import DetectorSettings

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "datasets"
MODEL = resolve_model_path("pretrained-lite0")


def _pretrained() -> PretrainedDetector:
    det = create_detector(DetectorSettings(method="pretrained"), smoothing=False)
    assert isinstance(det, PretrainedDetector), getattr(det, "fallback_reason", "")
    return det


def test_the_shipped_model_loads_and_passes_its_self_check():
    det = _pretrained()
    assert det.model.backbone.runtime.startswith("onnxruntime")
    assert det.model.head.backbone == "efficientnet-lite0-block10.onnx"
    assert (MODEL.parent / "LICENSE-efficientnet-lite0").is_file()
    r = det.detect(cv2.imread(str(REPO / "soarguide" / "data" / "samples" / "cumulus.jpg")))
    assert r.cumuliform.any() and not r.cumuliform[3].any()        # the ground row is never flagged


def _copy_model(tmp_path: Path) -> Path:
    for name in (MODEL.name, "efficientnet-lite0-block10.onnx"):
        shutil.copyfile(MODEL.parent / name, tmp_path / name)
    return tmp_path / MODEL.name


def test_a_head_whose_self_check_fails_is_refused_and_the_app_falls_back(tmp_path):
    path = _copy_model(tmp_path)
    doc = json.loads(path.read_text())
    doc["self_check"]["probabilities"][0] = 1.0 - doc["self_check"]["probabilities"][0]
    path.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="self-check"):
        load_pretrained_model(path)
    s = DetectorSettings(method="pretrained")
    s = type(s)(**{**s.__dict__, "classifier": type(s.classifier)(**{**s.classifier.__dict__,
                                                                    "pretrained_model": str(path)})})
    det = create_detector(s)
    assert det.name == "canny_hough" and "self-check" in det.fallback_reason


def test_a_backbone_that_is_not_the_one_trained_on_is_refused(tmp_path):
    path = _copy_model(tmp_path)
    onnx = tmp_path / "efficientnet-lite0-block10.onnx"
    onnx.write_bytes(onnx.read_bytes() + b"\0")
    with pytest.raises(ModelError, match="sha256"):
        load_pretrained_model(path)


def test_opencv_runs_the_backbone_when_onnxruntime_is_missing(monkeypatch):
    """Where onnxruntime is not installed, OpenCV's ONNX reader gives the same scores (the self-check passes)."""
    real_import = builtins.__import__

    def no_onnxruntime(name, *args, **kwargs):
        if name == "onnxruntime":
            raise ImportError("no onnxruntime here")
        return real_import(name, *args, **kwargs)

    expected = frame_probabilities(_pretrained().model, self_check_frame()[:432], 3, 4)[0]
    monkeypatch.setattr(builtins, "__import__", no_onnxruntime)
    model = load_pretrained_model(MODEL)
    assert model.backbone.runtime.startswith("opencv-dnn")
    got = frame_probabilities(model, self_check_frame()[:432], 3, 4)[0]
    assert np.allclose(got, expected, atol=0.01)


def test_input_size_keeps_the_aspect_in_multiples_of_16():
    assert input_size(432, 1024) == (224, 512)          # a 16:9 frame's analysed part
    assert input_size(768, 1024) == (384, 512)          # a square photo's
    assert all(v % 16 == 0 for v in input_size(333, 1024))


def test_pooling_weights_sum_to_one_and_skip_the_ground():
    full = tile_pool_weights(3, 4, sky_share_of_cells((224, 512), None))
    assert full.shape == (12, 14 * 32) and np.allclose(full.sum(axis=1), 1.0)
    sky = np.ones((432, 1024), bool)
    sky[300:, 512:] = False                               # ground in the lower right
    cells = sky_share_of_cells((224, 512), sky)
    w = tile_pool_weights(3, 4, cells).reshape(12, 14, 32)
    assert np.allclose(w.sum(axis=(1, 2)), 1.0)
    ground_cells = cells < 1e-6
    assert w[:, ground_cells].sum() == 0.0                # no ground cell feeds any tile


def test_a_ground_wedge_is_not_analysed_with_the_pose(tmp_path):
    """`soarguide detect --roll/--pitch` tries the horizon on a still: the clear banked sky over the tilted
    ground edge gives 3 quadrants with the level-flight rule alone, none with the pose."""
    from soarguide.sim.camera import SimCamera
    from soarguide.sim.world import World
    img = SimCamera(World((0.0, 10000.0), 1000.0)).render(0.0, 0.0, 300.0, 0.0, pitch_deg=2.0, roll_deg=30.0,
                                                          frame_seed=1)
    still = tmp_path / "banked.png"
    cv2.imwrite(str(still), img)
    cmd = [sys.executable, "-m", "soarguide", "detect", "--json", str(still)]
    level = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    posed = json.loads(subprocess.run(cmd + ["--roll", "30", "--pitch", "2"], capture_output=True, text=True,
                                      check=True).stdout)
    flagged = lambda d: sum(q["cumuliform"] for q in d["quadrants"])  # noqa: E731
    assert flagged(level) > 0 and flagged(posed) == 0
    bad = subprocess.run(cmd + ["--roll", "120"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--roll" in bad.stderr


@pytest.mark.skipif(not (SHARED / "drone-sky").is_dir(), reason="needs ../shared/datasets/drone-sky")
def test_the_runtime_reproduces_the_model_files_frozen_video_figures():
    """The shipped detector, run frame by frame as the aircraft runs it, gives the frozen videos' BA that the
    training run recorded in the model file (a frozen figure: neither video was trained on or chosen on)."""
    from soarguide.evaluation.datasets import load_tile_dataset
    from soarguide.evaluation.rethreshold import balanced_accuracy
    det = _pretrained()
    recorded = det.model.head.figures["frozen"]["drone"]
    frozen = set(det.model.trained_on["frozen_videos"])
    ds = load_tile_dataset(SHARED / "drone-sky")
    y, p = [], []
    for f in ds.frames:
        if f.video in frozen:
            r = det.detect(cv2.imread(str(f.path)))
            keep = f.labels >= 0
            y.append(f.labels[keep])
            p.append(r.score[:3][keep])
    y, p = np.concatenate(y), np.concatenate(p)
    assert balanced_accuracy(p, y, det.threshold) == pytest.approx(recorded["ba"], abs=0.005)
    assert recorded["ba"] > 0.5



def test_the_held_out_scores_become_the_simulations_perception():
    """``soarguide train --model pretrained --score-distributions``: the drone originals' held-out probabilities,
    in the sky map's unit (the threshold maps to 7 primitive-equivalents), one entry per labelled tile, and
    the frame-to-frame correlation taken within each video; augmented copies and photos are left out."""
    from soarguide.evaluation import backbone_train as bt
    rng = np.random.default_rng(0)
    n_frames, tiles = 8, 12
    video = np.array(["a"] * n_frames + ["b"] * n_frames + ["a"] * 2 + ["p"])
    copy = np.array([0] * (2 * n_frames) + [1, 1] + [0])
    domain = np.array(["drone"] * (2 * n_frames + 2) + ["ccsn"])
    label = (rng.random((len(video), tiles)) < 0.4).astype(np.int8)
    label[0, 0] = -1                                      # an unlabelled tile
    label[-1] = -1
    u = bt.Units(np.zeros((len(video), tiles, 1), np.float32), np.ones((len(video), tiles)), label,
                 np.ones((len(video), tiles)), domain, video, np.array([""] * len(video)),
                 np.zeros(len(video), bool), np.zeros(len(video), bool), copy)
    persistent = rng.random(tiles)                       # each tile keeps its look from frame to frame
    prob = np.clip(0.35 * label + 0.5 * persistent[None, :] + 0.02 * rng.standard_normal(label.shape), 0, 1)
    d = bt.drone_score_distribution(u, prob, 0.5, 4, "drone-sky")
    originals = label[: 2 * n_frames]
    assert d["cumuliform"]["tiles"] == int((originals == 1).sum())
    assert d["other"]["tiles"] == int((originals == 0).sum())
    assert d["threshold_evidence"] == pytest.approx(7.0)
    assert max(d["cumuliform"]["quantiles"]) == pytest.approx(prob[: 2 * n_frames][originals == 1].max() / 0.5 * 7, abs=1e-3)
    assert d["held_out"] is True and d["method"] == "pretrained"
    assert d["frame_to_frame_rank_correlation"] > 0.8
