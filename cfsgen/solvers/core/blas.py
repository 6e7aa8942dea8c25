"""BLAS held at one thread for a block: where threads would cost time or change the last bits.

Two places need it.  A BLAS call from inside the cell kernels' threads
(:mod:`cfsgen.solvers.core.cellwise`) must not start BLAS's own pool on the
cores those threads already use.  And a dense factorisation or product whose
last bits must not depend on the thread count (the surface boundary elements'
LU and corrections: the same data from any process, whatever its threads)
must run on one: OpenBLAS splits such work by thread count, and its sums
with it (measured: 5e-16 relative between one and two threads).
"""

from __future__ import annotations

import functools
from contextlib import contextmanager
from typing import Iterator

__all__ = ["single_threaded_blas"]


@functools.cache
def _controller():
    """threadpoolctl's view of the loaded BLAS libraries (made once: inspecting them costs milliseconds)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with every loaded BLAS on one thread; the caller's counts come back after."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
