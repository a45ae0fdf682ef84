"""BLAS on one thread, for the small matrix products of a hot loop.

The products there are tiny (six to a few dozen columns); a BLAS pool's idle threads only spin against the
compiled kernels' threads or another process's, which on two cores halves the speed of what follows. A
``threadpoolctl.threadpool_limits`` looks the loaded libraries up each time it is entered (about 1 ms, a
twentieth of a 2 s play on the linear rig); the one controller here looks them up once, after numpy's and
scipy's BLAS are both loaded, as threadpoolctl advises, and each limit then costs some 20 us.
"""

from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def _controller():
    import numpy  # noqa: F401  (numpy's and scipy's BLAS loaded before the controller looks for them)
    import scipy.linalg  # noqa: F401
    from threadpoolctl import ThreadpoolController
    return ThreadpoolController()


def one_blas_thread():
    """A context manager in which every loaded BLAS runs on one thread (restored on leaving it)."""
    return _controller().limit(limits=1, user_api="blas")
