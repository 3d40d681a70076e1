"""One soarguide per vehicle link: a second one on the same link refuses to start.

Two instances on one link would each send their own diverts.  The lock is an
flock on a file named after the link URL in the temporary directory; the
kernel drops it when the process dies, so a crashed instance never blocks
the next start.
"""

from __future__ import annotations

import fcntl
import os
import re
import tempfile
from pathlib import Path
from typing import IO


class LinkInUse(RuntimeError):
    pass


def lock_path(url: str) -> Path:
    return Path(tempfile.gettempdir()) / f"soarguide-link-{re.sub(r'[^A-Za-z0-9]+', '_', url)}.lock"


def acquire(url: str) -> IO:
    """Hold the link's lock for the life of the returned file; LinkInUse when another process has it."""
    path = lock_path(url)
    f = open(path, "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise LinkInUse(f"another soarguide is already using the vehicle link {url} (lock {path}); "
                        "stop it first, or give this one its own link") from None
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f
