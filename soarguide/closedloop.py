"""Closed-loop runs on one machine: sim-vehicle process + the app over UDP on 127.0.0.1.

The harness above both the service (``soarguide.service``, which it runs as
it would run on the aircraft) and the simulated world (``soarguide.sim``).
Used by ``soarguide fly-sim``, ``soarguide demo`` and the end-to-end test.
Every process started here is stopped by its PID; ports are free ones, so
runs can go side by side.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from soarguide.resources import resolve_user_path, shipped_path
from soarguide.service import run_app
from soarguide.settings import ConfigError, Settings
from soarguide.sim.scenario import Scenario, load_scenario
from soarguide.sim.server import build_core

DEFAULT_WORLD = shipped_path("config/worlds/default.toml")
# Wall seconds to wait for sim-vehicle's "ready" line.  An upper bound, not a guess at the start-up time:
# the wait ends on the line itself.  Measured (benchmarks/bench_startup_sim.py, 2026-12-20, two cores):
# 0.24 s median with the test suite running beside it, 0.42 s (max 0.60 s) with two CPU hogs as well; a
# 30 s bound once failed on a busy CI machine (a fresh clone compiles every module first), so the bound is
# generous: a start-up that needs it is a broken one, said with the child's own messages.
SIM_READY_TIMEOUT_S = 120.0
FLIGHT_OVER_LINGER_S = 5.0   # wall seconds the dashboard shows a finished flight before the demo stops


def check_run_arguments(world: str | Path, duration_s: float | None, speedup: float) -> str | None:
    """What is wrong with a closed-loop run's arguments, in one line naming the option; None when fine."""
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        return f"--duration must be a positive number of simulated seconds, got {duration_s:g}"
    if not (math.isfinite(speedup) and 0.1 <= speedup <= 200):
        return f"--speedup must be between 0.1 and 200 simulated seconds per wall second, got {speedup:g}"
    path = resolve_user_path(world)
    if not path.is_file():
        worlds = ", ".join(sorted(str(p) for p in DEFAULT_WORLD.parent.glob("*.toml")))
        return f"--world {world}: no such world file (worlds: {worlds})"
    try:
        load_scenario(str(path))
    except ConfigError as exc:
        return f"--world {world}: {exc}"
    return None


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class SimProcess:
    proc: subprocess.Popen
    port: int
    frame_port: int
    gcs_port: int | None = None

    def __post_init__(self) -> None:
        self.lines: list[str] = []
        self._on_flight_over = None
        self._reader = threading.Thread(target=self._read, daemon=True, name="sim-vehicle-stdout")
        self._reader.start()

    def _read(self) -> None:
        """Collect the simulator's JSON lines; announce the end of the engine-off flight as it happens."""
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            callback = self._on_flight_over   # read once: the main thread may clear it meanwhile
            if callback is None or '"flight_over"' not in line:
                continue
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            # The summary line has a "flight_over" field too; only the event announces the end.
            if msg.get("event") == "flight_over":
                callback(msg)

    def on_flight_over(self, callback) -> None:
        """Call ``callback(message)`` from the reader thread when the flight is over; None: no longer."""
        self._on_flight_over = callback

    def stop(self, timeout: float = 10.0) -> dict[str, Any]:
        """SIGTERM by PID, wait, and return the sim's summary line."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=5)
        summary: dict[str, Any] = {}
        for line in self.lines:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if msg.get("event") == "summary":
                summary = msg
        return summary


def start_sim_vehicle(world: str | Path, speedup: float, max_sim_s: float, port: int | None = None,
                      frame_port: int | None = None, ready_timeout: float = SIM_READY_TIMEOUT_S,
                      autopilot: str = "px4", gcs_port: int | None = None) -> SimProcess:
    port = port or free_port(socket.SOCK_DGRAM)
    frame_port = frame_port or free_port()
    cmd = [sys.executable, "-m", "soarguide", "sim-vehicle", "--world", str(resolve_user_path(world)), "--speedup", str(speedup),
           "--port", str(port), "--frame-port", str(frame_port), "--max-sim-s", str(max_sim_s),
           "--autopilot", autopilot] + (["--gcs-port", str(gcs_port)] if gcs_port else [])
    err_file = tempfile.TemporaryFile(mode="w+")   # the child's messages, read back if it fails to start
    # Its own session: a Ctrl-C at the terminal goes to the demo's process group, and must not stop the
    # simulated aircraft before the app has handed it back (the hand-back then timed out three times).
    # The harness stops it (SimProcess.stop); it also stops by itself when its parent dies.
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err_file, text=True, start_new_session=True)
    deadline = time.monotonic() + ready_timeout
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err_file.seek(0)
            err = [line for line in err_file.read().strip().splitlines() if line.strip()]
            raise RuntimeError(err[-1] if err else f"sim-vehicle exited early with code {proc.returncode}")
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if '"ready"' in line:
                return SimProcess(proc, port, frame_port, gcs_port)
    proc.kill()
    raise RuntimeError("sim-vehicle did not become ready")


def baseline_flight_time(world_file: str | Path, duration_s: float, autopilot: str = "px4") -> float:
    """The same world flown by the same glider physics with no guidance at all."""
    core = build_core(load_scenario(str(world_file)), autopilot)
    while core.t < duration_s and not core.flight_over:
        core.step(0.1)
    return min(core.flight_over_t if core.flight_over_t is not None else core.t, duration_s)


def closed_loop_settings(base: Settings, sim: SimProcess, speedup: float, world: Scenario) -> Settings:
    app = dataclasses.replace(base.app, frame_source=f"tcp://127.0.0.1:{sim.frame_port}", time_scale=speedup,
                              destination_north_m=world.finish_north_m, destination_east_m=world.finish_east_m)
    ranking = dataclasses.replace(base.ranking, cloud_base_agl_m=world.cloud_base_agl_m)
    # A simulated flight keeps its own mission journal, never the one of a real aircraft.
    journal = str(Path(tempfile.gettempdir()) / f"soarguide-sim-journal-{sim.port}.json")
    vehicle = dataclasses.replace(base.vehicle, url=f"udpin://0.0.0.0:{sim.port}", journal_path=journal)
    return dataclasses.replace(base, app=app, ranking=ranking, vehicle=vehicle)


def fly_sim(settings: Settings, world: str | Path, duration_s: float, speedup: float, web: bool = False,
            guidance: bool = True, on_ready=None, autopilot: str = "px4") -> dict[str, Any]:
    """One guided closed-loop flight against sim-vehicle, plus the unguided baseline."""
    world_sc = load_scenario(str(world))
    sim = start_sim_vehicle(world, speedup, max_sim_s=duration_s + 5.0, autopilot=autopilot)
    try:
        s = closed_loop_settings(settings, sim, speedup, world_sc)
        s = dataclasses.replace(s, guidance=dataclasses.replace(s.guidance, enabled=guidance))

        def ready(app) -> None:
            loop = asyncio.get_running_loop()

            def flight_over(msg: dict) -> None:
                # The simulator's glider reached its floor: say so, keep the dashboard up a moment, stop.
                text = f"engine-off flight over after {msg.get('flight_time_s', 0):.0f} s; the run stops"
                try:
                    loop.call_soon_threadsafe(app.event, "flight_over", text)
                    loop.call_soon_threadsafe(loop.call_later, FLIGHT_OVER_LINGER_S, app.stop)
                except RuntimeError:   # the app's loop closed as the line arrived: the run is over anyway
                    pass
            sim.on_flight_over(flight_over)
            if on_ready is not None:
                on_ready(app)
        snap = asyncio.run(run_app(s, duration_s, web, ready))
    finally:
        sim.on_flight_over(None)   # the sim's last lines come from its reader thread after the app's loop is gone
        summary = sim.stop()
    g = snap.get("guidance") or {}
    return {
        "flight_time_s": round(min(summary.get("flight_time_s", 0.0), duration_s), 1),
        "baseline_flight_time_s": round(baseline_flight_time(world, duration_s, autopilot), 1),
        "diversions": g.get("diversions", 0),
        # Two different counts: climbs soarguide's guidance entered (THERMALLING, on either firmware), and
        # the autopilot's own THERMAL entries (ArduSoar; always 0 on PX4, which has no soaring controller).
        "guidance_thermals": g.get("thermals", 0),
        "ardusoar_thermals": summary.get("thermals_entered", 0),
        "max_alt_m": summary.get("max_alt_m"),
        "commands_sent": snap["vehicle"]["commands_sent"],
        "commands_acked": snap["vehicle"]["commands_acked"],
        "final_state": g.get("state", "n/a"),
        "autopilot": autopilot,
        "landed": summary.get("landed"),
        "flight_over": summary.get("flight_over"),
        "mode_changes": summary.get("mode_changes", [])[-12:],
        "frames_processed": snap["detector"]["frames"],
        # Frames analysed with their pose's horizon, and tiles flagged though mostly below it (issue #25: 0).
        "frames_with_horizon": snap["detector"].get("frames_with_horizon", 0),
        "ground_flags": snap["detector"].get("ground_flags", 0),
        "dropped_frames": snap["detector"]["dropped_frames"],
        "sim_events": summary.get("events", [])[-12:],
        "stopped_by": snap.get("stopped_by"),
        "shutdown": snap.get("shutdown", ""),
    }

