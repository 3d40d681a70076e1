"""Where the shipped ``config/``, ``web/`` and ``plugins/`` folders are, in a checkout and in an install.

In a source checkout (and an editable install) they sit at the top of the repository, beside the
``soarguide`` package.  A wheel carries the same folders inside the package as ``soarguide/_share/``
(pyproject's ``package-dir`` mapping), found here through ``importlib.resources``.  Everything that reads a
shipped file (models, worlds, scenarios, the dashboard, the bundled plugins) asks ``shipped_path``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

SHIPPED_FOLDERS = ("config", "web", "plugins")


def shipped_root() -> Path:
    """The folder that holds ``config/``, ``web/`` and ``plugins/``: ``soarguide/_share`` in a wheel install,
    the repository root in a checkout."""
    packaged = Path(str(importlib.resources.files("soarguide"))) / "_share"
    if (packaged / "config").is_dir():
        return packaged
    return Path(__file__).resolve().parents[1]


def shipped_path(relative: str | Path) -> Path:
    """A shipped file or folder, e.g. ``shipped_path("config/worlds/default.toml")``."""
    return shipped_root() / relative


def resolve_user_path(name: str | Path) -> Path:
    """A path a user typed: as given when it exists (relative to the working directory), else the shipped
    file of that name (so ``--config config/paper.toml`` works from any folder); when neither exists the
    path as given, so the error names what was typed."""
    path = Path(name).expanduser()
    if path.is_absolute() or path.exists():
        return path
    shipped = shipped_path(path)
    return shipped if shipped.exists() else path
