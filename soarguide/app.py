"""The soarguide service: one asyncio process on the companion computer.

    frames ──► newest-frame slot ──► detector (executor) ──► sky map (pose at capture time)
                                                                   │
    vehicle telemetry ──► VehicleState + PoseHistory ──────────────┤
                                                                   ▼
                                     plugins.on_tick ──► intents ──► one place ──► MAVSDK commands
                                                                   │
                                                   dashboard (aiohttp: /api/state, /ws, /api/frame.jpg)

- Backpressure: the frame reader keeps only the newest frame; when the
  detector is busy the older one is dropped and counted.
- The detector runs in an executor, so the event loop never blocks.
- Frames are matched to the pose at their capture time (CLOCK_MONOTONIC on
  both sides), not at processing time; frames without a trusted pose do not
  enter the sky map.
- Shutdown (SIGINT/SIGTERM): sources stop, a diversion is handed back to
  the mission, plugins flush, exit 0.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import math
import time
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np

from soarguide.camera import CameraModel
from soarguide.detector import FrameError, create_detector
from soarguide.detector.horizon import Horizon
from soarguide.detector.overlay import draw_overlay
from soarguide.framelink import FrameLinkError, LinkFrame, read_frame
from soarguide.lift import LiftEstimate
from soarguide.plugins import Intent, PluginContext, PluginHost, load_plugins
from soarguide.pose import Pose
from soarguide.settings import RankingSettings, Settings, to_dict
from soarguide.cloud_tracks import CloudTracker
from soarguide.detector.cloud_geometry import attach_clouds
from soarguide.skymap import Observation, SkyMap
from soarguide.vehicle.wind import wind_from_deg
from soarguide.vehicle.authority import CommandAuthority
from soarguide.vehicle.command_rules import Call, command_calls, run_calls_async
from soarguide.vehicle.control import APP_SOURCE, VehicleControl

log = logging.getLogger("soarguide.app")


class FrameSlot:
    """Holds only the newest frame; overwriting an unprocessed one counts a drop."""

    def __init__(self) -> None:
        self._frame: LinkFrame | None = None
        self._event = asyncio.Event()
        self.dropped = 0
        self.received = 0

    def put(self, frame: LinkFrame) -> None:
        if self._frame is not None:
            self.dropped += 1
        self._frame = frame
        self.received += 1
        self._event.set()

    async def get(self) -> LinkFrame:
        await self._event.wait()
        self._event.clear()
        frame, self._frame = self._frame, None
        assert frame is not None
        return frame


_process_detector = None
OVERLAY_PERIOD_S = 0.25
GUIDANCE_PERIOD_S = 0.5      # flight seconds between guidance ticks
GUIDANCE_MIN_WALL_S = 0.02   # wall seconds: the fastest the guidance loop runs in an accelerated simulation
TARGET_SETTLE_S = 3.0        # wall seconds after soarguide's reposition before the reported target must be its own
TARGET_TOLERANCE_M = 60.0    # a reported target farther than this from soarguide's own is someone else's
WIND_MAX_AGE_S = 10.0        # wall seconds: an older wind estimate is none (ArduPlane sends WIND at 1 Hz)


def _overlay_jpeg(result) -> bytes | None:
    ok, jpg = cv2.imencode(".jpg", draw_overlay(result), [cv2.IMWRITE_JPEG_QUALITY, 70])
    return jpg.tobytes() if ok else None


def _detect_in_process(settings_dict: dict, image: np.ndarray, horizon: Horizon | None = None,
                       cloud_threshold: float = 7.0):
    """Process-pool entry: one detector per worker process (smoothing state lives there)."""
    global _process_detector
    if _process_detector is None:
        from soarguide.settings import DetectorSettings, build
        _process_detector = create_detector(build(DetectorSettings, settings_dict))
    r = _detect_and_measure(_process_detector, image, horizon, cloud_threshold,
                            float(settings_dict["colour"]["min_channel"]))
    r.image = np.zeros((0, 0, 3), np.uint8)  # do not ship the frame back
    return r


def _detect_and_measure(detector: Any, image: np.ndarray, horizon: Horizon | None, cloud_threshold: float,
                        min_channel: float):
    """The detector on one frame, then its clouds' pixel geometry on the same frame (cloud_geometry)."""
    r = detector.detect(image, horizon)
    attach_clouds(r, cloud_threshold, min_channel)
    return r


