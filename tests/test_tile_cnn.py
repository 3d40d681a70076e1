"""The tile CNN's numpy inference: exact layers, input normalisation that cancels camera gains, model checks."""

import json

import cv2
import numpy as np
import pytest

from soarguide.detector import ModelError, create_detector
from soarguide.detector.canny_hough import prepare_frame
from soarguide.detector.tile_cnn import (TILE_H, TILE_W, TileCnn, conv3x3_relu, frame_tiles, max_pool2,
                                         self_check_input)
from soarguide.settings import load_settings


def naive_conv3x3_relu(x, kernel, bias):
    """Direct definition: (N, H, W, C) input, (O, C, 3, 3) kernel, zero padding 1."""
    n, h, w, c = x.shape
    p = np.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    out = np.zeros((n, h, w, kernel.shape[0]))
    for o in range(kernel.shape[0]):
        for dy in range(3):
            for dx in range(3):
                out[..., o] += np.einsum("nhwc,c->nhw", p[:, dy:dy + h, dx:dx + w, :], kernel[o, :, dy, dx])
        out[..., o] += bias[o]
    return np.maximum(out, 0)


def test_convolution_matches_its_definition():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(2, 6, 7, 3)).astype(np.float32)
    kernel = rng.normal(size=(4, 3, 3, 3)).astype(np.float32)
    bias = rng.normal(size=4).astype(np.float32)
    got = conv3x3_relu(x, kernel.reshape(4, -1).T, bias)
    np.testing.assert_allclose(got, naive_conv3x3_relu(x, kernel, bias), atol=1e-5)
    pooled = max_pool2(got)
    assert pooled.shape == (2, 3, 3, 4) and pooled[0, 0, 0, 0] == got[0, :2, :2, 0].max()


def _sky(samples_dir):
    img = cv2.imread(str(samples_dir / "cumulus.jpg"))
    return (img.astype(np.float32) * 0.8).astype(np.uint8)      # nothing saturated, so gains do not clip


def test_white_balance_exposure_and_gamma_cancel_in_the_input(samples_dir):
    settings = load_settings().detector
    img = _sky(samples_dir)
    bgr, grid, h = prepare_frame(img, settings)
    base = frame_tiles(bgr[:h], grid)
    assert base.shape == (grid.analysed_rows * grid.cols, TILE_H, TILE_W, 3)
    warm = np.clip(bgr.astype(np.float32) * [0.85, 1.0, 1.1], 0, 255).astype(np.uint8)
    gamma = (255.0 * (bgr / 255.0) ** 1.25).astype(np.uint8)
    for other in (warm, gamma):
        diff = np.abs(frame_tiles(other[:h], grid) - base)
        assert np.median(diff) < 0.05, np.median(diff)     # rounding to uint8 and log1p's +1 only
    assert np.abs(frame_tiles(cv2.flip(bgr, 1)[:h], grid) - base).mean() > 0.2   # it does see the content


def _tiny_model():
    rng = np.random.default_rng(2)
    convs = [(rng.normal(0, 0.3, (3 * 9, 4)).astype(np.float32), np.zeros(4, np.float32)),
             (rng.normal(0, 0.3, (4 * 9, 4)).astype(np.float32), np.zeros(4, np.float32)),
             (rng.normal(0, 0.3, (4 * 9, 4)).astype(np.float32), np.zeros(4, np.float32))]
    model = TileCnn(convs, rng.normal(size=8).astype(np.float32), 0.1)
    return model, model.logits(self_check_input()).tolist()


def test_a_model_file_must_reproduce_its_self_check(tmp_path):
    model, check = _tiny_model()
    doc = model.to_doc(check)
    assert TileCnn.from_doc(doc).fc_b == pytest.approx(0.1)
    doc["convs"][1]["w"][0][0] += 1.0                       # a corrupted weight
    with pytest.raises(ModelError, match="self-check"):
        TileCnn.from_doc(doc, "bad.json")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    det = create_detector(load_settings(None, ["detector.method=tile_cnn",
                                               f"detector.classifier.cnn_model={str(path)!r}"]).detector)
    assert det.name == "canny_hough" and "self-check" in det.fallback_reason


def test_a_context_model_judges_a_tile_beside_its_frame_and_keeps_its_file_check():
    model, _ = _tiny_model()                                    # 4 channels: an 8-wide tile descriptor
    rng = np.random.default_rng(3)
    frame = rng.normal(size=(12, TILE_H, TILE_W, 3)).astype(np.float32)
    other = frame.copy()
    other[1:] = rng.normal(size=(11, TILE_H, TILE_W, 3))        # the same tile 0, another sky around it
    assert model.logits(frame)[0] == pytest.approx(model.logits(other)[0], abs=1e-5)
    model.context = True
    model.hidden = (rng.normal(0, 0.3, (16, 5)).astype(np.float32), rng.normal(0, 0.1, 5).astype(np.float32))
    model.fc_w = rng.normal(size=5).astype(np.float32)
    assert model.logits(frame)[0] != pytest.approx(model.logits(other)[0], abs=1e-4)
    doc = json.loads(json.dumps(model.to_doc(model.logits(self_check_input()).tolist())))
    again = TileCnn.from_doc(doc)
    assert again.context and again.hidden[0].shape == (16, 5)
    np.testing.assert_allclose(again.logits(frame), model.logits(frame), atol=1e-5)
    doc["hidden"]["b"] = [b + 1.0 for b in doc["hidden"]["b"]]    # the check catches a changed layer
    with pytest.raises(ModelError, match="self-check"):
        TileCnn.from_doc(doc)


