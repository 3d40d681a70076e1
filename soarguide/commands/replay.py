"""``soarguide replay FILE``: read a flight recording back (flight_recorder JSON lines).

Prints a summary (or, with ``--json``, every record as one JSON array).  A
last line cut short by a killed process is reported and skipped: everything
before it is kept.  A file that is not a recording (it does not open with a
``start`` record) is one error line and exit code 2.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

from soarguide.settings import Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", nargs="?", default=None,
                        help="a flight recording (JSON lines) or a folder of them; default: the newest in "
                             "app.recordings_dir")
    parser.add_argument("--json", action="store_true", help="print the records as a JSON array")


def read_recording(path: str) -> tuple[list[dict], list[str]]:
    records, problems = [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for n, line in enumerate(fh, start=1):
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                problems.append(f"{path}:{n}: not a complete JSON record (skipped)")
                continue
            if isinstance(rec, dict):
                records.append(rec)
            else:
                problems.append(f"{path}:{n}: not a JSON object (skipped)")
    return records, problems


def newest_recording(folder: Path) -> Path | None:
    files = [p for p in folder.glob("*.jsonl") if p.is_file()]
    return max(files, key=lambda p: p.stat().st_mtime) if files else None


def last_session(records: list[dict]) -> tuple[list[dict], int]:
    """The records of the file's last session (files written before one-file-per-session appended them)."""
    starts = [i for i, r in enumerate(records) if r.get("type") == "start"]
    return (records[starts[-1]:] if starts else records), len(starts)


def run(args: argparse.Namespace, settings: Settings) -> int:
    target = Path(args.file) if args.file else Path(settings.app.recordings_dir).expanduser()
    if target.is_dir():
        newest = newest_recording(target)
        if newest is None:
            print(f"soarguide: no flight recordings (*.jsonl) in {target}", file=sys.stderr)
            return 2
        target = newest
    args.file = str(target)
    try:
        records, problems = read_recording(args.file)
    except OSError as exc:
        print(f"soarguide: cannot read {args.file}: {exc.strerror}", file=sys.stderr)
        return 2
    if not records or records[0].get("type") != "start":
        # A flight recording opens with its "start" record (plugins/flight_recorder.py); anything else is
        # some other file: one line, exit 2, rather than a line per unreadable line.
        print(f"soarguide: {args.file} is not a soarguide flight recording (it does not begin with a "
              f"start record)", file=sys.stderr)
        return 2
    for p in problems:
        print(f"soarguide: {p}", file=sys.stderr)
    records, sessions = last_session(records)
    session = records[0].get("session") or Path(args.file).stem
    note = f" (the last of {sessions} sessions in this file)" if sessions > 1 else ""
    print(f"soarguide: reading session {session} from {args.file}{note}", file=sys.stderr)
    if args.json:
        print(json.dumps(records))
        return 0
    kinds = collections.Counter(r.get("type", "?") for r in records)
    times = [r["t"] for r in records if isinstance(r.get("t"), (int, float))]
    states = [r["state"] for r in records if r.get("type") == "guidance"]
    changes = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    alts = [r["alt_rel_m"] for r in records if r.get("type") == "vehicle" and r.get("alt_rel_m") is not None]
    print(f"{args.file}: {len(records)} records ({', '.join(f'{k} {v}' for k, v in sorted(kinds.items()))})")
    if times:
        print(f"flight time covered: {min(times):.0f} to {max(times):.0f} s")
    if alts:
        print(f"altitude: {min(alts):.0f} to {max(alts):.0f} m")
    if changes:
        print("guidance: " + " -> ".join(changes))
    for r in records:
        if r.get("type") == "transition":   # why, in the guidance's own words
            print(f"  t={r.get('t', 0):.0f} s {r.get('from')} -> {r.get('to')}: {r.get('reason')}")
    return 0
