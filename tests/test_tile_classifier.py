"""The learned tile classifier: features, model file, training without leaks, detector, fallback."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from soarguide.cli import main
from soarguide.detector import CannyHoughDetector, TileClassifierDetector, create_detector
from soarguide.detector.grid import Grid
from soarguide.detector.tile_features import BOUNDARY_LEVELS, FEATURE_NAMES, tile_features
from soarguide.detector.tile_model import ModelError, TileModel, load_model, transform
from soarguide.evaluation.datasets import LabelGrid, load_tile_dataset
from soarguide.evaluation.train import (C_GRID, COLOUR_FEATURES, DEFAULT_C, agreement_weights, collect,
                                        cross_validate, select_c, train)
from soarguide.settings import DetectorSettings, load_settings
from soarguide.sim.render import sample_scenes

from synthetic_dataset import make_tile_dataset

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "config" / "models" / "tile-classifier-drone-sky.json"            # colour only, the default
WITH_COUNTS = REPO / "config" / "models" / "tile-classifier-drone-sky-counts.json"
N_BOUNDARY = len(BOUNDARY_LEVELS)
GRID = Grid(1024, 576, 4, 4, 1)


def _sky(h: int = 432, w: int = 1024, bgr=(200, 140, 90)) -> np.ndarray:
    """A uniform blue sky, (h, w, 3) uint8 BGR (nbr about 0.38)."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = bgr
    return img


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return make_tile_dataset(tmp_path_factory.mktemp("tiny-clf"), videos=3, frames_per_video=4)


@pytest.fixture(scope="module")
def tiny_table(tiny):
    ds = load_tile_dataset(tiny, LabelGrid(4, 4, 1))
    return ds, collect(ds, DetectorSettings(), workers=1)


# -- features ---------------------------------------------------------------

def test_boundary_is_found_where_white_cloud_meets_blue_sky_and_nowhere_else():
    img = _sky()
    img[150:280, 400:620] = (225, 235, 240)   # a white, slightly warm block straddling tiles (1, 1) and (1, 2)
    zeros = np.zeros((3, 4))
    f = tile_features(img, GRID, zeros, zeros)
    assert f.shape == (3, 4, len(FEATURE_NAMES))
    boundary = f[..., :N_BOUNDARY]
    assert (boundary[1, 1] > 0).all() and (boundary[1, 2] > 0).all()
    assert boundary[0, 0].max() == 0.0 and boundary[2, 3].max() == 0.0   # uniform sky: no boundary
    overcast = tile_features(_sky(bgr=(150, 150, 150)), GRID, zeros, zeros)
    assert overcast[..., :N_BOUNDARY].max() == 0.0                           # uniform grey: none either


def test_counts_and_elevation_are_passed_through():
    lines = np.arange(12, dtype=float).reshape(3, 4)
    circles = lines[::-1].copy()
    f = tile_features(_sky(), GRID, lines, circles)
    assert np.array_equal(f[..., FEATURE_NAMES.index("lines")], lines)
    assert np.array_equal(f[..., FEATURE_NAMES.index("circles")], circles)
    assert f[:, 0, FEATURE_NAMES.index("elevation_frac")].tolist() == pytest.approx([1 / 6, 1 / 2, 5 / 6])


