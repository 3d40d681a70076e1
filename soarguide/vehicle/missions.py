"""The ArduPilot divert as a mission edit, and the operator's mission put back exactly.

A mixin of ``MavsdkVehicle``: ``reaim_mission`` inserts soarguide's waypoint
before the operator's current item inside AUTO (reading the mission on board
first, never editing one that is not soarguide's), ``restore_mission`` puts
the original back at the item the aircraft would be on now, and
``recover_journal`` undoes an edit a soarguide that died left behind
(``journal.py``), in a safe flight phase only.
"""

from __future__ import annotations

import asyncio
import logging
import os
from typing import Any

from soarguide.vehicle import journal
from soarguide.vehicle.commands import MISSION_TRANSFER_TIMEOUT_S

log = logging.getLogger("soarguide.vehicle")

DIVERT_ACCEPTANCE_M = 15.0  # ArduPilot divert waypoint's acceptance radius (NAV_WAYPOINT param2), m


def divert_item_fields(seq: int, lat_deg: float, lon_deg: float, alt_rel_m: float,
                       search_radius_m: float | None = None) -> tuple:
    """The MISSION_ITEM_INT fields (seq, frame, command, current, autocontinue, param1-4, x, y, z, mission type)
    of soarguide's ArduPilot divert, shared by MavsdkVehicle.reaim_mission and the Monte Carlo's command link.

    A waypoint with an acceptance radius (param2), so ArduPlane flies over the cloud estimate instead of
    turning for the next item up to WP_RADIUS short of it (commands_logic.cpp verify_nav_wp); or, for a
    search, one turn of NAV_LOITER_TURNS around the point (param1 turns, param3 radius, param4 0: exit from
    the centre), inside AUTO, so ArduSoar may still take a thermal met on the circle.  Frame 6:
    GLOBAL_RELATIVE_ALT_INT.
    """
    x, y = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
    if search_radius_m:
        return (seq, 6, 18, 1, 1, 1.0, 0.0, float(search_radius_m), 0.0, x, y, float(alt_rel_m), 0)
    return (seq, 6, 16, 1, 1, 0.0, DIVERT_ACCEPTANCE_M, 0.0, 0.0, x, y, float(alt_rel_m), 0)


