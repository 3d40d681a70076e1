"""Camera geometry and angle arithmetic."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from soarguide.angles import angle_diff, interpolate_heading, wrap180, wrap360
from soarguide.camera import CameraModel
from soarguide.settings import CameraSettings

CAM = CameraModel(CameraSettings(mount_pitch_deg=0.0))  # 60 deg HFOV, 1024 x 576, level


def test_image_centre_is_straight_ahead_and_edges_are_half_fov():
    b, e = CAM.ray_angles(np.array([512.0, 0.0, 1024.0]), np.array([288.0, 288.0, 288.0]))
    assert b == pytest.approx([0.0, -30.0, 30.0], abs=1e-9)
    assert e == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)


def test_default_mount_puts_the_horizon_inside_the_excluded_row():
    cam = CameraModel(CameraSettings())
    # Level flight and 2 deg nose down (a glide): the rows above the bottom quarter all look above the horizon.
    _, e = cam.ray_angles(np.array([512.0]), np.array([432.0]))
    assert e[0] > 0
    _, e = cam.ray_angles(np.array([512.0]), np.array([432.0]), pitch_deg=-2.0)
    assert e[0] > 0
    _, e = cam.ray_angles(np.array([512.0]), np.array([575.0]))
    assert e[0] < 0


def test_vertical_fov_follows_the_aspect_ratio():
    assert CAM.vfov_deg == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(30)) * 576 / 1024)))


def test_quadrant_bearings_of_the_4x4_grid():
    q = CAM.quadrant_angles(4, 4)
    f = 512 / math.tan(math.radians(30))
    assert q.left[0, 0] == pytest.approx(-30.0)
    assert q.right[0, 3] == pytest.approx(30.0)
    assert q.centre[0, 1] == pytest.approx(-math.degrees(math.atan(128 / f)), abs=1e-9)
    # Top row centre at v = 72 px: 216 px above the centre.
    assert q.elevation[0, 0] == pytest.approx(math.degrees(math.atan2(216 / f, math.hypot(1, 384 / f))), abs=1e-9)
    assert (q.elevation[0] > q.elevation[1]).all() and (q.elevation[1] > q.elevation[2]).all()


def test_absolute_bearing_wraps_at_north():
    q = CAM.quadrant_angles(4, 4).absolute(350.0)
    assert q.left[0, 0] == pytest.approx(320.0)
    assert q.right[0, 3] == pytest.approx(20.0)
    assert ((q.centre >= 0) & (q.centre < 360)).all()


def test_pitch_up_raises_elevations():
    level = CAM.quadrant_angles(4, 4)
    up = CAM.quadrant_angles(4, 4, pitch_deg=10)
    np.testing.assert_allclose(up.elevation[:, 1:3], level.elevation[:, 1:3] + 10, atol=0.3)


def test_a_banked_aircraft_sees_a_tilted_sky():
    # Right wing down 30 deg: the right side of the image looks lower, the left higher.
    q = CAM.quadrant_angles(4, 4, roll_deg=30)
    b, e = CAM.ray_angles(np.array([1024.0, 0.0]), np.array([288.0, 288.0]), roll_deg=30)
    assert e[0] < 0 < e[1]
    assert e[0] == pytest.approx(-e[1])
    assert q.elevation[1, 3] < q.elevation[1, 0]


def test_a_camera_mounted_to_the_right():
    cam = CameraModel(CameraSettings(mount_yaw_deg=90, mount_pitch_deg=0))
    b, _ = cam.ray_angles(np.array([512.0]), np.array([288.0]))
    assert b[0] == pytest.approx(90.0)


def test_banked_elevation_matches_a_hand_rotation():
    # A ray straight up the image centre column at 10 deg elevation, bank 90 deg right:
    # the top of the aircraft (and of the image) now points right: bearing +10, elevation 0.
    f = 512 / math.tan(math.radians(30))
    v = 288 - f * math.tan(math.radians(10))
    b, e = CAM.ray_angles(np.array([512.0]), np.array([v]), roll_deg=90)
    assert b[0] == pytest.approx(10.0, abs=1e-6)
    assert e[0] == pytest.approx(0.0, abs=1e-6)


angles = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@given(angles)
def test_wrap360_range_and_congruence(a):
    w = wrap360(a)
    assert 0.0 <= w < 360.0
    assert math.isclose(math.cos(math.radians(w)), math.cos(math.radians(a)), abs_tol=1e-6)


@given(angles, angles)
def test_angle_diff_is_shortest_and_consistent(a, b):
    d = angle_diff(a, b)
    assert -180.0 <= d < 180.0
    assert abs(wrap180(b + d - a)) < 1e-6 or abs(abs(wrap180(b + d - a)) - 360) < 1e-6


@given(st.floats(0, 359.99), st.floats(0, 359.99), st.floats(0, 1))
def test_heading_interpolation_stays_on_the_short_arc(h0, h1, f):
    h = interpolate_heading(h0, h1, f)
    assert 0 <= h < 360
    assert abs(angle_diff(h, h0)) <= abs(angle_diff(h1, h0)) + 1e-9
