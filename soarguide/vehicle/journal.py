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


def same_items(a: list[Any], b: list[Any]) -> bool:
    """Equal item by item, ignoring which one is flagged current (that is state, not content)."""
    def key(it: Any) -> tuple:
        d = it if isinstance(it, dict) else item_to_dict(it)
        return tuple("nan" if isinstance(d[f], float) and d[f] != d[f] else
                     (round(d[f], 4) if isinstance(d[f], float) else d[f]) for f in FIELDS if f != "current")
    return len(a) == len(b) and all(key(x) == key(y) for x, y in zip(a, b))


@dataclass
class Journal:
    url: str
    original: list[dict[str, Any]]
    current: int
    modified: list[dict[str, Any]]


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
        return Journal(str(d["url"]), list(d["original"]), int(d["current"]), list(d["modified"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"mission journal {path} is damaged: {exc}") from None


def remove(path: str | Path) -> None:
    try:
        Path(path).unlink()
    except FileNotFoundError:
        pass
