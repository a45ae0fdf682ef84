"""Quadrature on uniform samples: the rules the exact planner integrates with.

* Three-point Gauss-Legendre per interval (exact for degree 5), for the
  momentum ``h = -int w dt`` of a target known between samples.
* A six-point interpolatory rule per interval on samples only (error
  ``0.014 (2 pi f/fs)^6`` for a tone), for the pose ``q = int dq/dt``,
  with its running integral compiled in :mod:`microvib.mechanics.compiled`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..mechanics import compiled

# Three-point Gauss-Legendre rule on [0, 1]: exact for polynomials of degree 5.
GAUSS_NODES = np.array([0.5 - np.sqrt(15) / 10, 0.5, 0.5 + np.sqrt(15) / 10])
GAUSS_WEIGHTS = np.array([5 / 18, 8 / 18, 5 / 18])


@lru_cache(maxsize=None)
def interval_weights(width: int, position: int) -> np.ndarray:
    """Weights for ``int_{t_k}^{t_k+1} f dt / dt`` from ``width`` consecutive samples, sample k at ``position``.

    The integral of the polynomial of degree ``width - 1`` through the
    samples (Lagrange interpolation on the uniform grid): exact for
    polynomials of that degree. Interior six-point weights are
    ``(11, -93, 802, 802, -93, 11) / 1440``; the error is
    ``863/60480 dt^7 f^(6)`` per interval, so a tone at ``f`` sampled at
    ``fs`` is integrated to a relative ``0.014 (2 pi f/fs)^6``.
    """
    nodes = np.arange(width) - position
    powers = np.arange(width)
    return np.linalg.solve(nodes[None, :] ** powers[:, None], 1.0 / (powers + 1))


def interval_increments(rate: np.ndarray, first: int, stop: int, dt: float) -> np.ndarray:
    """``int`` of ``rate`` over the intervals ``[k, k+1]``, ``first <= k < stop``, shape (stop - first, c).

    ``rate`` holds consecutive uniform samples (rows); each interval uses the
    six samples nearest to it (two before, three after), shifted inward at
    the ends of ``rate``.
    """
    m = rate.shape[0]
    width = min(6, m)
    ks = np.arange(first, stop)
    starts = np.clip(ks - (width // 2 - 1), 0, m - width)
    out = np.empty((ks.size, rate.shape[1]))
    interior = starts == ks - (width // 2 - 1)
    lo, hi = (np.argmax(interior), ks.size - np.argmax(interior[::-1])) if interior.any() else (0, 0)
    weights = interval_weights(width, width // 2 - 1)
    if hi > lo:   # contiguous interior run: a sum of shifted slices
        k_lo = ks[lo] - (width // 2 - 1)
        acc = weights[0] * rate[k_lo:k_lo + hi - lo]
        for j in range(1, width):
            acc += weights[j] * rate[k_lo + j:k_lo + j + hi - lo]
        out[lo:hi] = acc
    for idx in [*range(0, lo), *range(hi, ks.size)]:
        w = interval_weights(width, int(ks[idx] - starts[idx]))
        out[idx] = w @ rate[starts[idx]:starts[idx] + width]
    return out * dt


def running_integral(rate: np.ndarray, first: int, start, dt: float) -> np.ndarray:
    """``start + int`` of ``rate`` from sample ``first`` to each later sample, shape (m - first, c).

    The six-point rule of :func:`interval_increments`, compiled when there
    are at least six samples.
    """
    if rate.shape[0] >= 6:
        return compiled.cumulative_integral(rate, first, dt, start, six_point_table())
    steps = interval_increments(rate, first, rate.shape[0] - 1, dt)
    return start + np.concatenate([np.zeros((1, rate.shape[1])), np.cumsum(steps, axis=0)])


@lru_cache(maxsize=None)
def six_point_table() -> np.ndarray:
    table = np.zeros((6, 6))
    for p in range(5):
        table[p] = interval_weights(6, p)
    return table
