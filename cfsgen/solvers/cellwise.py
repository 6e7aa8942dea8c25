"""Run a serial cell kernel over contiguous ranges of cells, one range per thread.

The hot kernels (the mechanics' element forces, the follower pressure, the
electrostatics' local stiffness) are serial numba functions of a cell range
``[first, stop)`` that write the rows of preallocated outputs and release
the GIL (``nogil=True``).  :func:`run` splits the cells into as many equal
ranges as numba's thread count (the count :mod:`cfsgen.threads` sets) and
runs them on a pool of threads.

Why not numba's ``parallel=True``: a ``prange`` loop has its body compiled
twice (typed inside the outer function, then again as the parallel
function), so on a cold cache these kernels compiled in more than twice
the time of their serial versions, most of a first run's one-off cost
(BENCHMARKS.md, "First run").  Each cell depends on nothing but its own
inputs, so the outputs are bitwise those of one serial call, for every
thread count (``test_cellwise.py``).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numba
import numpy as np

__all__ = ["ranges", "run"]

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_workers = 0


def ranges(n_cells: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous ranges ``(first, stop)`` covering ``range(n_cells)``, sizes differing by at most one.

    Fewer ranges when there are fewer cells than parts; none for no cells.
    """
    parts = max(1, min(int(parts), int(n_cells)))
    edges = np.linspace(0, n_cells, parts + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _executor(workers: int) -> ThreadPoolExecutor:
    """The shared pool, grown to at least ``workers`` threads (never shrunk: idle threads cost nothing)."""
    global _pool, _pool_workers
    with _lock:
        if _pool is None or _pool_workers < workers:
            old = _pool
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cfsgen-cells")
            _pool_workers = workers
            if old is not None:
                old.shutdown(wait=False)
        return _pool


def run(kernel: Callable[[int, int], object], n_cells: int, threads: int | None = None) -> None:
    """Call ``kernel(first, stop)`` on every range of :func:`ranges`, in parallel; return when all are done.

    ``threads`` defaults to numba's thread count in the calling thread
    (``numba.get_num_threads()``, which :mod:`cfsgen.threads` sets).  The
    calling thread runs the first range itself; with one thread, or one
    cell, no pool is used.  An exception in any range is raised here.
    """
    n = numba.get_num_threads() if threads is None else int(threads)
    parts = ranges(n_cells, n)
    if len(parts) <= 1:
        for first, stop in parts:
            kernel(first, stop)
        return
    pool = _executor(len(parts) - 1)
    futures = [pool.submit(kernel, first, stop) for first, stop in parts[1:]]
    try:
        kernel(*parts[0])
    finally:
        for f in futures:  # wait for every range, even if this one failed
            f.exception()
    for f in futures:
        f.result()
