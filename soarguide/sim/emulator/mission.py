"""The mission store and the MAVLink mission protocol (upload, download, clear, set current).

The protocol is the same on both firmwares (MISSION_COUNT, MISSION_REQUEST_INT,
MISSION_ITEM_INT, MISSION_ACK); the rules that differ come from the
personality (``Personality.mission_*``):

- ArduPilot keeps home as item 0 (``AP_Mission::read_cmd_from_storage``
  returns home for index 0; an uploaded item 0 is not stored as a command),
  so a download always starts with home and a clear leaves one item;
- ArduPilot maps MISSION_SET_CURRENT 0 to 1 (``AP_Mission::set_current_cmd``:
  "if index is zero then the user wants to completely restart the mission");
- ArduPilot rejects NaN in params it does not allow to be NaN
  (``AP_Mission::sanity_check_params``: only param4 of NAV_WAYPOINT, NAV_LAND
  and NAV_TAKEOFF may be NaN) with MAV_MISSION_INVALID_PARAMn;
- ArduPilot writes an upload into the live mission as it arrives: MISSION_COUNT
  truncates the stored mission to the new count at once
  (``MissionItemProtocol_Waypoints::truncate`` -> ``AP_Mission::truncate``), and
  each item replaces or appends its slot (``replace_item`` / ``append_item``),
  so a transfer that stops half way leaves a half-written mission flying;
- ArduPilot flies a copy of its current navigation command (``AP_Mission::_nav_cmd``),
  loaded when the command starts: "replacing the current active command will
  have no effect until the command is restarted" (``AP_Mission::replace_cmd``),
  ``truncate`` only lowers ``_cmd_total`` and leaves the running command (and
  its index, which MISSION_CURRENT reports) alone, and ``set_current_cmd`` or
  ``resume`` (entering AUTO) reload it from storage, its progress anew;
- ArduPilot's download is not what was uploaded: ``get_item``
  (``MissionItemProtocol_Waypoints.cpp``) flags an item ``current`` by comparing
  its *command id* with the current index (true only by accident), and
  ``AP_Mission::mission_cmd_to_mavlink_int`` reports relative-altitude items in
  MAV_FRAME_GLOBAL_RELATIVE_ALT (3, whatever the INT frame they came in), home
  and non-navigation commands in MAV_FRAME_GLOBAL (0), altitudes from the
  stored ``Location``'s centimetres (``ardupilot_download_form``);
- PX4 stores an upload in a second buffer and switches to it only when the
  last item is in (``mavlink_mission.cpp``: the dataman's other mission slot),
  so a transfer that stops half way leaves the old mission whole.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

NAV_WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mav.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TURNS = mav.MAV_CMD_NAV_LOITER_TURNS
NAV_RETURN_TO_LAUNCH = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = mav.MAV_CMD_NAV_LAND
NAV_TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
DO_JUMP = mav.MAV_CMD_DO_JUMP
NAV_LAST = 95  # MAV_CMD_NAV_LAST: commands up to here are navigation commands (AP_Mission::is_nav_cmd)

GLOBAL_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
RELATIVE_FRAMES = {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT as stored (x, y in degE7; z in m in ``frame``)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    @classmethod
    def from_msg(cls, m) -> "MissionItem":
        x, y = m.x, m.y
        if m.get_type() == "MISSION_ITEM":   # legacy float form: degrees
            x, y = int(round(m.x * 1e7)), int(round(m.y * 1e7))
        return cls(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3, m.param4,
                   x, y, m.z, getattr(m, "mission_type", 0))

    def is_nav(self) -> bool:
        return self.command <= NAV_LAST

    def alt_amsl(self, home_amsl_m: float) -> float:
        return self.z + home_amsl_m if self.frame in RELATIVE_FRAMES else self.z


def ardupilot_stored(item: MissionItem) -> MissionItem:
    """The item as ArduPilot keeps it: altitude in whole centimetres, cut toward zero (``Location::alt`` is
    an int32 of cm set by ``cmd.content.location.alt = packet.z * 100.0f`` in
    ``AP_Mission::mavlink_int_to_mission_cmd``)."""
    return replace(item, z=math.trunc(float(np.float32(item.z) * np.float32(100.0))) / 100.0)


def ardupilot_download_form(item: MissionItem, current_index: int) -> MissionItem:
    """The item as ArduPilot's download sends it (``MissionItemProtocol_Waypoints::get_item`` and
    ``AP_Mission::mission_cmd_to_mavlink_int``): relative frames as MAV_FRAME_GLOBAL_RELATIVE_ALT (3),
    home and non-navigation commands as MAV_FRAME_GLOBAL (0), and ``current`` set where the command id
    happens to equal the current index (the firmware's comparison, so in practice no item is flagged)."""
    if item.seq == 0 or not item.is_nav():
        frame = mav.MAV_FRAME_GLOBAL
    elif item.frame in RELATIVE_FRAMES:
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
    elif item.frame in (mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL):
        frame = mav.MAV_FRAME_GLOBAL
    elif item.frame in (mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
        frame = mav.MAV_FRAME_GLOBAL_TERRAIN_ALT
    else:
        frame = item.frame
    return replace(item, frame=frame, current=int(item.command == current_index))


def check_params_ardupilot(item: MissionItem) -> int:
    """MAV_MISSION_ACCEPTED or MAV_MISSION_INVALID_PARAMn (AP_Mission::sanity_check_params)."""
    nan_ok = {3} if item.command in (NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF) else set()
    for i, value in enumerate((item.param1, item.param2, item.param3, item.param4)):
        if i not in nan_ok and math.isnan(value):
            return mav.MAV_MISSION_INVALID_PARAM1 + i
    return mav.MAV_MISSION_ACCEPTED


class MissionStore:
    """The items on the vehicle, its current item and how far DO_JUMPs have run."""

    def __init__(self, home_item_zero: bool) -> None:
        self.home_item_zero = home_item_zero
        self.items: list[MissionItem] = []
        self.current = 0
        self.jumps_done: dict[int, int] = {}
        self.home_item: MissionItem | None = None
        self.cleared = False     # ArduPilot after a clear: _cmd_total 0, so a download counts no item at all
        # The navigation item being flown, as loaded when it started (ArduPilot's _nav_cmd; see the module's
        # docstring).
        self.running: MissionItem | None = None

    # -- what a download sees
    def listing(self) -> list[MissionItem]:
        if not self.home_item_zero:
            return list(self.items)
        home = self.home_item or MissionItem(0, mav.MAV_FRAME_GLOBAL, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
        return [replace(home, seq=0, current=int(self.current == 0))] + [
            replace(it, seq=i + 1, current=int(self.current == i + 1)) for i, it in enumerate(self.items)]

    def count(self) -> int:
        if self.home_item_zero and self.cleared and not self.items:
            return 0     # AP_Mission::clear -> truncate(0): not even home is counted
        return len(self.items) + (1 if self.home_item_zero else 0)

    def item(self, seq: int) -> MissionItem | None:
        """The item as stored at ``seq`` in this firmware's numbering."""
        k = seq - 1 if self.home_item_zero else seq
        if self.home_item_zero and seq == 0:
            return self.listing()[0]
        return self.items[k] if 0 <= k < len(self.items) else None

    # -- the item being flown
    def active_item(self) -> MissionItem | None:
        """What the vehicle flies at ``current``: ArduPilot its loaded copy, whatever storage holds now; PX4
        the stored item."""
        if self.home_item_zero and self.running is not None and self.running.seq == self.current:
            return self.running
        return self.item(self.current)

    def needs_start(self) -> bool:
        """True when the item at ``current`` has not been started: a new index, a reload, or (PX4, which reads
        its items afresh) another item at that index."""
        if self.running is None or self.running.seq != self.current:
            return True
        return not self.home_item_zero and self.running != self.item(self.current)

    def start_current(self) -> None:
        """The item at ``current`` starts (``AP_Mission::start_command``): loaded from storage."""
        self.running = self.item(self.current)

    def resume(self) -> None:
        """Entering AUTO / MISSION (``AP_Mission::resume``): the current command reloaded from storage and
        restarted; when storage no longer holds its index ("it is illogical to ever resume flying to a
        command that has been excluded from the current mission") the mission starts from its first item."""
        if not self.first_seq <= self.current <= self.last_seq:
            self.current = self.first_seq
            self.jumps_done.clear()
        self.running = None

    # -- changes
    def replace_all(self, uploaded: list[MissionItem], current: int | None = None) -> None:
        """The whole mission at once (PX4 at the last item; the Monte Carlo's edits).  ``current``: the item
        the upload flagged current, which PX4 makes the active one (mavlink_mission.cpp
        ``_transfer_current_seq``); None: the first."""
        self.cleared = False
        body = uploaded[1:] if self.home_item_zero else uploaded
        self.items = [replace(it, seq=i + (1 if self.home_item_zero else 0)) for i, it in enumerate(body)]
        self.jumps_done.clear()
        self.running = None
        first = 1 if self.home_item_zero else 0
        self.current = first if self.items else 0
        if current is not None and 0 <= current < len(self.items):
            self.current = current

    def truncate(self, count: int) -> None:
        """ArduPilot on MISSION_COUNT (``AP_Mission::truncate``): keep at most ``count`` items, home included.
        Only the count changes: the running command flies on, its index possibly past the new end, until it
        completes (then the mission does, at the end of storage) or is restarted."""
        keep = max(0, count - (1 if self.home_item_zero else 0))
        if len(self.items) > keep:
            self.items = self.items[:keep]

    def write_item(self, seq: int, item: MissionItem) -> None:
        """ArduPilot on each MISSION_ITEM_INT of an upload: replace the slot or append (``replace_item`` /
        ``append_item``); an uploaded item 0 does not replace home."""
        if self.home_item_zero and seq == 0:
            return
        k = seq - 1 if self.home_item_zero else seq
        stored = replace(item, seq=seq)
        self.cleared = False
        if k < len(self.items):
            self.items[k] = stored
        else:
            self.items.append(stored)

    def upload_complete(self) -> None:
        """The last item of an ArduPilot upload is in: DO_JUMP counters start afresh.  The current index is
        left where it is (``MissionItemProtocol_Waypoints::complete`` only reports "Flight plan received")."""
        self.jumps_done.clear()

    def clear(self) -> None:
        self.cleared = True
        self.items = []
        self.jumps_done.clear()
        self.current = 0
        self.running = None

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: False when ``seq`` is not a valid item."""
        if self.home_item_zero:
            # AP_Mission::set_current_cmd: index 0 means restart, i.e. item 1; a mission of home alone
            # (_cmd_total == 1) or an index past the end is refused.
            if seq >= self.count() or self.count() == 1:
                return False
            if seq == 0:
                seq = 1
                self.jumps_done.clear()
        elif not 0 <= seq < len(self.items):
            return False
        self.current = seq
        self.running = None    # set_current_cmd: nav_cmd_loaded = false, the item restarts from storage
        return True

    @property
    def first_seq(self) -> int:
        return 1 if self.home_item_zero else 0

    @property
    def last_seq(self) -> int:
        return self.count() - 1


@dataclass
class Upload:
    """An upload in progress on one link."""
    count: int
    mission_type: int
    received: list
    sysid: int
    compid: int
    last_activity: float
    last_request: float = 0.0     # when the item it waits for was last asked for

    def next_seq(self) -> int:
        return len(self.received)

    def stale(self, timeout_s: float) -> bool:
        """No item for ``timeout_s`` (the personality's ``mission_upload_timeout_s``)."""
        return time.monotonic() - self.last_activity > timeout_s
