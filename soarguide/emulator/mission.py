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
- PX4 stores items 0..N-1 as they come (``mavlink_mission.cpp``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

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
ITEM_TIMEOUT_S = 2.0   # a transfer with no progress for this long is abandoned (both firmwares time out)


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

    # -- what a download sees
    def listing(self) -> list[MissionItem]:
        if not self.home_item_zero:
            return list(self.items)
        home = self.home_item or MissionItem(0, mav.MAV_FRAME_GLOBAL, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
        return [replace(home, seq=0, current=int(self.current == 0))] + [
            replace(it, seq=i + 1, current=int(self.current == i + 1)) for i, it in enumerate(self.items)]

    def count(self) -> int:
        return len(self.items) + (1 if self.home_item_zero else 0)

    def item(self, seq: int) -> MissionItem | None:
        """The item as stored at ``seq`` in this firmware's numbering."""
        k = seq - 1 if self.home_item_zero else seq
        if self.home_item_zero and seq == 0:
            return self.listing()[0]
        return self.items[k] if 0 <= k < len(self.items) else None

    # -- changes
    def replace_all(self, uploaded: list[MissionItem]) -> None:
        body = uploaded[1:] if self.home_item_zero else uploaded
        self.items = [replace(it, seq=i + (1 if self.home_item_zero else 0)) for i, it in enumerate(body)]
        self.jumps_done.clear()
        first = 1 if self.home_item_zero else 0
        self.current = first if self.items else 0

    def clear(self) -> None:
        self.items = []
        self.jumps_done.clear()
        self.current = 0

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

    def next_seq(self) -> int:
        return len(self.received)

    def stale(self) -> bool:
        return time.monotonic() - self.last_activity > ITEM_TIMEOUT_S
