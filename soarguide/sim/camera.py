"""The simulated forward camera: renders what the glider would see.

Each cloud of the world is projected through the same pinhole camera model
the app uses (``CameraModel``), inverted: the ray toward the cloud base
centre is rotated from the level frame into the body and camera frames and
mapped to a pixel.  Its apparent size follows its distance.  The frame is
painted by ``soarguide.sim.render`` (sky gradient, sunlit cumulus with crisp
edges and darker bases, ground below the horizon).  The detector then has to
find the clouds in the pixels: nothing of the world model reaches it.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Callable

import numpy as np

from soarguide.camera import CameraModel, _rot_x, _rot_y
from soarguide.framelink import encode_frame
from soarguide.settings import CameraSettings
from soarguide.sim.world import World
from soarguide.sim.render import CloudSprite, render_sky

CLOUD_DIAMETER_M = 900.0
MAX_SPRITE_PX = 230.0
MIN_SPRITE_PX = 12.0


class SimCamera:
    def __init__(self, world: World, settings: CameraSettings | None = None, seed: int = 0) -> None:
        self.world = world
        self.model = CameraModel(settings or CameraSettings())
        self.seed = seed

    def project(self, north_m: float, east_m: float, alt_m: float, heading_deg: float,
                pitch_deg: float, roll_deg: float) -> list[CloudSprite]:
        """Clouds (and veils) in view as sprites in pixel coordinates (nearest drawn last)."""
        cx, cy, strength = self.world.cloud_arrays()
        veils = self.world.veils
        kinds = ["cumulus"] * len(cx) + ["veil"] * len(veils)
        if veils:
            cx = np.concatenate([cx, [v.x for v in veils]])
            cy = np.concatenate([cy, [v.y for v in veils]])
            strength = np.concatenate([strength, [v.strength for v in veils]])
        if len(cx) == 0:
            return []
        dn, de = cy - north_m, cx - east_m
        dist = np.hypot(dn, de)
        up = self.world.cloud_base_agl_m - alt_m
        h = math.radians(heading_deg)
        # Level frame: x along the heading, y to the right, z down.
        fwd = dn * math.cos(h) + de * math.sin(h)
        right = -dn * math.sin(h) + de * math.cos(h)
        rays = np.stack([fwd, right, np.full_like(fwd, -up)], axis=1)
        body = rays @ (_rot_y(pitch_deg) @ _rot_x(roll_deg))   # level -> body (transpose of body->level)
        cam = body @ self.model._mount                           # body -> camera
        # A flat base's lowest visible point is its far edge, half a diameter beyond its centre along the line
        # of sight: the sprite's base is drawn there (the tracker's measurement model, cloud_tracks.py).
        far = (dist + CLOUD_DIAMETER_M / 2.0) / np.maximum(dist, 1.0)
        far_rays = np.stack([fwd * far, right * far, np.full_like(fwd, -up)], axis=1)
        far_cam = far_rays @ (_rot_y(pitch_deg) @ _rot_x(roll_deg)) @ self.model._mount
        out = []
        m = self.model
        for i in np.argsort(-dist):
            x, y, z = cam[i]
            if x <= 1.0 or dist[i] > 25000.0:
                continue
            u = m.width / 2.0 + m.focal_px * y / x
            fx, _, fz = far_cam[i]
            v = m.height / 2.0 + m.focal_y_px * fz / max(fx, 1.0)
            size = float(np.clip(m.focal_px * CLOUD_DIAMETER_M / max(dist[i], 1.0) / 2.0, MIN_SPRITE_PX, MAX_SPRITE_PX))
            if -size < u < m.width + size and -size < v < m.height + size:
                # u: the cloud's middle; v: its base's far edge; the sprite is centred above it.
                out.append(CloudSprite(float(u), float(v - 0.35 * size), size, kind=kinds[i],
                                       brightness=float(np.clip(0.75 + strength[i] / 80.0, 0.75, 1.0))))
        return out

    def horizon_rows(self, pitch_deg: float, roll_deg: float) -> np.ndarray:
        """Image row of the true horizon in every column, for this body pitch and roll (shape (width,)).

        Two level rays either side of the nose are rotated into the camera exactly as the clouds are
        (``project``), so the horizon tilts with roll as well as moving with pitch.
        """
        m = self.model
        half = math.radians(m.settings.hfov_deg / 2.0 + 10.0)
        level = np.array([[math.cos(-half), math.sin(-half), 0.0], [math.cos(half), math.sin(half), 0.0]])
        cam = (level @ (_rot_y(pitch_deg) @ _rot_x(roll_deg))) @ m._mount
        x = np.maximum(cam[:, 0], 1e-6)
        u = m.width / 2.0 + m.focal_px * cam[:, 1] / x
        v = m.height / 2.0 + m.focal_y_px * cam[:, 2] / x
        cols = np.arange(m.width, dtype=np.float64)
        slope = (v[1] - v[0]) / (u[1] - u[0]) if abs(u[1] - u[0]) > 1e-6 else 0.0
        return v[0] + slope * (cols - u[0])

    def render(self, north_m: float, east_m: float, alt_m: float, heading_deg: float,
               pitch_deg: float = 0.0, roll_deg: float = 0.0, frame_seed: int = 0) -> np.ndarray:
        """A (height, width, 3) BGR frame: sky and clouds, then the ground painted below the tilted horizon,
        so no cloud shows below the horizon whatever the bank."""
        sprites = self.project(north_m, east_m, alt_m, heading_deg, pitch_deg, roll_deg)
        rows = self.horizon_rows(pitch_deg, roll_deg)
        centre = float(np.clip(rows[len(rows) // 2] / self.model.height, 0.05, 1.0))
        img = render_sky(self.model.width, self.model.height, sprites, seed=self.seed * 100003 + frame_seed,
                         horizon_frac=centre)
        ground = img[-1, :, :].astype(np.float32).mean(axis=0) if centre < 1.0 else np.array([60.0, 90.0, 80.0])
        below = np.arange(self.model.height)[:, None] >= rows[None, :]
        img[below] = ground.astype(np.uint8)
        return img


Pose6 = tuple[float, float, float, float, float, float]   # north, east, alt (m), heading, pitch, roll (deg)


async def serve_frames(writer: asyncio.StreamWriter, camera: SimCamera, shot: Callable[[], tuple[Pose6, dict] | None],
                       period_s: float, running: Callable[[], bool] = lambda: True) -> None:
    """Render and send frames on one frame-link connection (``soarguide.framelink``) every ``period_s`` wall
    seconds while ``running()``: ``shot()`` gives the pose to render from and extra header fields, or None to
    skip this frame (no trusted pose).  Each frame carries its capture time on CLOCK_MONOTONIC and a
    sequence number (also the render's noise seed).  Rendering runs off the event loop."""
    loop = asyncio.get_running_loop()
    seq = 0
    try:
        while running():
            t_capture = time.monotonic()
            taken = shot()
            if taken is not None:
                pose, header = taken
                seq += 1
                img = await loop.run_in_executor(None, lambda p=pose, q=seq: camera.render(*p, frame_seed=q))
                writer.write(encode_frame(img, {"t": t_capture, "seq": seq, **header}))
                await writer.drain()
            await asyncio.sleep(max(0.0, period_s - (time.monotonic() - t_capture)))
    except (ConnectionError, asyncio.CancelledError):
        pass
    finally:
        writer.close()

