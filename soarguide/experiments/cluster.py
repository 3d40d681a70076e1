"""Monte Carlo flights on an existing Dask distributed cluster (``--scheduler ADDRESS``).

The local process pool stays the default; a sweep that outgrows one
machine points ``--scheduler`` at a running ``dask scheduler`` (for example
``tcp://10.0.0.5:8786``) whose workers have soarguide installed.  Results
come back in job order, so a seed gives the same figures as locally.
``distributed`` is an optional dependency (the ``sweep`` extra).
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

from soarguide.settings import ConfigError

T = TypeVar("T")
R = TypeVar("R")
CONNECT_TIMEOUT_S = 5.0


def dask_map(fn: Callable[[T], R], jobs: Sequence[T], scheduler: str,
             progress: Callable[[int], None] | None = None) -> list[R]:
    """``[fn(job) for job in jobs]`` on the cluster at ``scheduler``; ConfigError when it cannot be used."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs Dask distributed: pip install 'soarguide[sweep]'") from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
    try:
        futures = client.map(fn, list(jobs), pure=False)
        order = {f.key: i for i, f in enumerate(futures)}
        out: list[R | None] = [None] * len(futures)
        for fut in as_completed(futures):
            out[order[fut.key]] = fut.result()
            if progress:
                progress(1)
        return out  # type: ignore[return-value]
    finally:
        client.close()