class MissionsMixin:
    def _is_ardupilot(self) -> bool:
        return self.state.firmware == "ardupilot" or self.divert_method == "mission"

    async def _transfer(self, call: Any) -> Any:
        """One mission-protocol transfer at a time (mission or fence, up or down): MAVSDK took a fence
        download's MISSION_COUNT 0, running beside a mission download at start, for the mission's, and
        gave an empty mission (seen in the journal test: the edit then looked like someone else's)."""
        async with self._mission_transfer_lock:
            return await call()

    async def _download(self, mission: Any) -> list | None:
        """The mission on the aircraft as it is now, or None (said in the log) when it cannot be read.  An
        empty ArduPilot mission is no reading: home is always its item 0."""
        try:
            items = list(await asyncio.wait_for(self._transfer(mission.download_mission), MISSION_TRANSFER_TIMEOUT_S))
        except Exception as exc:
            self.last_outcome = f"the mission on the aircraft could not be read ({exc!r})"
            log.warning("event=mission_download_failed error=%r", exc)
            return None
        if not items and self._is_ardupilot():
            self.last_outcome = "the mission on the aircraft read back empty (ArduPilot always has home)"
            log.warning("event=mission_download_failed error=%r", self.last_outcome)
            return None
        return items

    def _not_ours(self, on_board: list) -> bool:
        """True when the mission on the aircraft is neither soarguide's edit nor, after an upload that may
        have stopped half way (ArduPilot writes items as they arrive), anything soarguide may still own: a
        person uploaded a new one (from a ground station), which soarguide never replaces."""
        if self._upload_incomplete:
            return False
        return not journal.same_items(on_board, self._edit or [], skip_home=self._is_ardupilot())

    def _someone_else_s(self, what: str) -> None:
        """The operator's newer mission is on the aircraft: forget soarguide's edit (the journal is kept
        aside), and say so; the app takes it as an operator override."""
        self.foreign_mission = (f"the mission on the aircraft was changed by someone else (not soarguide's "
                                f"edit): {what}")
        self.last_outcome = f"refused: {self.foreign_mission}"
        log.warning("event=mission_not_ours note=%r", self.foreign_mission)
        self._original_mission, self._edit, self._upload_incomplete = None, None, False
        if self.journal_path and os.path.exists(self.journal_path):
            os.replace(self.journal_path, f"{self.journal_path}.superseded")

    def _operator_item_now(self) -> int:
        """The operator's item the aircraft would be on now, in the original mission's numbering: the item
        it was on at the divert while the divert waypoint is still ahead, or the one after the divert it
        flies now (ArduPlane goes on through the operator's items once the divert waypoint is passed)."""
        c = self.state.mission_current
        if self._edit is not None and c > self._divert_at:
            return c - 1
        return self._original_current

    @staticmethod
    def _real_item(item: int, n_items: int) -> int:
        """``item`` as an item of a mission of ``n_items`` that AUTO can fly: at least 1 (ArduPilot's home is
        item 0) and at most the last.  A larger value is what ArduPlane reports between an upload's
        MISSION_COUNT and its MISSION_SET_CURRENT (``AP_Mission::truncate`` leaves the running command's
        index past the new end; the emulator does the same), or telemetry not yet updated after soarguide's
        own hand-back: taken as it was, a divert would go in *after* the operator's last item, and ArduPlane
        changes to RTL when it reaches it (commands.cpp: mission complete)."""
        return min(max(1, item), max(1, n_items - 1))

    async def reaim_mission(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                            search_radius_m: float | None = None, may_fly: Any = None) -> bool:
        """ArduPilot: a waypoint toward the cloud inserted before the operator's current item, inside AUTO.

        ArduPilot keeps home as item 0 (AP_Mission), so the divert goes in at the operator's current item
        (at least 1), DO_JUMP targets at or after it move up by one, and it is made current by its own
        index (never 0, which ArduPilot maps to 1).  No mode command is sent: soarguide diverts only from
        AUTO (``vehicle.takeover_modes_ardupilot``), where making an item current is all a divert needs, so
        an RTL chosen by a person at any moment is never undone by a mode change of soarguide's.
        ``may_fly()`` (a ``Permission``) is asked again after the upload, right before the item is made
        current: the upload takes seconds, in which a person may take over.  The original mission and
        current item are kept for ``restore_mission``; the mission is downloaded before every edit, and
        one that is not soarguide's edit (a person uploaded a new route) is never replaced.
        """
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.plugins.mission_raw import MissionItem

        mission = MissionRawAsync(self._system)
        if self._original_mission is None and self.journal_path and journal.read(self.journal_path) is not None:
            # An earlier edit was never undone (see recover_journal): editing on top of it would lose the
            # operator's mission for good.
            self.last_outcome = f"refused: an earlier mission edit is not undone ({self.journal_path})"
            log.warning("event=reaim_refused reason=%r", self.last_outcome)
            return False
        on_board = await self._download(mission)
        if on_board is None:
            return False
        if self._original_mission is None:
            self._original_mission = on_board
            self._original_current = max(1, self.state.mission_current)
        elif self._not_ours(on_board):
            self._someone_else_s("not re-aimed")
            return False
        else:
            self._original_current = self._operator_item_now()
        original = self._original_mission
        if not original:
            log.warning("event=mission_empty (no home item; not diverting)")
            return False
        self._original_current = self._real_item(self._original_current, len(original))
        at = self._original_current
        log.info("event=reaim insert_at=%d mission_current=%d items=%d", at, self.state.mission_current, len(original))

        def renumbered(orig: Any, seq: int) -> Any:
            p1 = orig.param1
            if orig.command == 177 and int(p1) >= at:   # MAV_CMD_DO_JUMP: target moves with the insert
                p1 = float(int(p1) + 1)
            return MissionItem(seq, orig.frame, orig.command, 0, orig.autocontinue, p1, orig.param2,
                               orig.param3, orig.param4, orig.x, orig.y, orig.z, orig.mission_type)

        divert = MissionItem(*divert_item_fields(at, lat_deg, lon_deg, alt_rel_m, search_radius_m))
        items = [renumbered(o, i) for i, o in enumerate(original[:at])] + [divert] + [
            renumbered(o, i + 1) for i, o in enumerate(original[at:], start=at)]

        if self.journal_path:
            # On disk before every edit (the original once, the edit as it will be on board): a restart after
            # a crash puts the operator's mission back.
            journal.write(self.journal_path, journal.Journal(self.url, [journal.item_to_dict(o) for o in original],
                                                             self._original_current,
                                                             [journal.item_to_dict(i) for i in items],
                                                             [journal.item_to_dict(o) for o in on_board]))
        self._upload_incomplete = True   # until the autopilot has acknowledged the whole upload
        if not await self._command("MISSION_UPLOAD", lambda: self._transfer(lambda: mission.upload_mission(items)),
                                   MISSION_TRANSFER_TIMEOUT_S):
            return False
        self._upload_incomplete, self._edit, self._divert_at = False, items, at
        if may_fly is not None:
            permission = may_fly()
            if not permission.ok:
                self.last_outcome = f"not made current: {permission.reason}"
                log.warning("event=reaim_withheld reason=%r", permission.reason)
                return False
        ok = await self._command("MISSION_SET_CURRENT", lambda: mission.set_current_mission_item(at))
        return ok and await self._effect("MISSION_SET_CURRENT", lambda: self.state.mission_current == at,
                                         f"the vehicle did not make item {at} current")

    async def restore_mission(self) -> bool:
        """ArduPilot: put the saved mission back at the operator's item of now; the mode is left alone.

        No mode command is sent: in AUTO the restored mission simply continues, and a THERMAL climb that
        ArduSoar is flying goes on (ArduSoar returns to AUTO, now on the operator's mission, by itself).
        MAVSDK's start_mission would send AUTO plus MISSION_START and end that climb.  The mission on board
        is read first: already the operator's, nothing is sent; changed by someone else since soarguide's
        edit, it is left as it is (``foreign_mission``).  The current item is the one the aircraft would be
        on now (``_operator_item_now``), and exactly one item is flagged current, as MAVSDK requires.
        """
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.plugins.mission_raw import MissionItem

        original = self._original_mission
        if original is None:
            return True   # nothing was changed
        mission = MissionRawAsync(self._system)
        on_board = await self._download(mission)
        if on_board is None:
            return False
        if journal.same_items(on_board, original, skip_home=self._is_ardupilot()):
            self._forget_edit()
            return True
        if self._not_ours(on_board):
            self._someone_else_s("left as it is")
            return False
        current = self._real_item(self._operator_item_now(), len(original))
        items = journal.with_one_current(original, current, MissionItem)
        self._upload_incomplete = True
        if not await self._command("MISSION_RESTORE", lambda: self._transfer(lambda: mission.upload_mission(items)),
                                   MISSION_TRANSFER_TIMEOUT_S):
            return False
        self._upload_incomplete, self._edit = False, None
        if len(original) > 1 and not await self._command("MISSION_SET_CURRENT",
                                                         lambda: mission.set_current_mission_item(current)):
            # The operator's mission is back; only its item is not (said, and the restore counted as done:
            # sending the whole mission again would not help).
            log.warning("event=restore_current_failed current=%d", current)
        self._forget_edit()
        return True

    def _forget_edit(self) -> None:
        self._original_mission, self._edit, self._upload_incomplete = None, None, False
        if self.journal_path:
            journal.remove(self.journal_path)

    async def recover_journal(self, may_restore: Any = None) -> str | None:
        """At start (and on each tick while one waits): put back a mission soarguide left edited when it
        died; what was done, or None when there was nothing to do.

        Only on the same link the journal was written for, only while the aircraft still carries exactly
        soarguide's edit, and only when ``may_restore()`` allows it (armed, in the air, in a take-over mode):
        a restart on the ground or on a landing approach must not move the aircraft's current item.  Until
        then ``journal_waiting`` says why, and the journal stays.  The operator's item is the one the
        aircraft would be on now.
        """
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.plugins.mission_raw import MissionItem

        self.journal_waiting = None
        if not self.journal_path:
            return None
        j = journal.read(self.journal_path)
        if j is None:
            return None
        if j.url != self.url:
            stale = f"{self.journal_path}.stale"
            os.replace(self.journal_path, stale)
            return (f"a mission journal written for another link ({j.url}, this is {self.url}) may be another "
                    f"aircraft's: not touched ({stale})")
        mission = MissionRawAsync(self._system)
        on_board = await self._download(mission)
        if on_board is None:
            return f"a mission journal exists but the mission could not be read ({self.last_outcome}); left as it is"
        home = self._is_ardupilot()
        if journal.same_items(on_board, j.original, skip_home=home):
            journal.remove(self.journal_path)
            return "the operator's mission was already back on the aircraft; journal removed"
        # soarguide's edit, whole, or cut off part way by the crash (an upload written item by item).
        whole = journal.same_items(on_board, j.modified, skip_home=home)
        cut_off = not whole and j.previous is not None and journal.half_written(on_board, j.modified, j.previous,
                                                                                skip_home=home)
        if not (whole or cut_off):
            stale = f"{self.journal_path}.stale"
            os.replace(self.journal_path, stale)
            return f"the mission on the aircraft is neither soarguide's edit nor the original: not touched ({stale})"
        if may_restore is not None:
            permission = may_restore()
            if not permission.ok:
                self.journal_waiting = f"the operator's mission is restored once soarguide may command: {permission.reason}"
                return None
        self._original_mission = [MissionItem(**d) for d in j.original]
        self._original_current = j.current
        self._edit = [MissionItem(**d) for d in j.modified]
        self._upload_incomplete = cut_off
        self._divert_at = next((i for i, (a, b) in enumerate(zip(j.original, j.modified))
                                if not journal.same_item(a, b)), len(j.original))
        ok = await self.restore_mission()
        return ("the operator's mission, left edited by a soarguide that stopped mid-divert, is restored "
                "(at the item the aircraft would be on now)" if ok
                else f"restoring the operator's mission failed: {self.last_outcome}")
