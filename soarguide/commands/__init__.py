"""One module per ``soarguide`` sub-command; ``cli.py`` wires them up."""

from __future__ import annotations

import socket
import sys

# The exit codes every command follows (README, "Exit codes"; tests/test_exit_codes.py checks each row).
EXIT_OK = 0               # done (a service stopped by SIGTERM included, after its hand-back)
EXIT_FAILED = 1           # the run failed: no autopilot heard, another soarguide on the link, the simulator failed
EXIT_BAD_INPUT = 2        # bad input: configuration, arguments, a file that is not what it should be, a port taken
EXIT_INTERRUPTED = 130    # interrupted (Ctrl-C, SIGINT), after the same clean shutdown as SIGTERM


def port_problem(host: str, port: int, setting: str = "web.port") -> str | None:
    """Why a server cannot listen on host:port (checked before anything starts, so a service under
    systemd's Restart=on-failure does not connect to the vehicle and then loop), or None."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            return f"cannot listen on {host}:{port} ({exc.strerror}); choose another with {setting}"
    return None


def stopped(snapshot: dict) -> int:
    """Say in one line how a service run ended and what it left the aircraft doing; its exit code."""
    by = snapshot.get("stopped_by")
    print(f"soarguide: {'interrupted' if by == 'SIGINT' else 'stopped'}"
          f"{f' ({by})' if by and by != 'SIGINT' else ''}: {snapshot.get('shutdown') or 'done'}",
          file=sys.stderr, flush=True)
    return EXIT_INTERRUPTED if by == "SIGINT" else EXIT_OK


def bad_input(exc: Exception) -> int:
    """Say what is wrong with the input in one line on stderr; the exit code for bad input (2)."""
    from soarguide.evaluation.datasets import DatasetError
    prefix = "dataset error: " if isinstance(exc, DatasetError) else ""
    print(f"soarguide: {prefix}{exc}", file=sys.stderr)
    return EXIT_BAD_INPUT
