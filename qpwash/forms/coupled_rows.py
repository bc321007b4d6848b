r"""Coupled workspace rows of the six-DOF operator form, applied in O(N).

The rows of :class:`qpwash.workspace.CouplingRows` read, at every sample ``k``,

.. math:: lo_k \le F_k\, q(k) \le hi_k, \qquad q(k) = E\, p(k),

where ``p(k)`` stacks the pairs' platform angles ``theta`` and displacements
``d`` (:data:`qpwash.workspace.POSE_SOURCE`: ``x = d_ps``, ``y = d_rs``,
``z = d_yh``, ``phi = -theta_rs``, ``theta = theta_ps``, ``psi = theta_yh``)
and ``E`` holds the signs. Each pair's ``theta`` and ``d`` are its kinematic
recursions of its own variables (``theta_k = dt sum_{j<k} theta_dot_j``,
``d_{k+1} = d_k + dt v_k + dt^2/2 a_k``), so

.. math:: C x = \big[(F_k E\, p(k))_i\big]_{i n + k}, \qquad
          C^T w = \sum_{\text{pose } j} \text{sign}_j\, (M^T \text{ or } L^T)\,\big(F_k^T w_k\big)_j

costs O(N m) time and memory, with no N x N matrix. Row ``i`` of sample
``k`` is entry ``i n + k``, as in the condensed and lifted forms
(:func:`qpwash.forms.stacked.coupling_matrix`). :class:`CouplingOperator` is
the ``C`` of the stacked operator form; its standard view appends ``[C; -C]``
with ``h = [hi; -lo]`` after the pairs' rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator

from ..workspace import POSE_SOURCE

__all__ = ["CouplingOperator", "PoseWeightHessian", "RowsWithCoupling", "kinematics", "kinematics_adjoint"]

FloatArray = NDArray[np.float64]


def kinematics(u: FloatArray, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``theta, v, d`` (each (n,)) of a pair's input ``u`` (n, 2) from rest, strict running sums.

    ``theta_k = dt sum_{j<k} u_j0``, ``v_k = dt sum_{j<k} u_j1``,
    ``d_k = sum_{j<k} (dt v_j + dt^2/2 u_j1)`` (the operator form's ``M`` and ``L``).
    """
    n = u.shape[0]
    theta = np.zeros(n)
    v = np.zeros(n)
    d = np.zeros(n)
    np.cumsum(dt * u[:-1, 0], out=theta[1:])
    np.cumsum(dt * u[:-1, 1], out=v[1:])
    np.cumsum(dt * v[:-1] + 0.5 * dt * dt * u[:-1, 1], out=d[1:])
    return theta, v, d


def _rcumsum_strict(w: FloatArray) -> FloatArray:
    """``out_j = sum_{k>j} w_k``."""
    out = np.zeros_like(w)
    if w.shape[0] > 1:
        out[:-1] = np.cumsum(w[:0:-1])[::-1]
    return out


def kinematics_adjoint(
    w_theta: FloatArray | None, w_v: FloatArray | None, w_d: FloatArray | None, dt: float, n: int
) -> FloatArray:
    """The adjoint of :func:`kinematics`: ``(n, 2)`` input weights of the weights on ``theta, v, d``."""
    out = np.zeros((n, 2))
    if w_theta is not None:
        out[:, 0] = dt * _rcumsum_strict(w_theta)
    wv = np.zeros(n) if w_v is None else np.array(w_v, dtype=float)
    if w_d is not None:
        lam_d = _rcumsum_strict(w_d)
        out[:, 1] += 0.5 * dt * dt * lam_d
        wv += dt * lam_d
    out[:, 1] += dt * _rcumsum_strict(wv)
    return out


