"""Exact fractional attribution of lines and circles to grid cells."""

import math

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from soarguide.detector.grid import Grid

GRID = Grid(width=400, height=400, rows=4, cols=4)  # 100 x 100 px cells


def test_line_inside_one_cell_counts_one():
    counts = GRID.attribute_lines(np.array([[10, 10, 60, 10]]))
    assert counts[0, 0] == pytest.approx(1.0)
    assert counts.sum() == pytest.approx(1.0)


def test_horizontal_line_across_a_border_splits_by_length():
    # 70 px in column 0, 30 px in column 1.
    counts = GRID.attribute_lines(np.array([[30, 50, 130, 50]]))
    assert counts[0, 0] == pytest.approx(0.7)
    assert counts[0, 1] == pytest.approx(0.3)
    assert counts.sum() == pytest.approx(1.0)


def test_vertical_line_over_three_rows():
    counts = GRID.attribute_lines(np.array([[250, 50, 250, 350]]))  # 50 + 100 + 100 + 50 px
    np.testing.assert_allclose(counts[:, 2], [50 / 300, 100 / 300, 100 / 300, 50 / 300])


def test_diagonal_line_through_a_corner():
    counts = GRID.attribute_lines(np.array([[50, 50, 150, 150]]))
    assert counts[0, 0] == pytest.approx(0.5)
    assert counts[1, 1] == pytest.approx(0.5)


def test_zero_length_line_counts_in_its_cell():
    counts = GRID.attribute_lines(np.array([[120, 330, 120, 330]]))
    assert counts[3, 1] == pytest.approx(1.0)


def test_circle_centred_on_a_grid_corner_splits_in_quarters():
    counts = GRID.attribute_circles(np.array([[100, 100, 20]]))
    for rc in [(0, 0), (0, 1), (1, 0), (1, 1)]:
        assert counts[rc] == pytest.approx(0.25)


def test_circle_crossing_one_border_splits_by_arc():
    # The border x=100 lies d=10 px right of the centre of an r=20 px circle.
    cx, r, d = 90.0, 20.0, 10.0
    counts = GRID.attribute_circles(np.array([[cx, 50, r]]))
    right_share = 2 * math.acos(d / r) / (2 * math.pi)
    assert counts[0, 1] == pytest.approx(right_share)
    assert counts[0, 0] == pytest.approx(1 - right_share)


def test_circle_partly_outside_the_frame_counts_only_the_inside():
    counts = GRID.attribute_circles(np.array([[0, 50, 10]]))
    assert counts.sum() == pytest.approx(0.5)


def test_empty_inputs_give_zero_grids():
    assert GRID.attribute_lines(np.zeros((0, 4))).sum() == 0
    assert GRID.attribute_circles(np.zeros((0, 3))).sum() == 0


def test_excluded_mask_marks_bottom_rows():
    mask = Grid(1024, 576, 4, 4, 1).excluded_mask()
    assert mask[3].all() and not mask[:3].any()


coord = st.floats(min_value=0, max_value=399.9, allow_nan=False)


@hsettings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord)
def test_a_line_inside_the_frame_always_sums_to_one(x1, y1, x2, y2):
    assert GRID.attribute_lines(np.array([[x1, y1, x2, y2]])).sum() == pytest.approx(1.0)


@hsettings(max_examples=200, deadline=None)
@given(st.floats(30, 370), st.floats(30, 370), st.floats(0.5, 29))
def test_a_circle_inside_the_frame_always_sums_to_one(cx, cy, r):
    counts = GRID.attribute_circles(np.array([[cx, cy, r]]))
    assert counts.sum() == pytest.approx(1.0)
    assert (counts >= 0).all()
