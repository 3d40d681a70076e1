"""Data set parsing, evaluation, grouped folds and calibration."""

import json

import numpy as np
import pytest

from soarguide.cli import main
from soarguide.detector import create_detector
from soarguide.evaluation.calibrate import calibrate, grouped_folds
from soarguide.evaluation.datasets import DatasetError, load_tile_dataset
from soarguide.evaluation.features import extract_features
from soarguide.settings import load_settings
from soarguide.sources import read_image
from synthetic_dataset import make_tile_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return make_tile_dataset(tmp_path_factory.mktemp("tiny"))


def _write(tmp_path, csv_text, frames=("a_1.jpg",)):
    (tmp_path / "frames").mkdir()
    for f in frames:
        (tmp_path / "frames" / f).write_bytes(b"")
    (tmp_path / "labels.csv").write_text(csv_text)
    return tmp_path


@pytest.mark.parametrize("text, message", [
    ("frame,row,label\na_1.jpg,0,1\n", "labels.csv:1: missing column(s) col"),
    ("frame,row,col,label\na_1.jpg,0,0,2\n", "labels.csv:2: label must be 0 or 1"),
    ("frame,row,col,label\na_1.jpg,0,0,1\na_1.jpg,0,1,0\na_1.jpg,0,0,0\n", "labels.csv:4: duplicate label"),
    ("frame,row,col,label\na_1.jpg,x,0,1\n", "labels.csv:2: row and col must be integers"),
    ("frame,row,col,label\nb_1.jpg,0,0,1\n", "missing frame(s): b_1.jpg"),
])
def test_malformed_labels_name_the_line(tmp_path, text, message):
    _write(tmp_path, text)
    with pytest.raises(DatasetError) as info:
        load_tile_dataset(tmp_path)
    assert message in str(info.value)


def test_frames_without_labels_are_ignored(tmp_path):
    ds = load_tile_dataset(_write(tmp_path, "frame,row,col,label\na_1.jpg,0,0,1\n", ("a_1.jpg", "a_2.jpg")))
    assert [f.name for f in ds.frames] == ["a_1.jpg"] and ds.unlabelled_frames == 1
    assert ds.frames[0].video == "a"


def test_cached_features_reproduce_the_detector_exactly(tiny):
    s = load_settings(None, ["detector.method=canny_hough"]).detector   # the cache mirrors the paper's pass
    path = sorted((tiny / "frames").iterdir())[0]
    feat = extract_features(path, s)
    lines, circles = feat.counts(s.colour)
    r = create_detector(s, smoothing=False).detect(read_image(path))
    np.testing.assert_allclose(lines, r.raw_lines, atol=1e-4)
    np.testing.assert_allclose(circles, r.raw_circles, atol=1e-4)