def test_tile_means_match_a_direct_loop_on_an_uneven_grid():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (300, 700, 3), dtype=np.uint8)
    grid = Grid(700, 400, 4, 3, 1)   # 233.3 px columns, 100 px rows: uneven tile bounds after reduction
    zeros = np.zeros((3, 3))
    f = tile_features(img, grid, zeros, zeros, downsample=3)
    import cv2
    small = cv2.resize(img, (233, 100), interpolation=cv2.INTER_AREA).astype(np.float32)
    gray = cv2.cvtColor(small.astype(np.uint8), cv2.COLOR_BGR2GRAY).astype(np.float32)
    ys = np.rint(np.arange(4) * 100 / 3).astype(int)
    xs = np.rint(np.arange(4) * (700 / 3) * 233 / 700).astype(int)
    k = FEATURE_NAMES.index("gray_std")
    for r in range(3):
        for c in range(3):
            assert f[r, c, k] == pytest.approx(gray[ys[r]:ys[r + 1], xs[c]:xs[c + 1]].std(), rel=1e-3)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((10, 10), np.uint8), "expected (H, W, 3) uint8"),
    (np.zeros((10, 10, 3), np.float32), "expected (H, W, 3) uint8"),
])
def test_bad_feature_input_is_named(bad, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tile_features(bad, GRID, np.zeros((3, 4)), np.zeros((3, 4)))


# -- model file -------------------------------------------------------------

def _model(**kw) -> TileModel:
    n = len(FEATURE_NAMES)
    rng = np.random.default_rng(0)
    base = dict(features=list(FEATURE_NAMES), mean=rng.random(n), scale=rng.random(n) + 0.5,
                weights=rng.normal(size=n), bias=-0.3)
    return TileModel(**{**base, **kw})


def test_model_round_trips_and_is_a_logistic_regression(tmp_path):
    m = _model()
    path = tmp_path / "m.json"
    m.save(path)
    back = load_model(path)
    x = np.random.default_rng(1).random((5, len(FEATURE_NAMES))) * 10
    expected = 1 / (1 + np.exp(-(((np.log1p(x) - m.mean) / m.scale) @ m.weights + m.bias)))
    assert np.allclose(back.probability(x), expected)
    assert np.allclose(transform(x), np.log1p(x))


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(version=99), "model version 99"),
    (lambda d: d.update(format="other"), "not a soarguide tile-classifier model"),
    (lambda d: d.update(features=d["features"][:-1] + ["sky_magic"]), "feature list does not match"),
    (lambda d: d.update(features=d["features"][::-1]), "feature list does not match"),
    (lambda d: d.update(weights=d["weights"][:3]), "'weights' must be a list of"),
    (lambda d: d["scale"].__setitem__(0, 0.0), "'scale' must be positive"),
    (lambda d: d.update(threshold=1.5), "'threshold' must be a probability"),
    (lambda d: d.update(bias="x"), "'bias' must be a finite number"),
])
def test_incompatible_model_files_are_refused_naming_the_file(tmp_path, edit, message):
    doc = _model().to_json()
    edit(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc).replace("NaN", "0"))
    with pytest.raises(ModelError) as info:
        load_model(path)
    assert str(path) in str(info.value) and message in str(info.value)


def test_missing_and_corrupt_model_files_are_named(tmp_path):
    with pytest.raises(ModelError, match="model file not found"):
        load_model(tmp_path / "none.json")
    (tmp_path / "c.json").write_text("{not json")
    with pytest.raises(ModelError, match="c.json: not JSON"):
        load_model(tmp_path / "c.json")


def test_a_missing_model_falls_back_to_the_papers_method_with_a_warning(tmp_path, caplog):
    s = load_settings(None, [f"detector.classifier.model={tmp_path / 'gone.json'}"]).detector
    with caplog.at_level(logging.WARNING, logger="soarguide.detector"):
        det = create_detector(s, smoothing=False)
    assert isinstance(det, CannyHoughDetector) and det.name == "canny_hough"
    assert "gone.json" in det.fallback_reason and "gone.json" in caplog.text
    assert det.detect(sample_scenes()["cumulus"]).score.shape == (4, 4)   # and it still works


@pytest.mark.parametrize("path, uses_counts", [(SHIPPED, False), (WITH_COUNTS, True)])
def test_the_shipped_models_load_and_say_what_they_were_trained_on(path, uses_counts):
    m = load_model(path)
    assert m.uses_counts is uses_counts
    assert m.trained_on["tiles"] > 1000 and len(m.trained_on["videos"]) >= 10
    cv = m.cross_validation
    assert cv["protocol"] == "leave-one-video-out" and cv["pooled"]["ba"] > 0.85
    assert set(m.counts_settings) == {"preprocess", "canny", "circles", "lines", "colour"}


