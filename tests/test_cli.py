"""The command line itself: what ``--help`` and ``--version`` cost, and that every command still parses."""

import subprocess
import sys

import pytest

from soarguide.cli import COMMANDS, build_parser

HEAVY = ("cv2", "numpy", "scipy", "filterpy", "mavsdk", "aiohttp", "pymavlink", "tqdm")


@pytest.mark.parametrize("argv", [["--help"], ["--version"]])
def test_help_and_version_import_nothing_heavy(argv):
    """``soarguide --help`` took 5.7-7.2 s on a busy machine when every command's module (OpenCV, MAVSDK,
    SciPy through filterpy) was imported to build the parser.  Checked by what is imported, not by a
    stopwatch (benchmarks/bench_startup.py prints the time)."""
    code = ("import sys\nfrom soarguide.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n    pass\n"
            "print('HEAVY:' + ','.join(m for m in %r if m in sys.modules))" % (argv, HEAVY))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "HEAVY:", f"imported for {argv}: {out.stdout.strip()[-200:]}"
    if argv == ["--version"]:
        assert out.stdout.startswith("soarguide ")


def test_every_command_builds_its_arguments_when_named():
    for name in COMMANDS:
        parser = build_parser([name, "--help"])
        sub = next(a for a in parser._actions if a.dest == "command")
        own = [a.dest for a in sub.choices[name]._actions]
        assert {"config", "overrides", "log_level"} <= set(own)
    full = build_parser()         # all of them at once (as the docs generator sees them)
    sub = next(a for a in full._actions if a.dest == "command")
    assert set(sub.choices) == set(COMMANDS)
