"""The cloud-pixel test, with explicit BGR channel order."""

import numpy as np

from soarguide.detector.colour import is_cloud_bgr, sample_bgr, sample_points


def test_white_grey_is_cloud_and_blue_sky_is_not():
    bgr = np.array([[250, 250, 250], [170, 160, 150], [230, 150, 90], [60, 60, 60]], dtype=np.uint8)
    assert is_cloud_bgr(bgr, 120, 0.6).tolist() == [True, True, False, False]


def test_channel_order_is_bgr():
    # Red 130 / blue 230 = 0.57 fails; swapping the channels (red 230) passes.
    assert not is_cloud_bgr(np.array([230, 200, 130], dtype=np.uint8), 120, 0.6)
    assert is_cloud_bgr(np.array([130, 200, 230], dtype=np.uint8), 120, 0.6)


def test_thresholds_are_strict():
    assert not is_cloud_bgr(np.array([120, 200, 200], dtype=np.uint8), 120, 0.6)
    assert is_cloud_bgr(np.array([121, 200, 200], dtype=np.uint8), 120, 0.6)


def test_sample_points_by_mode():
    lines = np.array([[0, 0, 10, 20]], dtype=np.float32)
    circles = np.array([[5, 6, 3]], dtype=np.float32)
    centre, circ = sample_points(lines, circles, "centre")
    assert centre.tolist() == [[5, 10]] and circ.tolist() == [[5, 6]]
    first, _ = sample_points(lines, circles, "first_point")
    assert first.tolist() == [[0, 0]]


def test_patch_sample_is_robust_to_one_dark_pixel():
    img = np.full((20, 20, 3), 240, dtype=np.uint8)
    img[10, 10] = 0
    assert sample_bgr(img, np.array([[10, 10]]), "centre").tolist() == [[0, 0, 0]]
    assert sample_bgr(img, np.array([[10, 10]]), "patch").tolist() == [[240, 240, 240]]


def test_samples_outside_the_image_are_clipped():
    img = np.zeros((5, 5, 3), dtype=np.uint8)
    img[4, 4] = 200
    assert sample_bgr(img, np.array([[99, 99]]), "centre").tolist() == [[200, 200, 200]]
