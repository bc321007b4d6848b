r"""Error-free transformations and a rounding of a double-double step whose running sums stay exact.

Where the rounding of the iterate sets the accuracy of the slacks
(:mod:`qpwash.solvers.ipm.rows`): a displacement is a double sum of the
accelerations, so rounding each input of ``u + alpha du`` to a double (half a
spacing, random signs) moves the displacement at the end of ``N`` samples by
about ``dt^2 N^1.5 / sqrt 3`` spacings of ``u`` (1e-8 m at N = 1e8, dt = 0.01).
:func:`shaped_step` rounds the exact (double-double) step instead with a
second-order error feedback (noise shaping): the rounding error of sample ``k``
is ``e_k = q_k - 2 q_{k-1} + q_{k-2}`` with ``|q_k|`` at most half a spacing,
so its running sum is ``q_k - q_{k-1}`` and its double sum ``q_k``. The
doubles it returns carry, in every running sum, the accuracy of the
double-double step: one spacing of ``u`` times ``dt`` (``theta``, ``v``) or
``dt^2`` (``d``), whatever ``N``. No second array is kept (the memory of the
iterate is that of doubles).

* :func:`two_sum` (Knuth) and :func:`two_prod` (Dekker's split, no FMA needed)
  return a result and its exact rounding error;
* :func:`shaped_step` is the rounding above, column by column, with the inputs
  kept strictly inside their limits.

All are compiled (numba) and are the same on every CPU with IEEE doubles.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["prepare", "shaped_step", "two_prod", "two_sum"]

FloatArray = NDArray[np.float64]

_SPLIT = 134217729.0
"""Dekker's splitting constant ``2^27 + 1``: ``a = a_hi + a_lo`` with 26-bit halves."""
_CAP = 8.0 * 2.0**-52
"""A clipped sample's error feedback is dropped when ``|q|`` exceeds this many times ``|u|``."""


@njit(cache=True, inline="always")
def two_sum(a: float, b: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """``(s, e)`` with ``s = fl(a + b)`` and ``s + e = a + b`` exactly (Knuth; no branch)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, inline="always")
def two_prod(a: float, b: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """``(p, e)`` with ``p = fl(a b)`` and ``p + e = a b`` exactly (Dekker; no overflow near 1e300)."""
    p = a * b
    t = _SPLIT * a
    a_hi = t - (t - a)
    a_lo = a - a_hi
    t = _SPLIT * b
    b_hi = t - (t - b)
    b_lo = b - b_hi
    return p, ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


@njit(cache=True)
def shaped_step(u, du, alpha, inner, out):  # pragma: no cover - compiled
    """``out = u + alpha du`` rounded to doubles with second-order error feedback, column by column.

    Parameters
    ----------
    u, du
        The iterate and the direction, shape (n, m).
    alpha
        The step length.
    inner
        Per column the largest double strictly inside its limit (``inf``: no limit), shape (m,):
        ``out`` is clipped to ``[-inner, inner]``.
    out
        The rounded step (n, m); may be ``du`` itself, not ``u``.

    Notes
    -----
    With ``t_k = u_k + alpha du_k`` exact (:func:`two_prod`, :func:`two_sum`), sample ``k`` is
    ``out_k = fl(t_k - 2 q_{k-1} + q_{k-2})`` and ``q_k = out_k - (t_k - 2 q_{k-1} + q_{k-2})``,
    so ``out_k - t_k = q_k - 2 q_{k-1} + q_{k-2}``: the running sums of the errors telescope to
    ``q_k - q_{k-1}`` and ``q_k``. A sample clipped to its limit adds the clip to ``q``; when that
    makes ``|q|`` larger than ``8`` spacings of the sample the feedback restarts from 0 there
    (never met on a ride: the centring keeps inputs 16 spacings inside).
    """
    n, m = u.shape
    for j in range(m):
        lim = inner[j]
        q1 = 0.0
        q2 = 0.0
        for k in range(n):
            p, pe = two_prod(alpha, du[k, j])
            s, r = two_sum(u[k, j], p)
            b = (r + pe) - 2.0 * q1 + q2
            o, e = two_sum(s, b)
            q = -e
            clipped = False
            if o > lim:
                q += lim - o
                o = lim
                clipped = True
            elif o < -lim:
                q += -lim - o
                o = -lim
                clipped = True
            if clipped and abs(q) > _CAP * abs(o):
                q = 0.0
                q1 = 0.0
            q2 = q1
            q1 = q
            out[k, j] = o


def prepare() -> None:
    """Compile (or load) :func:`shaped_step` for the arrays a solve passes (C-contiguous doubles)."""
    x = np.zeros((1, 2))
    shaped_step(x, x, 1.0, np.full(2, np.inf), np.empty((1, 2)))