class CouplingOperator:
    """``C`` (m r x n_var): the coupled rows ``F_k q(k)`` of a six-DOF operator form, in O(N).

    Parameters
    ----------
    coupling
        The :class:`~qpwash.workspace.CouplingRows`.
    pairs
        The problem's active pairs, in the variables' order (pair-major, each
        pair's variables interleaved ``[u_k0, u_k1]``).
    n, dt
        Samples and sample period [s].
    terminal
        Whether the rows hold at the state after the last input too (a window's terminal
        condition): ``r = n + 1`` row samples, else ``r = n``.
    starts
        Each pair's platform state ``(theta, v, d)`` at the first sample (a window's start; rest
        if omitted): its free motion is the pose's part the variables do not move
        (:meth:`offset`), so ``C`` stays linear.

    Attributes
    ----------
    F, lo, hi
        The rows (r, m, 6) and bounds (r, m) at every row sample (``coupling.at(r)``).
    shape
        ``(m r, 2 n len(pairs))``.
    """

    def __init__(
        self,
        coupling: Any,
        pairs: tuple[str, ...],
        n: int,
        dt: float,
        *,
        terminal: bool = False,
        starts: dict[str, FloatArray] | None = None,
    ) -> None:
        self.coupling = coupling
        self.pairs = tuple(pairs)
        self.n, self.dt, self.m = int(n), float(dt), int(coupling.m)
        self.rows_n = self.n + int(terminal)
        self.F, self.lo, self.hi = coupling.at(self.rows_n)
        self.shape = (self.m * self.rows_n, 2 * self.n * len(self.pairs))
        self.dtype = np.dtype(np.float64)
        self.starts = {pair: np.asarray(v, dtype=float) for pair, v in (starts or {}).items()}

    def _split(self, x: FloatArray) -> list[FloatArray]:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.shape[1]:
            raise ValueError(f"expected {self.shape[1]} variables, got {x.size}")
        rows = self.rows_n
        parts = []
        for part in np.split(x, len(self.pairs)):
            padded = np.zeros((rows, 2))  # after the last input: the state it leaves, no input
            padded[: self.n] = part.reshape(self.n, 2)
            parts.append(padded)
        return parts

    def pose(self, x: FloatArray) -> FloatArray:
        """The pose (r, 6) that the variables ``x`` move (from rest; zeros for inactive pairs)."""
        parts = self._split(x)
        kin = {pair: kinematics(u, self.dt) for pair, u in zip(self.pairs, parts, strict=True)}
        pose = np.zeros((self.rows_n, 6))
        for j, (pair, column, sign) in enumerate(POSE_SOURCE):
            if pair in kin:
                pose[:, j] = sign * kin[pair][0 if column == 2 else 2]
        return pose

    def free_pose(self) -> FloatArray:
        """``q_0(k)`` (r, 6): the pose's part from the pairs' starts (the free motion), zeros from rest."""
        pose = np.zeros((self.rows_n, 6))
        k = np.arange(self.rows_n, dtype=float)
        for j, (pair, column, sign) in enumerate(POSE_SOURCE):
            if pair in self.starts:
                theta0, v0, d0 = self.starts[pair]
                pose[:, j] = sign * (theta0 if column == 2 else d0 + k * self.dt * v0)
        return pose

    def offset(self) -> FloatArray:
        """``F_k q_0(k)`` (r, m): the rows' part from the pairs' starts (the free motion), zeros from rest."""
        return np.einsum("nij,nj->ni", self.F, self.free_pose())

    def pose_weight_terms(self, weight: Any) -> tuple[PoseWeightHessian, FloatArray]:
        """``(S^T W S, S^T W (q_0 - c))`` of a :class:`~qpwash.pose_weight.PoseWeight`, in O(N).

        The Hessian is an operator, the linear term a vector (n_var,): with them the
        operator form's cost holds the term ``1/2 sum_k (q_k - c_k)^T W_k (q_k - c_k)``, as
        :func:`qpwash.forms.stacked.pose_weight_terms` gives the condensed and lifted forms'.
        The weight covers the ``n`` input samples; a window's terminal row sample has none.
        """
        hess = PoseWeightHessian(self, weight)
        return hess, hess.adjoint(self.free_pose()[: self.n] - weight.centre)

    def rows(self, x: FloatArray) -> FloatArray:
        """``F_k q(k)`` (r, m) of the variables ``x`` from rest (add :meth:`offset` for a window's start)."""
        return np.einsum("nij,nj->ni", self.F, self.pose(x))

    def pose_adjoint(self, share: FloatArray) -> FloatArray:
        """The variables' weights (n_var,) of weights ``share`` (r, 6) on the pose."""
        out = []
        for pair in self.pairs:
            w_theta = np.zeros(self.rows_n)
            w_d = np.zeros(self.rows_n)
            for j, (src, column, sign) in enumerate(POSE_SOURCE):
                if src == pair:
                    (w_theta if column == 2 else w_d)[:] += sign * share[:, j]
            adjoint = kinematics_adjoint(w_theta, None, w_d, self.dt, self.rows_n)
            out.append(adjoint[: self.n].reshape(-1))
        return np.concatenate(out)

    def matvec(self, x: FloatArray) -> FloatArray:
        """``C x``, entry ``i r + k`` = ``(F_k q(k))_i`` (from rest)."""
        return np.ascontiguousarray(self.rows(x).T).reshape(-1)

    def rmatvec(self, y: FloatArray) -> FloatArray:
        """``C^T y`` for ``y`` (m r,) in the layout of :meth:`matvec`."""
        w = np.asarray(y, dtype=float).reshape(self.m, self.rows_n).T
        return self.pose_adjoint(np.einsum("nij,ni->nj", self.F, w))

    def __matmul__(self, x: FloatArray) -> FloatArray:
        return self.matvec(x)

    @property
    def T(self) -> _Transpose:
        """The adjoint, for ``C.T @ y``."""
        return _Transpose(self)

    def as_operator(self) -> LinearOperator:
        """``C`` as a :class:`~scipy.sparse.linalg.LinearOperator`."""
        return LinearOperator(self.shape, matvec=self.matvec, rmatvec=self.rmatvec, dtype=np.float64)


