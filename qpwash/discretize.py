"""Zero-order-hold discretisation and Markov parameters (Cho et al., Eq. 12-13).

With the input held over each period, the vestibular model becomes

.. math::
    x(k+1) = A^d x(k) + B^d u(k), \\qquad y(k) = C^d x(k) + D^d u(k),

and the response from rest is the block lower-triangular Toeplitz product
``y = K u`` with Markov parameters ``h_0 = D^d`` and ``h_k = C^d (A^d)^{k-1} B^d``.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from .errors import ModelError
from .vestibular import GRAVITY, VestibularModel

__all__ = ["CHANNEL_STATES", "DiscreteModel", "discretize"]

CHANNEL_STATES: dict[tuple[int, int], slice] = {
    (0, 0): slice(0, 3),  # q_hat from theta_dot: SCC
    (1, 0): slice(3, 6),  # a_hat from theta_dot: otolith with tilt integrator
    (1, 1): slice(6, 8),  # a_hat from a_x: otolith
}
"""States of each (output, input) channel; q_hat does not depend on a_x."""

_CHUNK = 2048
_KEEP = 4096
"""Markov parameters and free-response maps of at most this many samples are kept on the model.

A receding horizon builds a window of the same length at every step (a coupled window's three pairs
at 100 Hz, H = 1 s: 0.7 ms of Markov parameters and 0.6 ms of free response per pair and step, a
quarter of the step); a whole ride's (N up to 1e8) are computed once and not kept.
"""
_KEPT: weakref.WeakKeyDictionary[DiscreteModel, dict[tuple[str, int], NDArray[np.float64]]] = (
    weakref.WeakKeyDictionary()
)
"""What each model keeps (by identity: the model is ``eq=False``), released with the model."""


@dataclass(frozen=True, eq=False)
class DiscreteModel:
    """ZOH discretisation of the vestibular model at sample period ``dt`` [s]."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    dt: float

    def markov_parameters(self, n: int) -> NDArray[np.float64]:
        """Return ``h_0 .. h_{n-1}`` as an array of shape (n, 2, 2).

        Computed in chunks, ``[A^j B]_{j<m}`` advanced by ``A^m``, so that time
        is O(n) with vectorised work and the temporary memory is O(m). Up to
        :data:`_KEEP` samples the (read-only) answer is kept on the model.
        """
        return self._keep("markov", n, self._markov)

    def observability(self, n: int) -> NDArray[np.float64]:
        """Return ``C A^k`` for ``k < n``, read-only, shape (n, 2, n_x) (kept up to :data:`_KEEP` samples)."""
        return self._keep("observability", n, self._observability)

    def _keep(self, what: str, n: int, compute: Callable[[int], NDArray[np.float64]]) -> NDArray[np.float64]:
        if n < 1:
            raise ModelError(f"need n >= 1 samples, got {n}")
        kept = _KEPT.setdefault(self, {})
        hit = kept.get((what, n))
        if hit is not None:
            return hit
        out = compute(n)
        if n <= _KEEP:
            out.setflags(write=False)
            kept[(what, n)] = out
        return out

    def _observability(self, n: int) -> NDArray[np.float64]:
        out = np.empty((n, 2, self.A.shape[0]))
        out[0] = self.C
        for k in range(1, n):
            out[k] = out[k - 1] @ self.A
        return out

    def _markov(self, n: int) -> NDArray[np.float64]:
        h = np.empty((n, 2, 2))
        h[0] = self.D
        m = min(_CHUNK, max(n - 1, 1))
        block = np.empty((m, 8, 2))
        x = self.B.copy()
        for j in range(m):
            block[j] = x
            x = self.A @ x
        step = np.linalg.matrix_power(self.A, m)
        start = 1
        while start < n:
            stop = min(start + m, n)
            h[start:stop] = np.einsum("ij,kjl->kil", self.C, block[: stop - start])
            block = np.einsum("ij,kjl->kil", step, block)
            start = stop
        return h

    def simulate(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Response ``y = [q_hat, a_hat]`` from rest to ``u`` of shape (N+1, 2).

        Uses one recursive filter per channel (``scipy.signal.lfilter`` on the
        channel's own transfer function), so it shares no code with the
        Markov-parameter products and serves as an independent check.
        """
        u = np.asarray(u, dtype=float)
        y = u @ self.D.T
        for (i, j), states in CHANNEL_STATES.items():
            A = self.A[states, states]
            B = self.B[states, j : j + 1]
            C = self.C[i : i + 1, states]
            num, den = signal.ss2tf(A, B, C, np.zeros((1, 1)))
            y[:, i] += signal.lfilter(num[0], den, u[:, j])
        return y


def discretize(
    model: VestibularModel, dt: float, head_offset: float = 0.0, gravity: float = GRAVITY
) -> DiscreteModel:
    """Discretise the vestibular model by zero-order hold (``scipy.signal.cont2discrete``).

    Parameters
    ----------
    model
        Vestibular parameters.
    dt
        Sample period [s], > 0.
    head_offset
        Head offset ``R_sz`` [m].
    gravity
        Tilt-coordination gain ``g`` [m/s^2] (0: no tilt, see
        :meth:`~qpwash.vestibular.VestibularModel.state_space`).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ModelError(f"dt must be finite and > 0, got {dt}")
    A, B, C, D = model.state_space(head_offset, gravity)
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
    return DiscreteModel(A=np.asarray(Ad), B=np.asarray(Bd), C=np.asarray(Cd), D=np.asarray(Dd), dt=float(dt))
