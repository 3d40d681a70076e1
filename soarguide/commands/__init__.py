"""One module per ``soarguide`` sub-command; ``cli.py`` wires them up."""

from __future__ import annotations

import sys

EXIT_BAD_INPUT = 2


def bad_input(exc: Exception) -> int:
    """Say what is wrong with the input in one line on stderr; the exit code for bad input (2)."""
    from soarguide.evaluation.datasets import DatasetError
    prefix = "dataset error: " if isinstance(exc, DatasetError) else ""
    print(f"soarguide: {prefix}{exc}", file=sys.stderr)
    return EXIT_BAD_INPUT
