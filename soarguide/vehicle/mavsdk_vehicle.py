"""The vehicle side over mavsdk 4.x: one ``MavsdkVehicle`` per autopilot, composed of its concerns.

- here: the connection (``connect()`` adds the URL: ``udpin://0.0.0.0:14540``
  for PX4 SITL, ``udpin://0.0.0.0:14550`` for ArduPilot SITL,
  ``serial:///dev/ttyAMA0:921600`` for a real link, and waits for the
  autopilot), the parameters soarguide reads (SOAR_*, the fence, SIM_SPEEDUP)
  and which divert suits the autopilot (``divert_method``);
- ``telemetry.py``: one task per stream into ``VehicleState`` (``state.py``)
  and the pose history;
- ``commands.py``: commands as transactions, the PX4-style divert
  (one DO_REPOSITION with CHANGE_MODE) and hand-back (MISSION_START);
- ``missions.py``: the ArduPilot divert as an edit of the AUTO mission and
  the operator's mission put back, with its journal (``journal.py``).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import time
from typing import Any

from soarguide.pose import PoseHistory
from soarguide.vehicle.commands import (COMMAND_TIMEOUT_S, MISSION_TRANSFER_TIMEOUT_S, CommandRefused,  # noqa: F401
                                        CommandsMixin)
from soarguide.vehicle.missions import MissionsMixin, divert_item_fields  # noqa: F401 (re-exported)
from soarguide.vehicle.state import VehicleState  # noqa: F401 (re-exported)
from soarguide.vehicle.telemetry import TelemetryMixin

log = logging.getLogger("soarguide.vehicle")


LOG_REPEAT_S = 60.0   # a MAVSDK log line repeated within this many seconds is counted, not printed again


def silence_mavsdk_logs(level: int = 2) -> None:
    """Route MAVSDK's C++ log lines at ``level`` (2 = warnings) and above to the ``mavsdk`` logger, once each.

    MAVSDK repeats its connection warnings (``Connect error: Connection refused``, ``Sending message
    failed``) every second while nothing answers; the same text is printed again only after
    ``LOG_REPEAT_S`` seconds, with how many were held back, so soarguide's own line stays readable.
    """
    last_printed: dict[str, float] = {}
    held_back: dict[str, int] = {}
    try:
        from mavsdk.logging import log_subscribe

        def handler(lvl, message, _file, _line):
            if int(lvl) < level:
                return True
            now = time.monotonic()
            if now - last_printed.get(message, -math.inf) < LOG_REPEAT_S:
                held_back[message] = held_back.get(message, 0) + 1
                return True
            skipped = held_back.pop(message, 0)
            last_printed[message] = now
            logging.getLogger("mavsdk").warning(message + (f" (and {skipped} more like it)" if skipped else ""))
            return True
        log_subscribe(handler)
    except Exception:  # pragma: no cover - logging is cosmetic
        pass


# MAVSDK's deprecated URL schemes and what they mean: ``udp://`` listens (it was MAVSDK's listening form
# before ``udpin://``), ``tcp://`` connects (tried here: it logs ``Connect error: Connection refused`` when
# no server is up, so it is ``tcpout://``).  They are rewritten once, said in one line, instead of MAVSDK warning on each use.
DEPRECATED_SCHEMES = {"udp://": "udpin://", "tcp://": "tcpout://"}


def normalise_url(url: str) -> str:
    """``url`` with a deprecated MAVSDK scheme replaced by its current name (anything else unchanged)."""
    for old, new in DEPRECATED_SCHEMES.items():
        if url.startswith(old):
            fixed = new + url[len(old):]
            log.warning("event=vehicle_url url=%s note=%r", fixed,
                        f"{url} uses MAVSDK's deprecated {old} scheme; connecting as {fixed}")
            return fixed
    return url


class VehicleError(RuntimeError):
    """The autopilot could not be reached or refused a command."""


class MavsdkVehicle(TelemetryMixin, CommandsMixin, MissionsMixin):
    def __init__(self, url: str, connect_timeout_s: float = 10.0, command_retries: int = 3,
                 divert_method: str = "auto", time_scale: float = 1.0, journal_path: str | None = None) -> None:
        self.url = normalise_url(url)
        self.journal_path = os.path.expanduser(journal_path) if journal_path else None
        self._divert_method = divert_method
        self._original_mission: list | None = None   # the operator's mission as downloaded before the first edit
        self._original_current = 1                    # its current item then (original numbering)
        self._edit: list | None = None                # the mission as soarguide last uploaded it
        self._divert_at = 0                           # where the divert waypoint is in ``_edit``
        self._upload_incomplete = False               # an upload of soarguide's that may have stopped half way
        self.foreign_mission: str | None = None       # set when a person's newer mission is found on board
        self.journal_waiting: str | None = None       # why a journal's restore waits (flight phase)
        self.on_status_text: Any = None    # callable(severity_name, text), set by the app
        self.on_warning: Any = None        # callable(text): what the operator must see, set by the app
        self.connect_timeout_s = connect_timeout_s
        self.command_retries = command_retries
        self.state = VehicleState()
        # A position jump faster than 150 m/s of flight time is a glitch (a
        # sailplane does 15 to 40 m/s); in an accelerated simulation flight
        # time runs time_scale times faster than the wall clock the samples carry.
        self.poses = PoseHistory(maxlen=4000, max_gap_s=1.0, max_extrapolate_s=0.5, max_speed_mps=150.0 * time_scale)
        self.commands_sent = 0
        self.commands_acked = 0
        self.commands_failed = 0
        self.last_outcome = ""
        self._first_position_t = 0.0
        self._pending: asyncio.Future | None = None
        self._mavsdk: Any = None
        self._system: Any = None
        self._tasks: list[asyncio.Task] = []
        self._mission_transfer_lock = asyncio.Lock()   # one mission-protocol transfer at a time (missions.py)

    async def connect(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self._mavsdk = Mavsdk(cfg)
        try:
            await self._mavsdk.add_any_connection(self.url)
        except Exception as exc:
            raise VehicleError(f"cannot open MAVLink connection {self.url!r}: {exc}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=self.connect_timeout_s)
        if system is None:
            await self.close()
            raise VehicleError(f"no autopilot heard on {self.url} within {self.connect_timeout_s:.0f} s "
                               "(is the autopilot or sim-vehicle running and sending to this port?)")
        self._system = system
        try:
            self.state.autopilot = (await system.autopilot_type()).name
        except Exception:
            self.state.autopilot = "unknown"
        self.state.connected = True
        log.info("event=vehicle_connected url=%s autopilot=%s", self.url, self.state.autopilot)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self._mavsdk is not None:
            try:
                await self._mavsdk.destroy()
            except Exception:  # pragma: no cover - best effort at shutdown
                pass
            self._mavsdk = None

    async def read_fence(self) -> float | None:
        """The autopilot's circular fence radius around home, when it has one enabled (else None).

        ArduPilot (libraries/AC_Fence): FENCE_ENABLE, FENCE_TYPE bit 1 (circle), FENCE_RADIUS; PX4
        (geofence module): GF_MAX_HOR_DIST, 0 meaning none."""
        from mavsdk.asyncio.plugins.param import ParamAsync

        params = ParamAsync(self._system)
        radius: float | None = None
        firmware = self.state.firmware if self.state.firmware != "generic" else \
            {"PX4": "px4", "ARDUPILOT": "ardupilot"}.get(self.state.autopilot, "generic")
        try:
            if firmware == "ardupilot":
                enabled = await asyncio.wait_for(params.get_param_int("FENCE_ENABLE"), 3.0)
                kinds = await asyncio.wait_for(params.get_param_int("FENCE_TYPE"), 3.0)
                if enabled and kinds & 2:
                    radius = float(await asyncio.wait_for(params.get_param_float("FENCE_RADIUS"), 3.0))
            elif firmware == "px4":
                r = float(await asyncio.wait_for(params.get_param_float("GF_MAX_HOR_DIST"), 3.0))
                radius = r if r > 0 else None
        except Exception as exc:   # no fence parameters: the configured fence applies
            log.warning("event=fence_unread error=%r (the configured fence applies)", exc)
        self.state.fence_radius_m = radius
        await self.read_fence_zones()
        return radius

    async def read_fence_zones(self) -> None:
        """The fence mission (polygons and circles, MAV_MISSION_TYPE_FENCE) into ``state.fence``: ArduPlane's
        default FENCE_TYPE is polygon only, so the circle parameters alone miss its usual fence, and PX4
        keeps its geofence only there.  None when the autopilot has none or cannot say."""
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from soarguide.geofence import fence_from_items

        home = self.state.home
        if home is None:
            return
        try:
            items = list(await asyncio.wait_for(self._transfer(MissionRawAsync(self._system).download_geofence),
                                                10.0))
        except Exception as exc:   # no fence protocol: the circle and the configured radius apply
            log.warning("event=fence_zones_unread error=%r (the circle fence and app.geofence_radius_m apply)", exc)
            self.state.fence_read = True
            return
        fence = fence_from_items(items, home.to_local)
        self.state.fence = None if fence.empty() else fence
        self.state.fence_read = True

    async def read_soaring_params(self) -> dict[str, float]:
        from mavsdk.asyncio.plugins.param import ParamAsync

        params = ParamAsync(self._system)
        out: dict[str, float] = {}
        if self.state.autopilot not in ("ARDUPILOT", "unknown"):
            # Only ArduPilot has ArduSoar; asking PX4 for SOAR_* gets no answer and costs retries.
            self.state.soar_params = out
            return out
        for name in ("SOAR_ALT_MIN", "SOAR_ALT_MAX", "SOAR_ALT_CUTOFF"):
            try:
                out[name] = float(await asyncio.wait_for(params.get_param_float(name), 3.0))
            except Exception:
                continue  # not an ArduSoar autopilot, or the parameter is absent
        if out:
            try:   # an AP_Int8: ask for it as an integer (a float read answers WRONG_TYPE)
                out["SOAR_ENABLE"] = float(await asyncio.wait_for(params.get_param_int("SOAR_ENABLE"), 3.0))
            except Exception:
                pass
        self.state.soar_params = out
        return out

    async def read_sim_speedup(self, name: str = "SIM_SPEEDUP", timeout_s: float = 2.0) -> float | None:
        """The simulator's speed-up (flight seconds per wall second), or None on a real aircraft.

        ArduPilot SITL publishes SIM_SPEEDUP, and so does soarguide's sim-vehicle for either personality; a
        real autopilot has no such parameter and does not answer.  Asked with one raw PARAM_REQUEST_READ
        (sent twice, 1 s apart, in case UDP drops it) rather than MAVSDK's param plugin, whose unanswered
        request retries five times with a warning each and cannot be cancelled.
        """
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage

        direct = MavlinkDirectAsync(self._system)

        async def answer() -> float:
            async for m in direct.subscribe_message("PARAM_VALUE"):
                try:
                    f = json.loads(m.fields_json)
                    if str(f["param_id"]).rstrip("\x00") == name:
                        return float(f["param_value"])
                except (ValueError, KeyError, TypeError):
                    continue
            raise VehicleError("telemetry ended")

        waiter = asyncio.ensure_future(answer())
        request = MavlinkMessage("PARAM_REQUEST_READ", 0, 0, 1, 1, json.dumps(
            {"target_system": 1, "target_component": 1, "param_id": name, "param_index": -1}))
        try:
            for _ in range(2):
                await direct.send_message(request)
                done, _pending = await asyncio.wait({waiter}, timeout=timeout_s / 2)
                if done:
                    value = waiter.result()
                    return value if math.isfinite(value) and value > 0 else None
            return None
        except Exception as exc:   # no answer path at all: treat as a real aircraft, say why in the log
            log.info("event=sim_speedup_unread error=%r", exc)
            return None
        finally:
            waiter.cancel()
            await asyncio.gather(waiter, return_exceptions=True)

    def set_time_scale(self, time_scale: float) -> None:
        """Flight seconds per wall second, once the simulator has said its speed-up."""
        self.poses.max_speed_mps = 150.0 * time_scale

    @property
    def has_mission_edit(self) -> bool:
        """True while the mission on the aircraft carries soarguide's divert waypoint."""
        return self._original_mission is not None

    @property
    def divert_method(self) -> str:
        """'mission' (ArduPilot: re-aim inside AUTO) or 'reposition' (PX4, generic)."""
        if self._divert_method != "auto":
            return self._divert_method
        return "mission" if self.state.soar_params else "reposition"
