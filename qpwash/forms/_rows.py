"""Multipliers of the limit rows ``[M; -M; L N; -L N]`` and the input box, shared by two forms.

The condensed and the operator form write the limits of Eq. 15 as
``G = [M; -M; L N; -L N]`` (6 (N+1) rows: ``theta`` and ``v`` interleaved in
``M``, then ``d``) and a box on ``u``. These helpers turn their multipliers
(qpsolvers' sign convention) into one signed multiplier per physical limit
row, shape (N+1, 5) in :data:`~qpwash.simulator.LIMIT_NAMES` order, and back.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["from_rows", "from_terminal_rows", "to_rows"]

FloatArray = NDArray[np.float64]


def from_rows(z6: FloatArray, z_box: FloatArray, n: int) -> FloatArray:
    """Signed multipliers (n, 5) from ``z`` on the 6n rows of ``G`` and ``z_box`` (2n)."""
    z6 = np.asarray(z6, dtype=float)
    lam = np.empty((n, 5))
    lam[:, :2] = np.asarray(z_box, dtype=float).reshape(n, 2)
    hi = z6[: 2 * n].reshape(n, 2)
    lo = z6[2 * n : 4 * n].reshape(n, 2)
    lam[:, 2:4] = hi - lo
    lam[:, 4] = z6[4 * n : 5 * n] - z6[5 * n :]
    return lam


def from_terminal_rows(z: FloatArray, z_box: FloatArray, y: FloatArray, n: int) -> FloatArray:
    """Signed multipliers (n + 1, 5) of a window with a terminal condition.

    ``z`` holds the 6n rows of ``G`` and then the 4 terminal rows (``+-theta``, ``+-d`` after the
    last input), ``y`` the multiplier of ``v = 0`` there; the last row of the result is that state's.
    """
    z = np.asarray(z, dtype=float)
    last = np.zeros((1, 5))
    last[0, 2] = z[6 * n] - z[6 * n + 1]
    last[0, 3] = float(np.asarray(y)[0])
    last[0, 4] = z[6 * n + 2] - z[6 * n + 3]
    return np.vstack([from_rows(z[: 6 * n], z_box, n), last])


def to_rows(lam: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(z6, z_box)`` from signed multipliers (n, 5): the inverse of :func:`from_rows`."""
    lam = np.asarray(lam, dtype=float)
    n = lam.shape[0]
    z6 = np.zeros(6 * n)
    z6[: 2 * n].reshape(n, 2)[:] = np.maximum(lam[:, 2:4], 0.0)
    z6[2 * n : 4 * n].reshape(n, 2)[:] = np.maximum(-lam[:, 2:4], 0.0)
    z6[4 * n : 5 * n] = np.maximum(lam[:, 4], 0.0)
    z6[5 * n :] = np.maximum(-lam[:, 4], 0.0)
    return z6, lam[:, :2].reshape(-1).copy()