def test_eval_json_on_a_synthetic_dataset(tiny, capsys):
    assert main(["eval", str(tiny), "--json", "--workers", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    o = out["overall"]
    assert o["tp"] + o["tn"] + o["fp"] + o["fn"] == 3 * 4 * 12
    assert set(out["subsets"]) == {"VID_0000", "VID_0001", "VID_0002"}
    assert o["ba"] > 0.75  # the drawn cumulus are found, the veils are not
    for key in ("tpr", "tnr", "ppv", "npv", "acc", "ba", "f1"):
        assert key in o


def test_eval_writes_report_csv_and_plots(tiny, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["eval", str(tiny), "--out", str(out), "--subsets", "1-6,7-12"]) == 0
    report = (out / "report.md").read_text()
    assert "| 1-6 |" in report and "| 7-12 |" in report and "Table 7" in report
    assert (out / "tiles.csv").read_text().count("\n") == 1 + 144
    assert (out / "threshold.png").stat().st_size > 1000 and (out / "roc.png").stat().st_size > 1000


def test_misaligned_label_grid_is_refused(tiny, tmp_path, capsys):
    assert main(["eval", str(tiny), "--set", "detector.grid.cols=5"]) == 2
    assert "does not line up" in capsys.readouterr().err


def test_grouped_folds_never_split_a_video():
    groups = np.array(["a"] * 5 + ["b"] * 3 + ["c"] * 7 + ["d"] * 2)
    for n in (0, 2, 3):
        folds = grouped_folds(groups, n)
        covered = np.zeros(len(groups), int)
        for _, test in folds:
            covered += test
            for g in np.unique(groups):
                assert test[groups == g].all() or not test[groups == g].any()
        assert (covered == 1).all()
    assert len(grouped_folds(groups, 0)) == 4


def test_calibration_beats_a_bad_start(tiny):
    bad = load_settings(None, ["detector.canny.lower=2000", "detector.canny.upper=3000"]).detector
    ds = load_tile_dataset(tiny)
    result = calibrate(ds, bad, budget=3, seed=1, workers=1)
    assert result.cv_default.ba == pytest.approx(0.5)
    assert result.cv_best.ba > 0.7
    assert result.best.canny.upper < 2000


def test_calibrate_command_writes_a_usable_config(tiny, tmp_path, capsys):
    out = tmp_path / "cal.toml"
    assert main(["calibrate", str(tiny), "--out", str(out), "--budget", "2", "--workers", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["cv_ba_calibrated"] is not None
    text = out.read_text()
    assert text.startswith("# soarguide detector calibration") and "cross-validated BA" in text
    assert load_settings(out).detector.decision.threshold >= 0
    # It tunes the paper's method, so the file selects it even though the default detector is the classifier.
    assert load_settings(out).detector.method == "canny_hough"


def test_eval_on_the_shared_labels(shared_sky, capsys):
    assert main(["eval", str(shared_sky), "--json", "--set", "detector.method=canny_hough"]) == 0
    out = json.loads(capsys.readouterr().out)
    import csv
    with open(shared_sky / "labels.csv", newline="") as f:
        labelled = sum(1 for _ in csv.DictReader(f))
    assert out["tiles"] == labelled            # every labelled tile scored once (4116 since the labels grew)
    assert 0.6 < out["overall"]["ba"] < 0.9


def test_eval_cv_video_reports_every_held_out_video(tiny, capsys):
    assert main(["eval", str(tiny), "--cv", "video", "--json", "--workers", "1", "--set", "detector.method=canny_hough"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["protocol"] == "leave-one-video-out"
    assert set(out["videos"]) == {"VID_0000", "VID_0001", "VID_0002"}
    pooled = out["pooled"]
    assert pooled["tp"] + pooled["tn"] + pooled["fp"] + pooled["fn"] == 144
    assert all("threshold" in v["tuned_on_others"] for v in out["videos"].values())


def test_class_folders_give_the_papers_table_8(tmp_path, capsys):
    import cv2
    from soarguide.sim.render import sample_scenes
    scenes = sample_scenes()
    for cls, names in {"clear-sky": ["clear"], "thick-white": ["cumulus"], "veil": ["veil"]}.items():
        (tmp_path / cls).mkdir()
        for name in names:
            cv2.imwrite(str(tmp_path / cls / f"{name}.png"), scenes[name])
    (tmp_path / "veil" / "broken.png").write_bytes(b"nope")
    assert main(["eval", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["classes"]
    table8 = lambda c: {k: c[k] for k in ("cumuliform", "non_cumuliform", "skipped")}  # noqa: E731
    assert table8(out["clear-sky"]) == {"cumuliform": 0, "non_cumuliform": 1, "skipped": 0}
    assert out["thick-white"]["cumuliform"] == 1
    assert table8(out["veil"]) == {"cumuliform": 0, "non_cumuliform": 1, "skipped": 1}


def test_photo_level_auc_and_rule_on_class_folders(tmp_path, capsys):
    """Cumulus photos against clear and veiled ones: per-class shares, AUC, the fixed rule's BA, plots;
    a listed near-duplicate is scored once."""
    import cv2
    from soarguide.sim.render import sample_scenes
    scenes = sample_scenes()
    for cls, name in {"Cu": "cumulus", "Ci": "veil", "Clear": "clear"}.items():
        (tmp_path / cls).mkdir()
        for k in range(3):
            img = cv2.flip(scenes[name], 1) if k % 2 else scenes[name]
            cv2.imwrite(str(tmp_path / cls / f"{name}{k}.png"), img)
    (tmp_path / "near_duplicates.tsv").write_text("path_a\tpath_b\tdhash256_distance\nCu/cumulus0.png\tCu/cumulus2.png\t0\n")
    out_dir = tmp_path / "report"
    assert main(["eval", str(tmp_path), "--json", "--cumuliform", "Cu", "--out", str(out_dir)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["cumuliform"] == ["Cu"] and doc["not_cumuliform"] == ["Ci", "Clear"]
    assert doc["classes"]["Cu"]["photos"] == 2 and doc["near_duplicates_skipped"] == 1
    assert doc["classes"]["Cu"]["mean_share_flagged"] > doc["classes"]["Clear"]["mean_share_flagged"]
    assert doc["auc"] == 1.0 and doc["ba"] == 1.0
    assert (out_dir / "photo_roc.png").stat().st_size > 0 and (out_dir / "photo_classes.png").stat().st_size > 0


def test_auc_counts_ties_as_one_half():
    from soarguide.evaluation.photos import auc
    assert auc([0.9, 0.8], [0.1, 0.2]) == 1.0
    assert auc([0.1], [0.9]) == 0.0
    assert auc([0.5, 0.5], [0.5]) == 0.5
    assert auc([0.6, 0.4], [0.5]) == 0.5
    assert auc([], [0.5]) is None


def test_cost_bounded_calibration_drops_expensive_settings(tiny):
    from soarguide.evaluation.calibrate import frame_cost_ms
    ds = load_tile_dataset(tiny)
    start = load_settings().detector
    assert frame_cost_ms(ds, start) > 0
    unbounded = calibrate(ds, start, budget=4, seed=2, workers=1)
    bounded = calibrate(ds, start, budget=4, seed=2, workers=1, max_cost_ratio=0.01)
    assert unbounded.evaluated == 4 and bounded.evaluated == 1  # nothing is 100x cheaper than the start


def test_eval_prints_the_camera_robustness_check(tiny, capsys):
    assert main(["eval", str(tiny), "--json", "--workers", "1"]) == 0
    rob = json.loads(capsys.readouterr().out)["robustness"]
    from soarguide.evaluation.robustness import CAMERA_TRANSFORMS
    assert set(rob["per_transform"]) == set(CAMERA_TRANSFORMS) and rob["tiles"] == 144
    assert 0.0 <= rob["flip_share"] <= 1.0 and rob["worst"]["transform"] in CAMERA_TRANSFORMS


def test_flip_share_counts_only_what_changed():
    from soarguide.evaluation.robustness import flip_shares

    class Result:
        def __init__(self, flag):
            self.cumuliform = np.array([[flag, False], [False, False]])
            self.excluded = np.array([[False, False], [True, True]])
    bright = lambda img: Result(bool(img.mean() > 100))          # noqa: E731  flips with exposure only
    img = np.full((8, 8, 3), 110, np.uint8)
    r = flip_shares(bright, [img])
    assert r.tiles == 2
    assert r.per_transform["under-exposed (0.7x)"] == 0.5 and r.per_transform["blur 1.5 px"] == 0.0
