"""Continuous LTI filters applied to a sampled, zero-order-held signal.

A baseline washout filter is designed in continuous time, ``(A, B, C, D)``,
and driven by the ride, which qpwash treats as held constant over each
sample period (the convention of :mod:`qpwash.discretize` and of the
yardstick :func:`qpwash.trajectory.evaluate`). For such an input the ZOH
discretisation

.. math::
    z(k+1) = A^d z(k) + B^d u(k), \\qquad y(k) = C z(k) + D u(k),
    \\qquad A^d = e^{A\\,dt},\\; B^d = \\int_0^{dt} e^{A\\tau} d\\tau\\, B,

is exact: ``y(k)`` is the continuous filter's output at ``t_k = k dt`` with
the filter at rest at ``t = 0``. The output is then held over the period as
the simulator command.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal

__all__ = ["zoh_filter"]

Matrix = NDArray[np.float64]


def zoh_filter(A: Matrix, B: Matrix, C: Matrix, D: Matrix, u: Matrix, dt: float) -> Matrix:
    """Sample the response of a continuous filter to a held input, from rest.

    Parameters
    ----------
    A, B, C, D
        Continuous realisation, shapes (n, n), (n, m), (p, n), (p, m).
    u
        Input samples, shape (K, m), held over each period.
    dt
        Sample period [s], > 0.

    Returns
    -------
    numpy.ndarray
        Output samples ``y(k)``, shape (K, p).

    Raises
    ------
    ValueError
        If the shapes do not agree (both shapes are named).
    """
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != B.shape[1]:
        raise ValueError(f"input must have shape (K, {B.shape[1]}) for B of shape {B.shape}, got {u.shape}")
    if A.shape != (B.shape[0], B.shape[0]) or C.shape[1] != A.shape[0] or D.shape != (C.shape[0], B.shape[1]):
        raise ValueError(f"inconsistent realisation: A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape}")
    Ad, Bd, _, _, _ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
    Ad = np.asarray(Ad)
    Bd = np.asarray(Bd)
    # States first (a cheap recursion), outputs in one product afterwards.
    drive = u @ Bd.T
    z = np.zeros((u.shape[0], A.shape[0]))
    x = np.zeros(A.shape[0])
    for k in range(u.shape[0]):
        z[k] = x
        x = Ad @ x + drive[k]
    return np.asarray(z @ C.T + u @ D.T)