def test_the_detector_scores_every_analysed_tile(samples_dir, tmp_path):
    model, check = _tiny_model()
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model.to_doc(check)))
    det = create_detector(load_settings(None, ["detector.method=tile_cnn",
                                               f"detector.classifier.cnn_model={str(path)!r}"]).detector)
    r = det.detect(cv2.imread(str(samples_dir / "cumulus.jpg")))
    assert det.name == "tile_cnn" and r.score.shape == (4, 4)
    assert np.all(r.score[3] == 0) and np.all((r.score[:3] > 0) & (r.score[:3] < 1))
    assert not r.cumuliform[3].any()


def test_the_shipped_cnn_loads_and_passes_its_self_check():
    from soarguide.detector import load_cnn, resolve_model_path
    model = load_cnn(resolve_model_path(load_settings().detector.classifier.cnn_model))
    assert model.trained_on["frozen_videos"] == ["DJI_0040", "DJI_0277"]
    assert not set(model.trained_on["videos"]) & set(model.trained_on["frozen_videos"])
    assert {"selection", "frozen"} <= set(model.cross_validation)
    assert model.context and model.trained_on["bag_top_k"] == 3      # the recipe docs/evaluation.md describes


def test_the_shipped_cnn_holds_on_the_frozen_ccsn_photos(shared_ccsn, capsys, monkeypatch):
    """Regression guard on photos of many cameras that no recipe was chosen on (measured: AUC 0.872, rule BA
    0.809 with `soarguide eval ../shared/datasets/ccsn --config config/tile-cnn.toml`)."""
    from soarguide.cli import main
    from conftest import REPO
    monkeypatch.chdir(REPO)      # the model's provenance names the folder as given to `soarguide train` there
    assert main(["eval", str(shared_ccsn), "--json", "--set", "detector.method=tile_cnn"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["held_out"] is False                                  # it trained on the rest of the folder
    assert doc["frozen"]["auc"] >= 0.85 and doc["frozen"]["ba"] >= 0.78, doc["frozen"]


def test_camera_transforms_flip_few_cnn_decisions_on_the_shared_frames(shared_sky):
    """Issue 14's bar: under 5 % of tile decisions flip under camera-like transforms (measured 2.4 % on all
    labelled frames)."""
    from soarguide.evaluation.robustness import flip_shares
    det = create_detector(load_settings(None, ["detector.method=tile_cnn"]).detector)
    assert det.name == "tile_cnn"
    from soarguide.evaluation.datasets import LabelGrid, load_tile_dataset
    # Labelled frames only: the other videos' frames are an independent check nothing here may look at.
    frames = load_tile_dataset(shared_sky, LabelGrid(4, 4, 1)).frames[::4]
    r = flip_shares(det.detect, [cv2.imread(str(f.path)) for f in frames])
    assert r.overall < 0.05, r.to_dict()
    assert max(r.per_transform.values()) < 0.12, r.to_dict()   # no single camera change breaks it (worst 7.0 %)


def test_eval_on_the_photos_a_cnn_was_trained_on_is_called_a_fit(tmp_path, capsys):
    from soarguide.cli import main
    from soarguide.sim.render import sample_scenes
    root = tmp_path / "photos"
    for cls, name in (("Cu", "cumulus"), ("Ci", "veil")):
        (root / cls).mkdir(parents=True)
        for k in range(3):
            cv2.imwrite(str(root / cls / f"{cls}-{k}.jpg"), sample_scenes()[name])
    model, check = _tiny_model()
    model.trained_on = {"ccsn_dataset": str(root)}
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model.to_doc(check)))
    args = ["eval", str(root), "--json", "--set", "detector.method=tile_cnn",
            "--set", f"detector.classifier.cnn_model={str(path)!r}"]
    assert main(args) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["held_out"] is False and "frozen" in doc and "a fit" in captured.err
    model.trained_on = {"ccsn_dataset": str(tmp_path / "elsewhere")}
    path.write_text(json.dumps(model.to_doc(check)))
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["held_out"] is True


def test_eval_scores_the_videos_a_cnn_was_frozen_out_of_on_their_own(tmp_path, capsys):
    from soarguide.cli import main
    from synthetic_dataset import make_tile_dataset
    data = make_tile_dataset(tmp_path / "drone")
    model, check = _tiny_model()
    model.trained_on = {"videos": ["VID_0000", "VID_0001"], "frozen_videos": ["VID_0002"]}
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model.to_doc(check)))
    args = ["eval", str(data), "--json", "--no-robustness", "--set", "detector.method=tile_cnn",
            "--set", f"detector.classifier.cnn_model={str(path)!r}"]
    assert main(args) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["held_out"] is False and doc["frozen"]["videos"] == ["VID_0002"]
    assert doc["frozen"] == {"videos": ["VID_0002"], **doc["subsets"]["VID_0002"]}   # that video's own figures
    assert "frozen out of (VID_0002) alone" in captured.err