def test_a_colour_only_model_runs_no_canny_hough_and_one_with_counts_does():
    img = sample_scenes()["cumulus"]
    colour = create_detector(DetectorSettings()).detect(img)
    assert not colour.counts_used and len(colour.primitives.lines) == 0 and not colour.lines.any()
    counts = create_detector(load_settings(REPO / "config" / "classifier-with-counts.toml").detector).detect(img)
    assert counts.counts_used and len(counts.primitives.lines) > 0 and counts.lines.any()
    assert colour.cumuliform.any() and counts.cumuliform.any()


# -- detector ---------------------------------------------------------------

def test_default_detector_is_the_classifier_and_scores_are_probabilities():
    det = create_detector(DetectorSettings(), smoothing=False)
    assert isinstance(det, TileClassifierDetector)
    r = det.detect(sample_scenes()["cumulus"])
    assert ((0 <= r.score) & (r.score <= 1)).all() and (r.score[r.excluded] == 0).all()
    assert np.array_equal(r.cumuliform, (r.score > det.threshold) & ~r.excluded)
    # Evidence puts the model's threshold where the paper's count threshold is.
    assert np.allclose(r.evidence, r.score / det.threshold * 7.0)
    assert r.cumuliform.any() and not det.detect(sample_scenes()["clear"]).cumuliform.any()


def test_the_probability_threshold_can_be_overridden():
    lax = create_detector(load_settings(None, ["detector.classifier.probability_threshold=0.01"]).detector)
    strict = create_detector(load_settings(None, ["detector.classifier.probability_threshold=0.999"]).detector)
    img = sample_scenes()["cumulus"]
    assert lax.detect(img).cumuliform.sum() > strict.detect(img).cumuliform.sum()


# -- training ---------------------------------------------------------------

def test_agreement_weights():
    assert agreement_weights(np.array([0, 1, 2, 3, -1])).tolist() == pytest.approx([1, 1 / 3, 1 / 3, 1, 1])


def test_held_out_predictions_do_not_depend_on_the_held_out_labels(tiny_table):
    _, table = tiny_table
    first = cross_validate(table)
    held = table.video == "VID_0001"
    table.label[held] = ~table.label[held]       # change only that video's answers
    try:
        second = cross_validate(table)
    finally:
        table.label[held] = ~table.label[held]
    assert np.allclose(first.probability[held], second.probability[held])
    assert not np.allclose(first.probability[~held], second.probability[~held])


@pytest.mark.parametrize("features", [FEATURE_NAMES, COLOUR_FEATURES], ids=["with_counts", "colour_only"])
def test_training_path_and_running_detector_agree(tiny_table, tmp_path, features):
    ds, table = tiny_table
    model = train(ds, table, DetectorSettings(), "tiny", features=features)
    assert model.features == list(features)
    path = tmp_path / "model.json"
    model.save(path)
    det = create_detector(load_settings(None, [f"detector.classifier.model={path}"]).detector)
    assert isinstance(det, TileClassifierDetector)
    import cv2
    frame = ds.frames[0]
    r = det.detect(cv2.imread(str(frame.path)))
    rows = table.frame == frame.name
    for row, col, p in zip(table.row[rows], table.col[rows], model.probability(table.features[rows])):
        assert r.score[row, col] == pytest.approx(p, abs=1e-9)


