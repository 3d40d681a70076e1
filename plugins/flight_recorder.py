"""flight_recorder: telemetry, detections, map snapshots and decisions to disk.

JSON lines, append-only, flushed at least once a second (a killed process
loses at most the last second).  One file per session, named by its start
time in ``app.recordings_dir`` (or exactly ``app.recorder_path`` when set).
A write error (a full disk) stops the recording with a log line; the app
flies on.  ``soarguide replay [FILE]`` reads a recording back (the newest
without FILE).
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

log = logging.getLogger("soarguide.recorder")


def session_path(folder: Path) -> Path:
    """A new file for this session in ``folder``: flight-YYYYMMDD-HHMMSS.jsonl (local time), never an old one."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = time.strftime("flight-%Y%m%d-%H%M%S")
    path, n = folder / f"{stem}.jsonl", 1
    while path.exists():
        n += 1
        path = folder / f"{stem}-{n}.jsonl"
    return path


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
        self._transitions_seen = 0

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
        a = ctx.settings.app
        try:
            path = Path(a.recorder_path) if a.recorder_path else session_path(Path(a.recordings_dir).expanduser())
            self._fh = open(path, "a", buffering=1 << 16)
        except OSError as exc:
            self.failed = True
            log.error("event=recorder_not_started path=%s error=%r", a.recorder_path or a.recordings_dir, exc)
            return
        self.path = path
        ctx.event("recording", f"flight recorded to {path}")
        self._write({"type": "start", "wall": time.time(), "session": path.stem, "settings": ctx.settings_dict()})

    def on_detection(self, ctx, record) -> None:
        self._write({"type": "detection", **record})

    def on_tick(self, ctx):
        now = time.monotonic()
        self._write({"type": "vehicle", "t": round(ctx.flight_time(), 2), **ctx.vehicle_state.to_dict()})
        guidance = ctx.shared.get("guidance")
        if guidance is not None:
            self._write({"type": "guidance", "t": round(ctx.flight_time(), 2), "state": guidance.state.value,
                         "target": None if guidance.target is None else guidance.target.to_dict()})
            # Every transition with its reason, so a replay can say why guidance diverted or resumed.
            new = guidance.transition_count - self._transitions_seen
            for tr in guidance.transitions[-new:] if new > 0 else []:
                self._write({"type": "transition", "t": round(tr.t, 2), "from": tr.from_state, "to": tr.to_state,
                             "reason": tr.reason})
            self._transitions_seen = guidance.transition_count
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
