"""One way to fan work out over the machine's cores (evaluation, training, Monte Carlo)."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable, TypeVar

import cv2

T = TypeVar("T")
R = TypeVar("R")


def _worker_init() -> None:
    # One OpenCV thread per worker: the pool already uses every core.
    cv2.setNumThreads(1)


def parallel_map(fn: Callable[[T], R], jobs: Iterable[T], workers: int | None = None,
                 progress: Callable[[int], None] | None = None, chunksize: int = 4,
                 min_jobs: int = 8) -> list[R]:
    """``[fn(job) for job in jobs]`` in order, in a process pool across the machine's cores.

    ``fn`` must be a module-level function (it is pickled by name).  Fewer
    than ``min_jobs`` jobs, or ``workers == 1``, run in this process.
    ``progress(1)`` is called after each job.
    """
    jobs = list(jobs)
    workers = workers or os.cpu_count() or 1
    out: list[R] = []
    if workers == 1 or len(jobs) < min_jobs:
        for job in jobs:
            out.append(fn(job))
            if progress:
                progress(1)
        return out
    # forkserver, not fork: forking a process whose OpenCV/BLAS threads hold
    # locks can deadlock the children (seen here under pytest).
    ctx = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, mp_context=ctx) as pool:
        for result in pool.map(fn, jobs, chunksize=chunksize):
            out.append(result)
            if progress:
                progress(1)
    return out
