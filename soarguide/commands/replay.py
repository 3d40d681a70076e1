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

from soarguide.settings import Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="a flight recording (JSON lines)")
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


def run(args: argparse.Namespace, settings: Settings) -> int:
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
    return 0
