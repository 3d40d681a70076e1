"""The Canny + Hough detector on synthetic skies, input handling and smoothing."""

import numpy as np
import pytest

from soarguide.detector import FrameError, create_detector
from soarguide.detector.canny_hough import _as_array
from soarguide.detector.overlay import draw_overlay
from soarguide.settings import DetectorSettings, load_settings
from soarguide.sim.render import CloudSprite, render_sky, sample_scenes


PAPER = DetectorSettings(method="canny_hough")   # these tests are about the paper's method


@pytest.fixture
def still():
    return create_detector(PAPER, smoothing=False)


def test_cumulus_quadrants_are_flagged_and_clear_sky_is_not(still):
    scenes = sample_scenes()
    cu = still.detect(scenes["cumulus"])
    # Clouds drawn at (230, 120) and (700, 250) px: quadrants (0, 0) and (1, 2).
    assert cu.cumuliform[0, 0] and cu.cumuliform[1, 2]
    assert cu.cumuliform.sum() == 2
    assert not still.detect(scenes["clear"]).cumuliform.any()


def test_a_thin_veil_does_not_trigger(still):
    assert not still.detect(sample_scenes()["veil"]).cumuliform.any()


def test_a_dark_shaded_cumulus_fails_the_papers_colour_test(still):
    dark = render_sky(1024, 576, [CloudSprite(640, 80, 110, brightness=0.4)], seed=4)
    assert not still.detect(dark).cumuliform.any()
    relaxed = create_detector(load_settings(None, ["detector.method=canny_hough", "detector.colour.min_channel=40"]).detector, smoothing=False)
    assert relaxed.detect(dark).cumuliform[0, 2]


def test_clouds_in_the_excluded_row_do_not_count(still):
    low = render_sky(1024, 576, [CloudSprite(500, 500, 100)], seed=5, horizon_frac=1.0)
    r = still.detect(low)
    assert r.excluded[3].all()
    assert r.score[3].sum() == 0 and not r.cumuliform[3].any()


def test_counts_are_fractional(still):
    r = still.detect(sample_scenes()["cumulus"])
    values = np.concatenate([r.lines.ravel(), r.circles.ravel()])
    assert np.any(np.abs(values - np.round(values)) > 1e-6)


def test_json_shape(still):
    out = still.detect(sample_scenes()["cumulus"]).to_json("x.jpg")
    assert (out["width"], out["height"]) == (1024, 576)
    assert len(out["quadrants"]) == 16
    q = out["quadrants"][0]
    assert set(q) == {"row", "col", "lines", "circles", "score", "cumuliform", "excluded"}
    assert q["score"] == pytest.approx(q["lines"] + q["circles"], abs=1e-3)
    assert sum(q["excluded"] for q in out["quadrants"]) == 4


def test_input_is_resized_to_1024_wide_and_a_crop_is_padded(still):
    img = sample_scenes(2048, 1152)["cumulus"]
    r = still.detect(img)
    assert (r.width, r.height) == (1024, 576)
    crop = sample_scenes()["cumulus"][:432]
    rc = still.detect(crop)
    assert (rc.width, rc.height) == (1024, 576)
    np.testing.assert_allclose(rc.score[:3], still.detect(sample_scenes()["cumulus"]).score[:3], atol=1e-9)


def test_grayscale_and_bgra_are_accepted(still):
    img = sample_scenes()["cumulus"]
    gray = img.mean(axis=2).astype(np.uint8)
    assert still.detect(gray).width == 1024
    bgra = np.concatenate([img, np.full(img.shape[:2] + (1,), 255, np.uint8)], axis=2)
    np.testing.assert_allclose(still.detect(bgra).score, still.detect(img).score)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((0, 0, 3), np.uint8), "empty image"),
    (np.zeros((100, 100, 3), np.float32), "dtype uint8"),
    (np.zeros((100, 100, 2), np.uint8), "shape"),
    (np.zeros((20, 4000, 3), np.uint8), "too short"),
    (np.zeros((12, 12, 3), np.uint8), "too small"),
    ("not an image", "numpy image array"),
])
def test_bad_input_is_rejected_clearly(still, bad, message):
    with pytest.raises(FrameError, match=message):
        still.detect(bad)


def test_opencv_4_and_5_hough_shapes_are_both_supported():
    four = np.arange(8, dtype=np.int32).reshape(2, 1, 4)
    five = np.arange(8, dtype=np.int32).reshape(2, 4)
    assert _as_array(four, 4).shape == _as_array(five, 4).shape == (2, 4)
    assert _as_array(None, 3).shape == (0, 3)


def test_smoothing_builds_up_over_video_frames_and_resets():
    det = create_detector(PAPER)
    img = sample_scenes()["cumulus"]
    raw = create_detector(PAPER, smoothing=False).detect(img).score[0, 0]
    first = det.detect(img).score[0, 0]
    for _ in range(30):
        last = det.detect(img).score[0, 0]
    assert first < last
    assert last == pytest.approx(raw, rel=0.05)
    det.reset()
    assert det.detect(img).score[0, 0] == pytest.approx(first)


def test_overlay_is_a_full_frame_image(still):
    r = still.detect(sample_scenes()["cumulus"][:432])
    over = draw_overlay(r)
    assert over.shape == (576, 1024, 3) and over.dtype == np.uint8
    # Accepted lines are drawn in pure red somewhere.
    assert np.any(np.all(over == (0, 0, 255), axis=2))


def test_real_frames_from_the_shared_data(shared_sky, still):
    import cv2
    frames = sorted((shared_sky / "frames").glob("*.jpg"))[::90]
    flagged = 0
    for path in frames:
        r = still.detect(cv2.imread(str(path)))
        assert (r.width, r.height) == (1024, 576)
        assert r.excluded[3].all() and not r.excluded[:3].any()
        flagged += int(r.cumuliform.sum())
    assert 0 < flagged < 12 * len(frames)


def test_adaptive_canny_thresholds_follow_the_frames_contrast():
    from soarguide.detector.canny_hough import canny_thresholds
    crisp = sample_scenes()["cumulus"]
    flat = (crisp.astype(np.float32) * 0.3 + 60).astype(np.uint8)   # the same sky at 30 % contrast
    assert canny_thresholds(crisp, 150.0, 300.0, 0.0) == (150.0, 300.0)   # off: the paper's fixed values
    lo_c, up_c = canny_thresholds(crisp, 150.0, 300.0, 99.0)
    lo_f, up_f = canny_thresholds(flat, 150.0, 300.0, 99.0)
    assert up_f < up_c and lo_c == pytest.approx(up_c / 2) and lo_f == pytest.approx(up_f / 2)
