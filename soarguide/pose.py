"""Vehicle pose history: match a frame to the pose at its capture time.

Telemetry samples arrive timestamped; a frame captured at time t gets the
pose interpolated between the samples around t (heading along the shorter
arc).  A frame whose time lies outside the history, or in a gap wider than
``max_gap_s``, has no trusted pose and gets ``None``.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

from soarguide.angles import interpolate_heading


@dataclass(frozen=True)
class Pose:
    t: float                 # s, monotonic clock shared with the frame timestamps
    heading_deg: float       # true heading, 0 = north, clockwise
    pitch_deg: float = 0.0   # nose up positive
    roll_deg: float = 0.0    # right wing down positive
    alt_m: float = 0.0       # altitude above the ground (or above home)
    north_m: float = 0.0     # local position, for the simulator and the map origin
    east_m: float = 0.0


class PoseHistory:
    def __init__(self, maxlen: int = 2000, max_gap_s: float = 1.0, max_extrapolate_s: float = 0.5,
                 max_speed_mps: float = 150.0) -> None:
        self._samples: deque[Pose] = deque(maxlen=maxlen)
        self._times: deque[float] = deque(maxlen=maxlen)
        self.max_gap_s = max_gap_s
        self.max_extrapolate_s = max_extrapolate_s
        self.max_speed_mps = max_speed_mps
        self.rejected = 0
        self.added = 0        # samples accepted since start (the telemetry rate, for diagnostics)

    def add(self, pose: Pose) -> bool:
        """Append a sample; rejected and counted: non-finite values, time going
        backwards, and position jumps faster than ``max_speed_mps`` (a GPS glitch)."""
        values = (pose.t, pose.heading_deg, pose.pitch_deg, pose.roll_deg, pose.alt_m, pose.north_m, pose.east_m)
        if not all(math.isfinite(v) for v in values) or (self._samples and pose.t <= self._samples[-1].t):
            self.rejected += 1
            return False
        if self._samples:
            last = self._samples[-1]
            dist = math.hypot(pose.north_m - last.north_m, pose.east_m - last.east_m)
            # Allow 20 m of noise on top of the speed limit so that close samples are not over-judged.
            if dist > self.max_speed_mps * (pose.t - last.t) + 20.0:
                self.rejected += 1
                return False
        self._samples.append(pose)
        self._times.append(pose.t)
        self.added += 1
        return True

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def latest(self) -> Pose | None:
        return self._samples[-1] if self._samples else None

    def at(self, t: float) -> Pose | None:
        """The pose at time t, interpolated; None when it cannot be trusted."""
        s = self._samples
        if not s:
            return None
        if t >= s[-1].t:
            return s[-1] if t - s[-1].t <= self.max_extrapolate_s else None
        if t <= s[0].t:
            return s[0] if s[0].t - t <= self.max_extrapolate_s else None
        i = bisect.bisect_right(self._times, t)
        a, b = s[i - 1], s[i]
        if b.t - a.t > self.max_gap_s:
            return None
        f = (t - a.t) / (b.t - a.t)
        lerp = lambda x, y: x + f * (y - x)  # noqa: E731
        return Pose(t, interpolate_heading(a.heading_deg, b.heading_deg, f), lerp(a.pitch_deg, b.pitch_deg),
                    lerp(a.roll_deg, b.roll_deg), lerp(a.alt_m, b.alt_m), lerp(a.north_m, b.north_m),
                    lerp(a.east_m, b.east_m))
