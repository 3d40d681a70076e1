"""A wheel carries everything soarguide reads at run time (the full install is `.ci/wheel-check`)."""

import subprocess
import sys
import zipfile
from pathlib import Path

from soarguide.resources import shipped_path, shipped_root

REPO = Path(__file__).resolve().parents[1]


def test_the_wheel_ships_config_web_plugins_and_models(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(REPO)],
                   check=True, capture_output=True, timeout=300)
    wheel = next(tmp_path.glob("soarguide-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"soarguide/_share/{p.relative_to(REPO).as_posix()}"
                for folder in ("config", "web", "plugins") for p in (REPO / folder).rglob("*")
                if p.is_file() and "__pycache__" not in p.parts}
    assert expected and not expected - names, sorted(expected - names)
    assert "soarguide/data/samples/cumulus.jpg" in names


def test_a_checkout_reads_its_own_folders():
    assert shipped_root() == REPO
    assert shipped_path("config/worlds/default.toml").is_file()
