"""Process settings that keep a server's threads in real time: one BLAS thread, a short GIL switch interval."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

from threadpoolctl import threadpool_limits


def limit_blas() -> threadpool_limits:
    """One BLAS thread for every BLAS library the process uses, numpy's and scipy's own.

    The matrices here are 5x5: a second BLAS thread buys nothing and, spinning after
    every call (stability checks), takes half of the other core from the live sessions.
    threadpoolctl limits only the libraries already loaded, so scipy's is loaded first."""
    import scipy.linalg  # noqa: F401  (loads scipy's bundled OpenBLAS)

    return threadpool_limits(limits=1, user_api="blas")


@contextmanager
def paced(switch_interval: float) -> Iterator[None]:
    """While inside: one BLAS thread, and threads waiting for the GIL get it within ``switch_interval`` s."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(switch_interval)
    limit = limit_blas()
    try:
        yield
    finally:
        sys.setswitchinterval(previous)
        limit.restore_original_limits()