def test_train_command_writes_a_model_that_eval_uses(tiny, tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["train", str(tiny), "--out", str(out), "--json", "--workers", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["protocol"] == "leave-one-video-out"
    assert set(summary["videos"]) == {"VID_0000", "VID_0001", "VID_0002"}
    assert load_model(out).trained_on["tiles"] == summary["tiles"] == 144
    assert main(["eval", str(tiny), "--json", "--workers", "1", "--set", f"detector.classifier.model={out}"]) == 0
    captured = capsys.readouterr()
    ev = json.loads(captured.out)
    assert ev["method"] == "tile_classifier" and ev["tiles"] == 144
    # Scored on its own training videos: the figure is called a fit, with the way to a held-out one.
    assert ev["held_out"] is False and ev["trained_on_videos_scored"] == ["VID_0000", "VID_0001", "VID_0002"]
    assert "these figures are a fit, not a held-out score" in captured.err and "--cv video" in captured.err
    assert main(["eval", str(tiny), "--json", "--workers", "1"]) == 0     # the shipped model never saw VID_*
    captured = capsys.readouterr()
    assert json.loads(captured.out)["held_out"] is True and "a fit" not in captured.err
    report = tmp_path / "report"
    assert main(["eval", str(tiny), "--cv", "video", "--json", "--workers", "1", "--out", str(report)]) == 0
    cv = json.loads(capsys.readouterr().out)
    assert cv["pooled"] == summary["pooled"]    # eval --cv runs the same procedure as train
    assert {"dark (<110)", "glare (>= 1 % saturated)", "no glare"} & set(cv["conditions"])
    text = (report / "report.md").read_text()
    assert "leave-one-video-out" in text and "By condition" in text
    assert (report / "threshold.png").stat().st_size > 0 and (report / "tiles.csv").exists()


def test_train_refuses_bad_input(tmp_path, capsys):
    assert main(["train", str(tmp_path / "nope"), "--out", str(tmp_path / "m.json")]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["train", str(tmp_path), "--out", str(tmp_path / "m.json"), "--c", "0"]) == 2
    assert not (tmp_path / "m.json").exists()


def test_leave_one_video_out_on_the_shared_labels(shared_sky):
    """A regression guard at the measured figure, not a claim: on the 1152 tiles first labelled the recipe
    scored 0.907 (worst video 0.79); on all 4116 tiles of the 11 videos it scores 0.899 with DJI_0040 at
    0.74.  The 0.90 / no-video-under-0.75 bar, on a protocol with every choice inside the folds, is the
    open detector issue; this only stops the recipe from getting worse."""
    ds = load_tile_dataset(shared_sky, LabelGrid(4, 4, 1))
    cv = cross_validate(collect(ds, DetectorSettings()), features=COLOUR_FEATURES)
    assert cv.pooled.ba >= 0.89
    assert min(c.ba for c in cv.videos.values() if c.ba is not None) >= 0.72
    assert set(cv.fold_c.values()) <= set(C_GRID)


def test_select_c_picks_from_the_grid_and_falls_back_on_too_few_videos(tiny_table):
    _, table = tiny_table
    w = agreement_weights(table.votes)
    assert select_c(table.features, table.label, table.video, w) in C_GRID
    two = table.video != "VID_0002"
    assert select_c(table.features[two], table.label[two], table.video[two], w[two]) == DEFAULT_C   # too few to nest


def test_models_are_found_by_name_or_path(tmp_path, monkeypatch):
    from soarguide.detector import resolve_model_path
    assert resolve_model_path("tile-classifier-drone-sky").resolve() == SHIPPED.resolve()
    assert resolve_model_path("config/models/tile-classifier-drone-sky.json").resolve() == SHIPPED.resolve()
    monkeypatch.chdir(tmp_path)   # a name is also looked up under the working directory first
    (tmp_path / "config" / "models").mkdir(parents=True)
    _model().save(tmp_path / "config" / "models" / "mine.json")
    assert resolve_model_path("mine") == Path("config/models/mine.json")
    assert "config/models/nothing.json" in str(resolve_model_path("nothing"))


def test_a_tiny_configured_frame_still_gives_finite_probabilities():
    det = create_detector(load_settings(None, ["detector.frame.width=64"]).detector, smoothing=False)
    r = det.detect(sample_scenes()["cumulus"])
    assert r.score.shape == (4, 4) and np.isfinite(r.score).all()