# Events a person must see whatever the log level: soarguide yielding or refusing, the operator's mission.
SAFETY_EVENTS = {"operator_override", "override_cleared", "command_refused", "mission_journal", "flight_over",
                 "control_disabled",
                 "divert_failed", "resume_failed", "restore_failed"}
# Not about control, but an operator must see them without raising the log level.
WARNING_EVENTS = SAFETY_EVENTS | {"camera_unavailable", "camera_lost", "time_scale", "vehicle_warning"}


class App:
    """The service.  Plugins see it only through ``PluginContext``."""

    def __init__(self, settings: Settings, vehicle: Any) -> None:
        self.settings = settings
        self.vehicle = vehicle
        self.detector = create_detector(settings.detector)
        self.camera = CameraModel(settings.camera)
        self.sky = SkyMap(settings.skymap, self.camera, CloudTracker(settings.tracks, settings.ranking.cloud_base_agl_m),
                          time_scale=settings.app.time_scale)
        self.slot = FrameSlot()
        self.plugins = PluginHost(load_plugins(settings.app.plugins, settings.app.plugin_dirs), on_event=self.event)
        self.plugin_ctx = PluginContext(self)   # plugins see this, never the app or the vehicle
        self.shared: dict[str, Any] = {}
        self.events: collections.deque = collections.deque(maxlen=200)
        self.guidance_enabled = settings.guidance.enabled
        self._scan_requested = False
        self._stop = asyncio.Event()
        self._t0 = time.monotonic()
        self._last_detection_wall = -math.inf
        self.frames_processed = 0
        self._wind_said: bool | None = None   # whether the last word on the wind estimate was "available"
        self.frames_with_horizon = 0     # frames analysed with the true horizon from their pose
        self.ground_flags = 0            # cumuliform tiles more than half below the true horizon (should stay 0)
        self.detector_errors = 0
        self.latencies_ms: collections.deque = collections.deque(maxlen=500)
        self.detect_ms: collections.deque = collections.deque(maxlen=500)
        self.last_quadrants: list[dict] = []
        self.last_frame_jpeg: bytes | None = None
        self.frame_source_ok = False
        self.commands_log: collections.deque = collections.deque(maxlen=100)
        self._command_lock = asyncio.Lock()
        self._command_task: asyncio.Task | None = None
        self._queued: list[Intent] = []   # hand-backs (restore, resume) asked for while another command was in flight
        self.control = VehicleControl()   # who holds the vehicle; a hand-back still owed
        self.lift = LiftEstimate()        # the climb that is lift, not the motor's
        self._journal_waiting: str | None = None   # why a journal's restore waits for the flight phase
        self.stopped_by: str | None = None          # the signal that stopped the service, if one did
        self.flight_over = False                    # the (simulated) flight has ended: its camera will close
        self._own_target: tuple[float, float] | None = None   # soarguide's last reposition point (north, east)
        self._own_target_wall = 0.0
        self.shutdown_note = ""                     # what the shutdown left the aircraft doing, in words
        v = settings.vehicle
        self.authority = CommandAuthority({"px4": v.takeover_modes_px4, "ardupilot": v.takeover_modes_ardupilot},
                                          v.override_clear_s)
        self._fps_window: collections.deque = collections.deque(maxlen=60)
        self.executor: Executor = (ProcessPoolExecutor(1) if settings.app.executor == "process"
                                   else ThreadPoolExecutor(1, thread_name_prefix="detector"))
        self._overlay_executor = ThreadPoolExecutor(1, thread_name_prefix="overlay")
        self._overlay_task: asyncio.Task | None = None
        self._last_overlay = -math.inf
        if hasattr(vehicle, "on_status_text"):
            # The autopilot's own messages (thermal entered, mission complete, flight over) go to the events.
            vehicle.on_status_text = lambda severity, text: self.event("autopilot", f"{severity}: {text}")
        if hasattr(vehicle, "on_warning"):
            vehicle.on_warning = lambda text: self.event("vehicle_warning", text)
        fallback = getattr(self.detector, "fallback_reason", None)
        if fallback:
            self.event("detector_fallback", f"{fallback}; running the paper's Canny + Hough method")

    # ------------------------------------------------------ plugin context
    @property
    def vehicle_state(self):
        return self.vehicle.state

    def latest_pose(self) -> Pose | None:
        return self.vehicle.poses.latest

    def flight_time(self) -> float:
        return (time.monotonic() - self._t0) * self.settings.app.time_scale

    def detection_age(self) -> float:
        return time.monotonic() - self._last_detection_wall

    def link_ok(self) -> bool:
        s = self.vehicle.state
        return s.connected and time.monotonic() - s.last_update <= self.settings.vehicle.max_telemetry_age_s

    def take_scan_request(self) -> bool:
        r, self._scan_requested = self._scan_requested, False
        return r

    def request_scan(self) -> None:
        self._scan_requested = True
        self.event("scan_requested", "360 deg overview requested from the dashboard")

    def ranking_settings(self) -> RankingSettings:
        r = self.settings.ranking
        soar = self.vehicle.state.soar_params
        if "SOAR_ALT_MIN" in soar:  # the autopilot's own floor wins
            r = dataclasses.replace(r, alt_min_m=soar["SOAR_ALT_MIN"])
        return r

    def settings_dict(self) -> dict:
        d = to_dict(self.settings)
        d["web"].pop("token", None)
        return d

    def event(self, kind: str, message: str) -> None:
        if kind == "flight_over":
            self.flight_over = True
        self.events.append({"t": round(self.flight_time(), 1), "wall": round(time.time(), 3), "kind": kind,
                            "message": message})
        log.log(logging.WARNING if kind in WARNING_EVENTS else logging.INFO, "event=%s message=%r", kind, message)

    # --------------------------------------------------------------- tasks
    async def read_frames(self) -> None:
        """Connect to the frame source, reconnect with back-off, keep the newest frame."""
        src = self.settings.app.frame_source
        backoff = 0.5
        camera_failure_said = False
        while not self._stop.is_set():
            try:
                if src.startswith("tcp://"):
                    host, _, port = src[len("tcp://"):].rpartition(":")
                    reader, writer = await asyncio.open_connection(host, int(port))
                    self.frame_source_ok = True
                    self.event("camera_connected", src)
                    backoff = 0.5
                    try:
                        while not self._stop.is_set():
                            self.slot.put(await read_frame(reader))
                    finally:
                        writer.close()
                else:
                    await self._read_cv2(src)
            except (OSError, asyncio.IncompleteReadError, FrameLinkError, ValueError) as exc:
                # One line per outage; the retries (up to every 10 s) go on quietly.  After the flight is over
                # (the simulator said so) its camera closing is expected: not an outage, nothing to say.
                if self.flight_over:
                    self.frame_source_ok = False
                elif self.frame_source_ok:
                    self.event("camera_lost", f"{src}: {exc}; reconnecting")
                elif not camera_failure_said:
                    self.event("camera_unavailable", f"camera {src!r}: {exc}; no detections until it opens "
                               "(retrying; set app.frame_source to a camera index, URL, video file or folder:PATH)")
                camera_failure_said = True
                self.frame_source_ok = False
            if self._stop.is_set():
                break
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2, 10.0)

    async def _read_cv2(self, src: str) -> None:
        """Camera index, RTSP/GStreamer URL, video file or folder:PATH through OpenCV."""
        loop = asyncio.get_running_loop()
        if src.startswith("folder:"):
            from soarguide.sources import IMAGE_SUFFIXES, read_image
            from pathlib import Path
            files = sorted(p for p in Path(src[7:]).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise ValueError(f"{src}: no images")
            self.frame_source_ok = True
            for i, p in enumerate(files):
                img = read_image(p)
                if img is not None:
                    self.slot.put(LinkFrame(time.monotonic(), i, img, {}))
                await asyncio.sleep(1.0 / self.settings.app.folder_fps)
            raise ValueError(f"{src}: replay finished")
        # OpenCV's own backend warnings (one per backend tried) would bury soarguide's one line about it.
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        cap = await loop.run_in_executor(None, cv2.VideoCapture, int(src) if src.isdigit() else src)
        if not cap.isOpened():
            raise ValueError("no such camera or stream (OpenCV cannot open it)")
        self.frame_source_ok = True
        seq = 0
        try:
            while not self._stop.is_set():
                ok, img = await loop.run_in_executor(None, cap.read)
                if not ok:
                    raise ValueError(f"{src}: no more frames")
                seq += 1
                self.slot.put(LinkFrame(time.monotonic(), seq, img, {}))
        finally:
            cap.release()

    async def detect_frames(self) -> None:
        loop = asyncio.get_running_loop()
        process = isinstance(self.executor, ProcessPoolExecutor)
        det_settings = to_dict(self.settings.detector)
        while not self._stop.is_set():
            frame = await self.slot.get()
            horizon = self.horizon_at(frame.t)
            try:
                threshold = self.settings.tracks.tile_evidence
                if process:
                    result = await loop.run_in_executor(self.executor, _detect_in_process, det_settings, frame.image,
                                                        horizon, threshold)
                    result.image = frame.image
                else:
                    result = await loop.run_in_executor(self.executor, _detect_and_measure, self.detector,
                                                        frame.image, horizon, threshold,
                                                        self.settings.detector.colour.min_channel)
            except FrameError as exc:
                self.detector_errors += 1
                self.event("frame_rejected", f"frame {frame.seq}: {exc}")
                continue
            except Exception as exc:  # a detector bug must not stop the service
                self.detector_errors += 1
                self.event("detector_error", f"frame {frame.seq}: {exc!r}")
                continue
            done = time.monotonic()
            self.detect_ms.append(result.elapsed_ms)
            self.latencies_ms.append((done - frame.t) * 1000.0)
            self._fps_window.append(done)
            self.frames_processed += 1
            if horizon is not None:
                self.frames_with_horizon += 1
                # Checked independently of the detector's own mask (no margin, the camera model's geometry):
                # a tile flagged while more than half of it is ground is false evidence from below the horizon.
                rows, cols = result.cumuliform.shape
                ground = self.camera.below_horizon_share(rows, cols, horizon.pitch_deg, horizon.roll_deg) > 0.5
                self.ground_flags += int((result.cumuliform & ground).sum())
            self._last_detection_wall = done
            analysed = ~result.excluded
            if self.sky.tracks is not None:
                self.sky.tracks.wind_ne_mps = self.wind_estimate()   # a drifting cloud's track moves with it
            placed = self.sky.add(Observation(frame.t, result.evidence, analysed, result.clouds,
                                              (result.grid.width, result.grid.height)), self.vehicle.poses)
            self.last_quadrants = result.quadrants()
            if done - self._last_overlay >= OVERLAY_PERIOD_S and self._overlay_task is None:
                # The dashboard needs a few frames a second at most: draw and
                # encode off the event loop and off the detector's thread.
                self._last_overlay = done
                self._overlay_task = asyncio.create_task(self._encode_overlay(result))
            self.plugins.broadcast("on_detection", self.plugin_ctx, {
                "t": round(self.flight_time(), 2), "seq": frame.seq, "placed": placed,
                "cumuliform": [[q["row"], q["col"]] for q in self.last_quadrants if q["cumuliform"]],
                "score": np.round(result.score, 2).tolist()})

    def wind_estimate(self) -> tuple[float, float] | None:
        """The autopilot's wind estimate (north, east, m/s toward), None when none came in WIND_MAX_AGE_S.
        Says so once on every change: without it guidance aims at clouds, not upwind of them."""
        s = self.vehicle.state
        fresh = s.wind_t > 0 and time.monotonic() - s.wind_t <= WIND_MAX_AGE_S and math.isfinite(s.wind_n_mps)
        if fresh != self._wind_said:
            self._wind_said = fresh
            if fresh:
                self.event("wind_estimate", f"{s.wind_source} from the autopilot: from "
                           f"{wind_from_deg(s.wind_n_mps, s.wind_e_mps):.0f} deg at "
                           f"{math.hypot(s.wind_n_mps, s.wind_e_mps):.1f} m/s; guidance allows for it (tracks.lean)")
            else:
                self.event("wind_estimate", f"no WIND or WIND_COV from the autopilot in {WIND_MAX_AGE_S:.0f} s: "
                           "guidance aims at the clouds themselves (no lean or drift allowed for)")
        return (s.wind_n_mps, s.wind_e_mps) if fresh else None

    def horizon_at(self, t: float) -> Horizon | None:
        """The true horizon at a frame's capture time (its pose's pitch and roll), None without a pose: the
        detector then keeps the level-flight rule alone."""
        pose = self.vehicle.poses.at(t)
        if pose is None:
            return None
        return Horizon(self.camera, pose.pitch_deg, pose.roll_deg, self.settings.skymap.horizon_margin_deg)

    async def _encode_overlay(self, result) -> None:
        try:
            jpeg = await asyncio.get_running_loop().run_in_executor(self._overlay_executor, _overlay_jpeg, result)
            if jpeg is not None:
                self.last_frame_jpeg = jpeg
        finally:
            self._overlay_task = None

    def update_authority(self) -> None:
        """Feed the vehicle's state to the command authority; act on an operator override at once."""
        s = self.vehicle.state
        was = self.authority.override
        self.authority.soaring_off = s.soar_params.get("SOAR_ENABLE", 1.0) < 1.0
        self.authority.update(self.flight_time(), getattr(s, "firmware", "generic"),
                              getattr(s, "firmware_mode", s.flight_mode), s.armed, s.in_air, time.monotonic())
        moved = self._target_moved_by_someone_else()
        if moved:
            self.authority.raise_override(moved)
        foreign = getattr(self.vehicle, "foreign_mission", None)
        if foreign:
            self.vehicle.foreign_mission = None
            self.authority.raise_override(foreign)
            self.control.person_took_over()
        for kind, message in self.authority.events:
            self.event(kind, message)
        self.authority.events.clear()
        if self.authority.override is not None and was is None:
            self.control.person_took_over()
            guidance = self.shared.get("guidance")
            if guidance is not None:
                guidance.abandon(self.flight_time(), f"operator override: {self.authority.override}")
            if getattr(self.vehicle, "has_mission_edit", False):
                # The one thing still sent: the operator's own mission back (upload and current item, no mode
                # or position command), so it is not left with soarguide's waypoint in it.
                self._start_command(Intent("restore", "operator override: the operator's mission back"))

    def refresh(self) -> None:
        """Once per guidance tick, before the plugins: the command authority and the lift estimate on the
        vehicle's state of now."""
        self.update_authority()
        s = self.vehicle.state
        self.lift.update(self.flight_time(), s.climb_mps, getattr(s, "throttle_pct", math.nan))

    async def recover_journal(self) -> None:
        """Put back a mission a soarguide that died mid-divert left edited (``MavsdkVehicle.recover_journal``),
        but only in a flight phase where moving the current item is safe: armed, in the air, in a take-over
        mode.  Otherwise it waits (said once), and the guidance loop tries again when that holds."""
        recover = getattr(self.vehicle, "recover_journal", None)
        if recover is None:
            return
        async with self._command_lock:
            self.update_authority()
            try:
                done = await recover(may_restore=self.authority.may_restore_journal)
            except ValueError as exc:   # a damaged journal: said, nothing sent
                done = str(exc)
        waiting = getattr(self.vehicle, "journal_waiting", None)
        if waiting and waiting != self._journal_waiting:
            self.event("mission_journal", waiting)
        self._journal_waiting = waiting
        if done:
            self.event("mission_journal", done)

    def guidance_period_s(self) -> float:
        """Wall seconds between guidance ticks: GUIDANCE_PERIOD_S of flight time, as in real flight, so an
        accelerated simulation sees the same control rate (a fixed 0.5 wall s was 20 flight s at 40x, enough
        to miss a thermal's edge and to move the first divert by 20 s), but never faster than
        GUIDANCE_MIN_WALL_S (a tick costs about 0.2 ms)."""
        return max(GUIDANCE_PERIOD_S / self.settings.app.time_scale, GUIDANCE_MIN_WALL_S)

    async def guide(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(self.guidance_period_s())
            self.refresh()
            for intent in self.plugins.tick(self.plugin_ctx):
                self._start_command(intent)
            self.hand_back_if_owed()

    def hand_back_if_owed(self) -> None:
        """Send the hand-back soarguide still owes (one the vehicle did not take, or for a plugin that died
        holding the vehicle or wants nothing any more), when nothing else is in flight or waiting and
        handing back is allowed."""
        if (self._command_task is not None and not self._command_task.done()) or self._queued:
            return
        if not self.link_ok():
            return
        if self._journal_waiting and self.authority.may_restore_journal().ok:
            self._command_task = asyncio.create_task(self.recover_journal(), name="command-journal")
            return
        if self.control.restore_due(self.flight_time(), getattr(self.vehicle, "has_mission_edit", False)):
            # The operator's own mission text back is never withheld (no mode or position command).
            self.event("restore_retry", "the operator's mission is not yet back on the aircraft: sent again")
            self._start_command(Intent("restore", "soarguide's mission edit still on board: the operator's mission back",
                                       source=APP_SOURCE))
            return
        if not self.authority.may_hand_back().ok:
            return
        owner = self.control.owner
        wants = owner is None or self.plugins.wants_vehicle(owner, self.plugin_ctx)
        a = self.authority
        held_for_nobody = owner is None and a.held_mode is not None and a.mode == a.held_mode
        owed = self.control.due(self.flight_time(), self.plugins.disabled, wants, held_for_nobody)
        if owed is not None:
            self.event("handback_retry", f"resume ({owed.reason}) sent: the vehicle is not yet back on its mission")
            self._start_command(owed)

    def _start_command(self, intent: Intent) -> None:
        """Run a command without blocking the guidance loop, one at a time.  While one is in flight a new
        intent is dropped (and its plugin told), except a hand-back (the operator's mission restored, or the
        vehicle resumed), which waits for it: a hand-back is never dropped."""
        if self._command_task is not None and not self._command_task.done():
            if intent.kind in ("restore", "resume"):
                self._queued = [q for q in self._queued if q.kind != intent.kind] + [intent]
                return
            self.event("command_busy", f"{intent.kind} ({intent.reason}) not sent: a command is still in flight")
            self.plugins.broadcast("on_command_result", self.plugin_ctx, intent, False)
            return
        self._command_task = asyncio.create_task(self._run_command(intent), name=f"command-{intent.kind}")

    async def _run_command(self, intent: Intent) -> bool:
        ok = await self._carry_out(intent)
        if not ok and intent.kind == "divert" and getattr(self.vehicle, "has_mission_edit", False):
            # A re-aim that did not take leaves no edit behind.
            await self.execute(Intent("restore", "the divert did not take: the operator's mission back"))
        while self._queued:
            queued = self._queued.pop(0)
            if queued.kind == "resume":
                await self._carry_out(queued)
            elif getattr(self.vehicle, "has_mission_edit", False):
                await self.execute(queued)
        return ok

    async def _carry_out(self, intent: Intent) -> bool:
        """Execute a plugin's (or the app's own) intent, keep the books of who holds the vehicle, and tell
        every plugin what was carried out: a plugin whose plan another one replaced must know."""
        ok = await self.execute(intent)
        self.control.carried_out(self.flight_time(), intent, ok)
        if self.authority.override is not None:
            self.control.person_took_over()   # a refused hand-back is not owed: the aircraft is a person's
        self.plugins.broadcast("on_command_result", self.plugin_ctx, intent, ok)
        return ok

    async def execute(self, intent: Intent) -> bool:
        """The one place where intents become vehicle commands."""
        async with self._command_lock:
            if not self.link_ok():
                self.event("command_skipped", f"{intent.kind}: vehicle link down")
                return False
            self.update_authority()   # decide on the vehicle's state now, not at the last tick
            s = self.vehicle.state
            if intent.kind in ("divert", "orbit") and s.home is None:
                return False
            mission_style = getattr(self.vehicle, "divert_method", "reposition") == "mission"
            steps = command_calls(intent, self.authority, mission_style, time.monotonic())
            outcome = await run_calls_async(steps, self._vehicle_call)
            if outcome.unknown:
                self.event("intent_unknown", intent.kind)
                return False
            if outcome.refused:
                self.event("command_refused", f"{intent.kind} ({intent.reason}) not sent: {outcome.refused}")
                return False
            ok = outcome.ok
            self.commands_log.append({"t": round(self.flight_time(), 1), "kind": intent.kind, "ok": ok,
                                      "reason": intent.reason, "source": intent.source})
            detail = "" if ok else f" ({getattr(self.vehicle, 'last_outcome', '') or 'not accepted'})"
            self.event(f"{intent.kind}_{'acked' if ok else 'failed'}", intent.reason + detail)
            return ok

    def _target_moved_by_someone_else(self) -> str | None:
        """A person's "Go here", or Hold pressed, while the aircraft holds at soarguide's reposition changes no
        mode, only where the position controller goes (POSITION_TARGET_GLOBAL_INT): a target other than
        soarguide's own, reported after soarguide's command has settled, is an operator override."""
        a, s = self.authority, self.vehicle.state
        own = self._own_target
        if own is None or a.override is not None or a.held_mode is None or a.mode != a.held_mode:
            return None
        t_target = getattr(s, "target_t", 0.0)
        if t_target - self._own_target_wall < TARGET_SETTLE_S or not math.isfinite(getattr(s, "target_lat_deg", math.nan)):
            return None
        if s.home is None:
            return None
        n, e = s.home.to_local(s.target_lat_deg, s.target_lon_deg)
        off = math.hypot(n - own[0], e - own[1])
        if off <= TARGET_TOLERANCE_M:
            return None
        self._own_target = None
        return (f"the aircraft's target was moved {off:.0f} m from soarguide's (a 'Go here' or Hold from the "
                "ground station), not by soarguide")

    def _may_divert_now(self):
        """Permission asked again right before a command that changes how the aircraft flies, on the
        vehicle's state of this moment (a mission upload takes seconds, in which a person may take over)."""
        self.update_authority()
        return self.authority.may_divert()

    async def _vehicle_call(self, call: Call) -> bool:
        """One call of ``command_calls`` on the MAVSDK vehicle: local metres to latitude and longitude."""
        s = self.vehicle.state
        if call.name in ("reaim_mission", "reposition"):
            lat, lon = s.home.to_global(call.north_m, call.east_m)
            if call.name == "reaim_mission":
                return await self.vehicle.reaim_mission(lat, lon, s.alt_rel_m, call.search_radius_m,
                                                        may_fly=self._may_divert_now)
            self._own_target, self._own_target_wall = (call.north_m, call.east_m), time.monotonic()
            ok = await self.vehicle.reposition(lat, lon, s.alt_amsl_m)
            self._own_target_wall = time.monotonic()   # the settle time counts from its answer
        else:
            ok = await getattr(self.vehicle, call.name)()
            if ok and call.name == "resume_mission":
                self._own_target = None
        if not ok and str(getattr(self.vehicle, "last_outcome", "")).startswith("refused"):
            self.authority.withdraw_expectations()   # a refused command changes no mode
        if getattr(self.vehicle, "foreign_mission", None):
            self.update_authority()   # a person's newer mission found on board: an override, at once
        return ok

    # ------------------------------------------------------------- state
    def fps(self) -> float:
        w = self._fps_window
        if len(w) < 2 or w[-1] - w[0] <= 0:
            return 0.0
        return (len(w) - 1) / (w[-1] - w[0])

    def snapshot(self) -> dict[str, Any]:
        may = self.authority.may_divert()
        guidance = self.shared.get("guidance")
        pose = self.latest_pose()
        lat = sorted(self.latencies_ms)
        now = time.monotonic()
        # Every time in the snapshot is flight seconds (time.flight_s) or an age in wall seconds: the
        # monotonic stamps the app works with internally mean nothing to a reader.
        vehicle = self.vehicle.state.to_dict()
        wind = self.wind_estimate()
        vehicle["wind"] = (None if wind is None else
                           {"from_deg": round(wind_from_deg(*wind), 0), "speed_mps": round(math.hypot(*wind), 1),
                            "source": self.vehicle.state.wind_source})
        last_update = vehicle.pop("last_update", None)
        skymap = self.sky.snapshot(now)
        sky_t = skymap.pop("t", None)
        return {
            "time": {"flight_s": round(self.flight_time(), 1), "wall": round(time.time(), 3),
                     "time_scale": self.settings.app.time_scale},
            "vehicle": {**vehicle, "link_ok": self.link_ok(),
                        "telemetry_age_s": None if not last_update else round(now - last_update, 2),
                        "north_m": None if pose is None else round(pose.north_m, 1),
                        "east_m": None if pose is None else round(pose.east_m, 1),
                        "soaring_stage": (guidance.state.value if guidance else "n/a"),
                        "commands_sent": self.vehicle.commands_sent, "commands_acked": self.vehicle.commands_acked},
            "detector": {"method": self.detector.name,
                         "fallback_reason": getattr(self.detector, "fallback_reason", None),
                         "fps": round(self.fps(), 2), "frames": self.frames_processed,
                         "frames_with_horizon": self.frames_with_horizon, "ground_flags": self.ground_flags,
                         "dropped_frames": self.slot.dropped, "errors": self.detector_errors,
                         "latency_ms_p50": round(lat[len(lat) // 2], 1) if lat else None,
                         "detect_ms_p50": round(sorted(self.detect_ms)[len(self.detect_ms) // 2], 2) if self.detect_ms else None,
                         "camera_ok": self.frame_source_ok, "last_quadrants": self.last_quadrants},
            "skymap": {**skymap, "updated_age_s": None if sky_t is None else round(now - sky_t, 2)},
            "guidance": {**(guidance.snapshot() if guidance else {"state": "n/a", "candidates": []}),
                         "enabled": self.guidance_enabled},
            "authority": {"may_divert": "yes" if may.ok else may.reason, "override": self.authority.override,
                          "firmware_mode": self.authority.mode,
                          "takeover_modes": list(self.authority.allowed())},
            "control": self.control.snapshot(getattr(self.vehicle, "has_mission_edit", False)),
            "plugins": {"active": [getattr(p, "name", "?") for p in self.plugins.plugins],
                        "disabled": self.plugins.disabled},
            "commands": list(self.commands_log)[-10:],
            "stopped_by": self.stopped_by, "shutdown": self.shutdown_note,
            "events": list(self.events)[-30:],
        }

    # ------------------------------------------------------------ lifecycle
    def stop(self, by: str | None = None) -> None:
        """Stop the service; ``by``: the signal that asked for it (SIGINT, SIGTERM), for the exit code."""
        if by is not None and self.stopped_by is None:
            self.stopped_by = by
        self._stop.set()

    async def run(self, duration_flight_s: float | None = None, web: bool = True) -> dict[str, Any]:
        runner = None
        if web:
            from soarguide.web import start_web
            runner = await start_web(self)
        await self.vehicle.read_soaring_params()
        if hasattr(self.vehicle, "read_fence"):
            fence = await self.vehicle.read_fence()
            if fence is not None:
                self.event("geofence", f"the autopilot's circular fence: {fence:.0f} m around home")
        await self.recover_journal()
        self.plugins.broadcast("on_start", self.plugin_ctx)
        self.event("started", f"vehicle {self.vehicle.url}, camera {self.settings.app.frame_source}")
        tasks = [asyncio.create_task(c(), name=c.__name__) for c in (self.read_frames, self.detect_frames, self.guide)]
        try:
            if duration_flight_s is None:
                await self._stop.wait()
            else:
                end = duration_flight_s / self.settings.app.time_scale
                try:
                    await asyncio.wait_for(self._stop.wait(), timeout=end)
                except asyncio.TimeoutError:
                    pass
        finally:
            self._stop.set()
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            if self._command_task is not None and not self._command_task.done():
                try:   # the command in flight finishes before the hand-back is sent
                    await asyncio.wait_for(asyncio.shield(self._command_task), 20.0)
                except Exception:   # timed out or failed: the hand-back below is sent all the same
                    pass
            guidance = self.shared.get("guidance")
            self.update_authority()
            # Hand back from every state in which soarguide may have changed what the aircraft does
            # (a THERMALLING that followed a divert still flies our reposition on PX4).
            holds = guidance is not None and guidance.state.value != "IDLE"
            owed = holds or self.control.owner is not None or self.control.owed is not None
            notes = []
            if owed and self.link_ok():
                last = Intent("resume", "shutdown: handing the vehicle back to its mission", source=APP_SOURCE)
                permission = self.authority.may_hand_back()
                ok = await self.execute(last)
                self.control.carried_out(self.flight_time(), last, ok)
                notes.append("the vehicle was handed back to its mission" if ok else
                             f"not handed back: {permission.reason}" if not permission.ok else
                             f"the hand-back was not taken ({getattr(self.vehicle, 'last_outcome', '') or 'refused'})")
            elif owed:
                notes.append("the vehicle link is down: nothing could be handed back")
            if getattr(self.vehicle, "has_mission_edit", False):
                ok = self.link_ok() and await self.execute(Intent("restore", "shutdown: the operator's mission back"))
                notes.append("the operator's mission is back on the aircraft" if ok else
                             "the operator's mission could NOT be restored: soarguide's waypoint is still in it")
            self.update_authority()
            if owed and not (notes and notes[0].startswith("the vehicle was handed back")):
                a = self.authority
                notes.append(f"the aircraft is left in {a.mode}"
                             + (", where soarguide's divert put it: take it over from the ground station"
                                if a.held_mode is not None and a.mode == a.held_mode else ""))
            self.shutdown_note = "; ".join(notes) or "nothing to hand back (soarguide held nothing)"
            self.event("shutdown", self.shutdown_note)
            self.plugins.broadcast("on_stop", self.plugin_ctx)
            if runner is not None:
                await runner.cleanup()
            self.executor.shutdown(wait=False, cancel_futures=True)
            self._overlay_executor.shutdown(wait=False, cancel_futures=True)
        return self.snapshot()
