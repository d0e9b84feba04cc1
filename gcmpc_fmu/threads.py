"""One BLAS thread for the control loop.

The controller and the bench work on matrices of size 2 to 100. Multi-threaded OpenBLAS spends
far longer waking its threads than computing on them: a 3x3 ``scipy.linalg.expm`` took 2.7 ms
with two threads and 11 us with one on the 2-core CI machine (``python -m testbench.perf
bench`` shows the effect on a whole run). The loop therefore runs inside :func:`single_blas_thread`,
which limits the BLAS pools at run time with threadpoolctl (so it works whatever imported numpy
first) and restores them afterwards.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Run the enclosed block with every BLAS library limited to one thread."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
