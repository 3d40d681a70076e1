"""flight_recorder: telemetry, detections, map snapshots and decisions to disk.

JSON lines, append-only, flushed at least once a second (a killed process
loses at most the last second).  A write error (a full disk) stops the
recording with a log line; the app flies on.  ``soarguide replay FILE``
reads a recording back.
"""

from __future__ import annotations

import json
import logging
import os
import time

log = logging.getLogger("soarguide.recorder")


class FlightRecorder:
    name = "flight_recorder"
    FLUSH_S = 1.0
    SNAPSHOT_S = 10.0

    def __init__(self) -> None:
        self._fh = None
        self._last_flush = 0.0
        self._last_snapshot = 0.0
        self.records = 0
        self.failed = False

    def _write(self, record: dict) -> None:
        if self._fh is None or self.failed:
            return
        try:
            self._fh.write(json.dumps(record, default=str) + "\n")
            self.records += 1
            now = time.monotonic()
            if now - self._last_flush >= self.FLUSH_S:
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._last_flush = now
        except OSError as exc:
            self.failed = True
            log.error("event=recorder_stopped path=%s error=%r", self._fh.name, exc)

    def on_start(self, ctx) -> None:
        path = ctx.settings.app.recorder_path
        if not path:
            return
        try:
            self._fh = open(path, "a", buffering=1 << 16)
        except OSError as exc:
            self.failed = True
            log.error("event=recorder_not_started path=%s error=%r", path, exc)
            return
        self._write({"type": "start", "wall": time.time(), "settings": ctx.settings_dict()})

    def on_detection(self, ctx, record) -> None:
        self._write({"type": "detection", **record})

    def on_tick(self, ctx):
        now = time.monotonic()
        self._write({"type": "vehicle", "t": round(ctx.flight_time(), 2), **ctx.vehicle_state.to_dict()})
        guidance = ctx.shared.get("guidance")
        if guidance is not None:
            self._write({"type": "guidance", "t": round(ctx.flight_time(), 2), "state": guidance.state.value,
                         "target": None if guidance.target is None else guidance.target.to_dict()})
        if now - self._last_snapshot >= self.SNAPSHOT_S:
            self._last_snapshot = now
            self._write({"type": "skymap", "t": round(ctx.flight_time(), 2), "skymap": ctx.sky.snapshot()})
        return []

    def on_stop(self, ctx) -> None:
        if self._fh is not None:
            try:
                self._write({"type": "stop", "wall": time.time()})
                self._fh.flush()
                self._fh.close()
            except OSError:
                pass
            self._fh = None


PLUGIN = FlightRecorder
