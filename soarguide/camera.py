"""Camera geometry: from image quadrants to bearings and elevations.

A pinhole camera (no lens distortion) looks along the airframe's nose,
turned by a mount yaw (positive right) and pitch (positive up).  Pixel rays
are rotated from the camera into the body frame and then, with the
aircraft's pitch and roll from attitude telemetry, into a level frame whose
x axis points along the aircraft's heading.  From there:

- relative bearing = atan2(right, forward), positive clockwise from the nose;
- elevation = angle above the horizontal plane.

Absolute bearing = heading at capture time + relative bearing, in [0, 360).

How far the correction goes: rays are rotated exactly (full rigid-body
rotation, any bank and pitch), but each quadrant is represented by three
rays only (its centre and the midpoints of its left and right edges), so a
quadrant that a steep bank turns into a slanted patch of sky is mapped to
the azimuth span between those points.  The true horizon of a pose
(``below_horizon_share`` here, the per-pixel mask in
``detector/horizon.py``) keeps ground out of the detectors and the sky map in
a bank, where the grid's fixed bottom row alone would not.

Frames: body x forward, y right, z down; rotations are the aerospace
Z-Y-X (yaw, pitch, roll) convention.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from soarguide.angles import wrap360
from soarguide.settings import CameraSettings


def _rot_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@dataclass(frozen=True)
class QuadrantAngles:
    """Angles of every grid cell, each (rows, cols) in degrees.

    ``left``/``right``/``centre`` are relative bearings (clockwise from the
    nose); ``elevation`` is above the horizon at the cell centre.
    """

    left: np.ndarray
    centre: np.ndarray
    right: np.ndarray
    elevation: np.ndarray
    elevation_low: np.ndarray   # at the middle of the cell's bottom edge: the farthest it can hold
    elevation_high: np.ndarray  # at the middle of the cell's top edge: the nearest it can hold

    def absolute(self, heading_deg: float) -> "QuadrantAngles":
        return QuadrantAngles(wrap360(self.left + heading_deg), wrap360(self.centre + heading_deg),
                              wrap360(self.right + heading_deg), self.elevation, self.elevation_low,
                              self.elevation_high)


class CameraModel:
    def __init__(self, settings: CameraSettings) -> None:
        self.settings = settings
        self.width = settings.width_px
        self.height = settings.height_px
        self.focal_px = (self.width / 2.0) / math.tan(math.radians(settings.hfov_deg) / 2.0)
        if settings.vfov_deg > 0:
            self.focal_y_px = (self.height / 2.0) / math.tan(math.radians(settings.vfov_deg) / 2.0)
        else:
            self.focal_y_px = self.focal_px  # square pixels: vertical FOV from the aspect ratio
        self._mount = _rot_z(settings.mount_yaw_deg) @ _rot_y(settings.mount_pitch_deg)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2 * math.atan((self.height / 2.0) / self.focal_y_px))

    def pixel_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(..., 3) body-frame unit rays for pixel coordinates u (right) and v (down)."""
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        rays = np.stack([np.ones_like(u), (u - self.width / 2.0) / self.focal_px,
                         (v - self.height / 2.0) / self.focal_y_px], axis=-1)
        rays = rays @ self._mount.T
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def ray_angles(self, u: np.ndarray, v: np.ndarray, pitch_deg: float = 0.0,
                   roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(relative bearing, elevation) in degrees of pixels, with the aircraft's attitude."""
        level = self.pixel_rays(u, v) @ (_rot_y(pitch_deg) @ _rot_x(roll_deg)).T
        bearing = np.degrees(np.arctan2(level[..., 1], level[..., 0]))
        elevation = np.degrees(np.arctan2(-level[..., 2], np.hypot(level[..., 0], level[..., 1])))
        return bearing, elevation

    def project(self, bearing_deg: np.ndarray, elevation_deg: np.ndarray, pitch_deg: float = 0.0,
                roll_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v, in front) pixels of directions given as relative bearing and elevation (degrees) with the
        aircraft's attitude: ``ray_angles`` inverted.  ``in front`` is False for directions behind the image
        plane (u, v are then meaningless)."""
        b = np.radians(np.asarray(bearing_deg, dtype=np.float64))
        e = np.radians(np.asarray(elevation_deg, dtype=np.float64))
        level = np.stack([np.cos(e) * np.cos(b), np.cos(e) * np.sin(b), -np.sin(e)], axis=-1)
        body = level @ (_rot_y(pitch_deg) @ _rot_x(roll_deg))
        cam = body @ self._mount
        x = cam[..., 0]
        front = x > 1e-6
        safe = np.where(front, x, 1.0)
        return (self.width / 2.0 + self.focal_px * cam[..., 1] / safe,
                self.height / 2.0 + self.focal_y_px * cam[..., 2] / safe, front)

    def quadrant_angles(self, rows: int, cols: int, pitch_deg: float = 0.0,
                        roll_deg: float = 0.0) -> QuadrantAngles:
        """Relative bearings and elevations of a rows x cols grid over the image."""
        cw, ch = self.width / cols, self.height / rows
        cc, rr = np.meshgrid(np.arange(cols), np.arange(rows))
        vc = (rr + 0.5) * ch
        left, _ = self.ray_angles(cc * cw, vc, pitch_deg, roll_deg)
        centre, elevation = self.ray_angles((cc + 0.5) * cw, vc, pitch_deg, roll_deg)
        right, _ = self.ray_angles((cc + 1.0) * cw, vc, pitch_deg, roll_deg)
        _, low = self.ray_angles((cc + 0.5) * cw, (rr + 1.0) * ch, pitch_deg, roll_deg)
        _, high = self.ray_angles((cc + 0.5) * cw, rr * ch, pitch_deg, roll_deg)
        return QuadrantAngles(left, centre, right, elevation, np.minimum(low, elevation), np.maximum(high, elevation))

    def below_horizon_share(self, rows: int, cols: int, pitch_deg: float, roll_deg: float,
                            margin_deg: float = 0.0, samples: int = 5) -> np.ndarray:
        """(rows, cols) share of each tile's area that lies more than ``margin_deg`` below the true horizon for
        this body pitch and roll, from ``samples`` x ``samples`` points per tile.  The level-flight rule of the
        grid ("the bottom row is ground") holds only wings level; in a banked turn the ground tilts into the
        lower tiles on the low wing's side."""
        cw, ch = self.width / cols, self.height / rows
        f = (np.arange(samples) + 0.5) / samples
        uu = (np.arange(cols)[:, None] + f[None, :]).ravel() * cw
        vv = (np.arange(rows)[:, None] + f[None, :]).ravel() * ch
        u, v = np.meshgrid(uu, vv)
        _, elevation = self.ray_angles(u, v, pitch_deg, roll_deg)
        below = (elevation < -margin_deg).reshape(rows, samples, cols, samples)
        return below.mean(axis=(1, 3))

