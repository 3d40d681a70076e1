"""The operator's mission on disk while soarguide has edited it.

Written (atomically: temporary file, fsync, rename) before the first edit of
the mission on the aircraft, removed once the original is back.  If
soarguide dies mid-divert, the next start finds it and puts the original
back, but only when the aircraft still carries soarguide's edit: a mission
the operator has changed since is never overwritten.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
          "x", "y", "z", "mission_type")


def item_to_dict(item: Any) -> dict[str, Any]:
    return {f: getattr(item, f) for f in FIELDS}


# MAVLink frames by what they mean for an altitude (MAV_FRAME): ArduPilot reads an item uploaded in frame 6
# (GLOBAL_RELATIVE_ALT_INT) back in frame 3 (GLOBAL_RELATIVE_ALT), frames 0 and 5 as 0, terrain as 10
# (AP_Mission::mission_cmd_to_mavlink_int), so a frame is compared by its altitude reference, not its number.
ALTITUDE_REFERENCE = {0: "amsl", 5: "amsl", 3: "relative", 6: "relative", 10: "terrain", 11: "terrain"}
NAV_LAST = 95   # MAV_CMD_NAV_LAST: the frame of a command above it (DO_JUMP, ...) carries no meaning


ALTITUDE_TOLERANCE_M = 0.02   # ArduPilot keeps whole centimetres, cut toward zero from a float32 (AP_Mission::
                              # mavlink_int_to_mission_cmd: 629.16 m goes out as 629.15997 and comes back 629.15)


def item_meaning(item: Any) -> tuple:
    """What an item does, apart from its altitude, in a form that survives a firmware's round trip: the
    command, where (x, y to the 1e-7 degree they are sent in), with which altitude reference, and its
    parameters to float32 precision.  ``seq`` and ``current`` are left out (position and state, not
    content); the altitude is compared with ``ALTITUDE_TOLERANCE_M`` (``same_item``)."""
    d = item if isinstance(item, dict) else item_to_dict(item)
    command = int(d["command"])
    reference = ALTITUDE_REFERENCE.get(int(d["frame"]), int(d["frame"])) if command <= NAV_LAST else "-"

    def num(v: Any, digits: int) -> Any:
        v = float(v)
        return "nan" if v != v else round(v, digits)
    params = tuple(num(d[f], 4) for f in ("param1", "param2", "param3", "param4"))
    return (command, reference, int(d["autocontinue"]), params, int(d["x"]), int(d["y"]), int(d.get("mission_type", 0)))


def _altitude(item: Any) -> float:
    return float(item["z"] if isinstance(item, dict) else item.z)


def same_item(a: Any, b: Any) -> bool:
    """The same item by meaning (``item_meaning``), altitudes within ``ALTITUDE_TOLERANCE_M``."""
    return item_meaning(a) == item_meaning(b) and abs(_altitude(a) - _altitude(b)) <= ALTITUDE_TOLERANCE_M


def same_items(a: list[Any], b: list[Any], skip_home: bool = False) -> bool:
    """The same mission by meaning (``same_item``), item by item.  ``skip_home``: ArduPilot's item 0 is
    home, which the firmware rewrites whenever home moves (AP_Mission::write_home_to_storage): not the
    operator's content."""
    start = 1 if skip_home else 0
    return len(a) == len(b) and all(same_item(x, y) for x, y in zip(a[start:], b[start:]))


def with_one_current(items: list[Any], current: int, make: Any) -> list[Any]:
    """``items`` with exactly one flagged ``current`` (at ``current``, clamped to the list): MAVSDK refuses
    to upload a mission that has none (CURRENT_INVALID), and ArduPilot's download flags none
    (MissionItemProtocol_Waypoints::get_item).  ``make(**fields)`` builds an item."""
    if not items:
        return []
    at = min(max(0, current), len(items) - 1)
    out = []
    for i, it in enumerate(items):
        d = item_to_dict(it) if not isinstance(it, dict) else dict(it)
        d["seq"], d["current"] = i, int(i == at)
        out.append(make(**d))
    return out


@dataclass
class Journal:
    url: str
    original: list[dict[str, Any]]
    current: int
    modified: list[dict[str, Any]]            # the edit being uploaded
    previous: list[dict[str, Any]] | None = None   # the mission on board just before that upload


def half_written(on_board: list[Any], new: list[Any], previous: list[Any], skip_home: bool = False) -> bool:
    """Whether ``on_board`` is what an upload of ``new`` over ``previous`` leaves when it stops part way on a
    firmware that writes items as they arrive (ArduPilot: MISSION_COUNT truncates to the new count, then
    each item replaces or appends its slot): every item is the new one or the previous one at its index,
    and its length lies between the two's."""
    lo, hi = sorted((len(previous), len(new)))
    if not lo <= len(on_board) <= hi:
        return False
    start = 1 if skip_home else 0
    for i in range(start, len(on_board)):
        ok_new = i < len(new) and same_item(on_board[i], new[i])
        ok_prev = i < len(previous) and same_item(on_board[i], previous[i])
        if not (ok_new or ok_prev):
            return False
    return True


def write(path: str | Path, journal: Journal) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w") as f:
        json.dump(journal.__dict__, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read(path: str | Path) -> Journal | None:
    """The journal, or None when there is none; a damaged file raises ValueError naming it."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text())
        previous = d.get("previous")
        return Journal(str(d["url"]), list(d["original"]), int(d["current"]), list(d["modified"]),
                       None if previous is None else list(previous))
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"mission journal {path} is damaged: {exc}") from None


def remove(path: str | Path) -> None:
    try:
        Path(path).unlink()
    except FileNotFoundError:
        pass