class PoseWeightHessian:
    """``S^T W S`` (n_var x n_var, symmetric) of a pose weight, applied in O(N) by the pose's sums.

    ``S`` is the map from the variables to the pose (:meth:`CouplingOperator.pose`).
    """

    def __init__(self, rows: CouplingOperator, weight: Any) -> None:
        if weight.n != rows.n:
            raise ValueError(f"a pose weight must have {rows.n} samples, got {weight.n}")
        self.rows, self.W = rows, weight.W
        self.shape = (rows.shape[1], rows.shape[1])

    def adjoint(self, d: FloatArray) -> FloatArray:
        """``S^T W d`` for a pose difference ``d`` (n, 6)."""
        share = np.zeros((self.rows.rows_n, 6))
        share[: self.rows.n] = np.einsum("nij,nj->ni", self.W, d)
        return self.rows.pose_adjoint(share)

    def __matmul__(self, x: FloatArray) -> FloatArray:
        return self.adjoint(self.rows.pose(x)[: self.rows.n])

    @property
    def T(self) -> PoseWeightHessian:
        """Itself (symmetric)."""
        return self


class _Transpose:
    def __init__(self, op: CouplingOperator) -> None:
        self.op = op
        self.shape = (op.shape[1], op.shape[0])

    def __matmul__(self, y: FloatArray) -> FloatArray:
        return self.op.rmatvec(y)


class RowsWithCoupling:
    """``[G; C; -C]``: a block-diagonal ``G`` of the pairs' rows with the coupled rows appended."""

    def __init__(self, G: Any, C: CouplingOperator) -> None:
        self.G, self.C = G, C
        self.shape = (G.shape[0] + 2 * C.shape[0], G.shape[1])

    def __matmul__(self, x: FloatArray) -> FloatArray:
        cx = self.C.matvec(x)
        return np.concatenate([np.asarray(self.G @ x, dtype=float), cx, -cx])

    @property
    def T(self) -> Any:
        """The adjoint, for ``.T @ z``."""
        outer = self

        class _T:
            shape = (outer.shape[1], outer.shape[0])

            def __matmul__(self, z: FloatArray) -> FloatArray:
                z = np.asarray(z, dtype=float)
                rows, mc = outer.G.shape[0], outer.C.shape[0]
                out = np.asarray(outer.G.T @ z[:rows], dtype=float)
                return out + outer.C.rmatvec(z[rows : rows + mc] - z[rows + mc :])

        return _T()
