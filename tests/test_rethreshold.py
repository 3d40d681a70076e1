"""Adapting a model to a new camera by its threshold, judged on videos the threshold was not chosen on."""

import json

import numpy as np
import pytest

from soarguide.cli import main
from soarguide.detector.tile_model import load_model
from soarguide.evaluation.rethreshold import best_threshold, leave_one_video_out
from synthetic_dataset import make_tile_dataset


def test_a_camera_that_shifts_every_probability_is_fixed_by_its_threshold():
    rng = np.random.default_rng(0)
    video = np.repeat(["A", "B", "C"], 40)
    label = np.tile(np.r_[np.ones(20), np.zeros(20)], 3).astype(int)
    prob = np.where(label == 1, rng.uniform(0.25, 0.4, 120), rng.uniform(0.02, 0.15, 120))  # all under 0.5
    result = leave_one_video_out(prob, label, video, 0.5)
    assert result.pooled_ba_shipped == pytest.approx(0.5)
    assert result.pooled_ba_adapted == pytest.approx(1.0) and result.to_dict()["better"] is True
    assert 0.15 <= result.threshold <= 0.25
    assert all(0.15 <= v["threshold_from_others"] <= 0.25 for v in result.videos.values())


def test_an_already_right_threshold_is_not_called_better():
    video = np.repeat(["A", "B"], 10)
    label = np.tile([1] * 5 + [0] * 5, 2)
    prob = np.where(label == 1, 0.9, 0.1)
    result = leave_one_video_out(prob, label, video, 0.5)
    assert result.pooled_ba_adapted == result.pooled_ba_shipped == 1.0 and not result.to_dict()["better"]
    assert best_threshold(prob, label) == 0.5       # among equal thresholds, the one nearest 0.5
    with pytest.raises(ValueError, match="two videos"):
        leave_one_video_out(prob[:10], label[:10], video[:10], 0.5)


def test_train_rethreshold_writes_an_adapted_model(tmp_path, capsys):
    data = make_tile_dataset(tmp_path / "cam")
    out = tmp_path / "adapted.json"
    assert main(["train", str(data), "--rethreshold", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    model = load_model(out)
    assert model.threshold == summary["threshold"]
    assert set(summary["videos"]) == {"VID_0000", "VID_0001", "VID_0002"} and isinstance(summary["better"], bool)
    assert json.loads(out.read_text())["adapted"]["labelled_videos"] == ["VID_0000", "VID_0001", "VID_0002"]
    # Scored on the videos its threshold was chosen on, eval calls the figure a fit.
    assert main(["eval", str(data), "--json", "--no-robustness", "--set", f"detector.classifier.model={out}"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["held_out"] is False and "a fit" in captured.err
    assert main(["train", str(data), "--rethreshold", "--out", str(out), "--set", "detector.method=canny_hough"]) == 2
