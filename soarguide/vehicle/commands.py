"""Commands to the autopilot as transactions, over MAVSDK: retries, time-outs, the effect checked.

A mixin of ``MavsdkVehicle`` (``self._system``, ``self.state``, the counters):

- ``_command`` runs one MAVSDK call as a transaction (a refusal final, BUSY and
  time-outs retried with back-off, a call that outlives its time-out left to
  finish and nothing stacked under it);
- ``_effect`` waits for an accepted command's effect in the telemetry;
- ``_command_int`` is one raw COMMAND_INT answered by its COMMAND_ACK (for the
  one-command reposition MAVSDK's action plugin cannot send);
- ``reposition`` (DO_REPOSITION with CHANGE_MODE) and ``resume_mission``
  (MISSION_START) are the PX4-style divert and hand-back.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time

log = logging.getLogger("soarguide.vehicle")

COMMAND_TIMEOUT_S = 8.0   # wall seconds for one command (a mode, a current item, a reposition)
MISSION_TRANSFER_TIMEOUT_S = 30.0   # wall seconds for a whole mission upload or download: per item MAVSDK
                                    # waits and retries on its own, and a long mission on a 57600 baud
                                    # telemetry radio takes seconds
EFFECT_TIMEOUT_S = 5.0    # wall seconds for an accepted command's effect to show in the telemetry
# Outcomes worth another try; every other refusal (DENIED, UNSUPPORTED, INVALID_ARGUMENT, ...) is final.
RETRYABLE_RESULTS = {"BUSY", "TIMEOUT", "CONNECTION_ERROR", "NO_SYSTEM", "TEMPORARILY_REJECTED", "UNKNOWN"}


MAV_CMD_DO_REPOSITION = 192
MAV_FRAME_GLOBAL = 0                       # z AMSL, x/y in degE7 for COMMAND_INT
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
COMMAND_INT_SENDS = 3                      # a COMMAND_INT unanswered is sent again (UDP may drop it)
COMMAND_ACK_WAIT_S = 1.5                   # wall seconds for its COMMAND_ACK each time
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}


class CommandRefused(Exception):
    """A raw command's answer other than ACCEPTED; ``result.name`` as MAVSDK's own errors carry it."""

    def __init__(self, result_name: str) -> None:
        super().__init__(result_name)
        self.result = type("Result", (), {"name": result_name})()


class CommandsMixin:
    async def _command(self, name: str, call, timeout_s: float | None = None) -> bool:
        """One command as a transaction; True when the autopilot accepted it.

        - a refusal (DENIED, UNSUPPORTED, INVALID_ARGUMENT, FAILED, ...) is final: no retry;
        - BUSY / TIMEOUT / a lost link is retried ``command_retries`` times with a growing back-off;
        - a call that outlives COMMAND_TIMEOUT_S is not cancelled underneath (MAVSDK's C++ side would go on
          sending): it is left to finish, and no other command is sent until it has.
        """
        if self._pending is not None and not self._pending.done():
            try:
                await asyncio.wait_for(asyncio.shield(self._pending), COMMAND_TIMEOUT_S)
            except Exception:
                self.last_outcome = "busy: the previous command has not finished"
                log.warning("event=command_blocked command=%s reason=%r", name, self.last_outcome)
                return False
        timeout_s = COMMAND_TIMEOUT_S if timeout_s is None else timeout_s
        for attempt in range(1, self.command_retries + 1):
            self.commands_sent += 1
            task = asyncio.ensure_future(call())
            done, _ = await asyncio.wait({task}, timeout=timeout_s)
            if not done:
                self._pending = task
                # Its outcome is read by nobody now; retrieving it keeps asyncio from warning about it.
                task.add_done_callback(lambda t: t.exception() if not t.cancelled() else None)
                self.last_outcome = f"timed out after {timeout_s:.0f} s"
                log.warning("event=command_timeout command=%s attempt=%d", name, attempt)
                self.commands_failed += 1
                return False
            exc = task.exception()
            if exc is None:
                self.commands_acked += 1
                self.last_outcome = "accepted"
                log.info("event=command_acked command=%s attempt=%d", name, attempt)
                return True
            result = getattr(getattr(exc, "result", None), "name", None) or \
                getattr(getattr(getattr(exc, "_result", None), "result", None), "name", None) or type(exc).__name__
            if result not in RETRYABLE_RESULTS:
                self.commands_failed += 1
                self.last_outcome = f"refused: {result}"
                log.warning("event=command_refused command=%s result=%s (not retried)", name, result)
                return False
            log.warning("event=command_failed command=%s attempt=%d result=%s", name, attempt, result)
            await asyncio.sleep(0.5 * attempt)
        self.commands_failed += 1
        self.last_outcome = f"gave up after {self.command_retries} attempts"
        log.error("event=command_given_up command=%s retries=%d", name, self.command_retries)
        return False

    async def _effect(self, name: str, seen, what: str) -> bool:
        """After an accepted command, wait (EFFECT_TIMEOUT_S) for its effect in the telemetry."""
        deadline = time.monotonic() + EFFECT_TIMEOUT_S
        while time.monotonic() < deadline:
            if seen():
                return True
            await asyncio.sleep(0.05)
        self.last_outcome = f"accepted, but {what} (mode {self.state.firmware_mode}, item {self.state.mission_current})"
        log.warning("event=command_without_effect command=%s %s", name, self.last_outcome)
        return False

    async def _command_int(self, command: int, frame: int, params: tuple[float, float, float, float],
                           x: int, y: int, z: float) -> None:
        """One COMMAND_INT, answered by its COMMAND_ACK; raises ``CommandRefused`` (its ``result.name`` the
        MAV_RESULT, or TIMEOUT) unless ACCEPTED.  Sent through MAVSDK's raw MAVLink access because MAVSDK's
        ``action.goto_location`` is two commands (Hold, then DO_REPOSITION) where the firmware needs one."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage

        direct = MavlinkDirectAsync(self._system)

        async def ack() -> int:
            async for m in direct.subscribe_message("COMMAND_ACK"):
                try:
                    f = json.loads(m.fields_json)
                    if int(f["command"]) == command:
                        return int(f["result"])
                except (ValueError, KeyError, TypeError):
                    continue
            raise CommandRefused("CONNECTION_ERROR")

        fields = {"target_system": 1, "target_component": 1, "frame": frame, "command": command, "current": 0,
                  "autocontinue": 0, "param1": params[0], "param2": params[1], "param3": params[2],
                  "param4": params[3], "x": x, "y": y, "z": z}
        waiter = asyncio.ensure_future(ack())
        try:
            await asyncio.sleep(0)    # the subscription registers on its first iteration: before sending
            for _ in range(COMMAND_INT_SENDS):
                await direct.send_message(MavlinkMessage("COMMAND_INT", 0, 0, 1, 1, json.dumps(fields)))
                done, _pending = await asyncio.wait({waiter}, timeout=COMMAND_ACK_WAIT_S)
                if done:
                    result = waiter.result()
                    if result != 0:
                        raise CommandRefused(MAV_RESULT_NAMES.get(result, str(result)))
                    return
            raise CommandRefused("TIMEOUT")
        finally:
            waiter.cancel()
            await asyncio.gather(waiter, return_exceptions=True)

    async def reposition(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> bool:
        """DO_REPOSITION as one COMMAND_INT with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, so the firmware itself
        switches to its reposition mode (PX4 Commander: Hold; ArduPlane: GUIDED) with the target, or
        changes nothing when it refuses.  PX4 main answers a reposition without the flag UNSUPPORTED
        (Commander.cpp, VEHICLE_CMD_DO_REPOSITION); there is no separate mode command that could overwrite a
        mode a person chose a moment earlier, or leave the aircraft in Hold when the second command fails."""
        x, y = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        ok = await self._command("DO_REPOSITION", lambda: self._command_int(
            MAV_CMD_DO_REPOSITION, MAV_FRAME_GLOBAL, (-1.0, float(MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, 0.0),
            x, y, float(alt_amsl_m)))
        # Accepted is not done: the heartbeat must show the mode the reposition puts the aircraft in.
        return ok and await self._effect("DO_REPOSITION", lambda: self.state.firmware_mode in ("LOITER", "GUIDED"),
                                         "the vehicle did not switch to its reposition mode")

    async def resume_mission(self) -> bool:
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

        mission = MissionRawAsync(self._system)
        return await self._command("MISSION_START", mission.start_mission)
