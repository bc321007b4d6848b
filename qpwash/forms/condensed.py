"""Condensed QP (Cho et al., Sec. 3.1, Eq. 13-16).

The decision variable is the stacked simulator input
``x = [theta_dot(0), a_x(0), theta_dot(1), a_x(1), ...]`` (length 2(N+1)).

.. math::
    \\min_x \\tfrac12 x^T H x + c^T x \\quad \\text{s.t.}\\quad F x \\le g,

with ``H = 2 (K^T Q_e K + R_s)``, ``c = -2 K^T Q_e K u_a`` and the constant
``u_a^T K^T Q_e K u_a`` (the paper's Eq. 14 omits ``Q_e`` there), so that
``J(x) = 1/2 x^T H x + c^T x + constant``. ``F = [I; -I; M; -M; Lambda N]``,
``g = [g_1; g_1; g_2; g_2; g_3]`` (Eq. 15). ``L`` follows the kinematic
recursion: ``d(k) = dt^2/2 sum_{j<k} (2(k-j) - 1) a_x(j)``, so it is strictly
lower triangular (the paper's L is indexed one step ahead).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from ..problem import WashoutProblem
from ._rows import from_rows, from_terminal_rows, to_rows

__all__ = ["CondensedQP", "condensed_form", "kinematic_L", "kinematic_M", "toeplitz_K"]

Matrix: TypeAlias = NDArray[np.float64] | sp.csc_matrix


def toeplitz_K(h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Dense block lower-triangular Toeplitz matrix of Markov parameters ``h`` (n, 2, 2)."""
    n = h.shape[0]
    K = np.zeros((2 * n, 2 * n))
    zeros = np.zeros(n)
    for p in range(2):
        for q in range(2):
            if np.any(h[:, p, q]):
                K[p::2, q::2] = sla.toeplitz(h[:, p, q], zeros)
    return K


def kinematic_M(n: int, dt: float) -> sp.csr_matrix:
    """``M``: ``theta(k) = dt sum_{j<k} theta_dot(j)`` (one channel), shape (n, n)."""
    return sp.csr_matrix(np.tril(np.full((n, n), dt), -1))


def kinematic_L(n: int, dt: float) -> sp.csr_matrix:
    """``L``: ``d(k) = dt^2/2 sum_{j<k} (2(k-j)-1) a_x(j)``, shape (n, n)."""
    col = np.concatenate([[0.0], 0.5 * dt**2 * (2 * np.arange(1, n) - 1)])
    return sp.csr_matrix(np.tril(sla.toeplitz(col, np.zeros(n))))


@dataclass(frozen=True, eq=False)
class CondensedQP:
    """The condensed washout QP.

    Attributes
    ----------
    H, c, constant
        Quadratic cost ``1/2 x^T H x + c^T x + constant`` equal to ``J``.
    F, g
        All limits of Eq. 15 as ``F x <= g`` (rows with ``g = inf`` included).
    K, M, L
        Eq. 13 and Eq. 15 blocks (``M`` interleaved, ``L`` on the a_x channel).
    lb, ub
        The box part of ``F`` (rows ``I`` and ``-I``) as bounds.
    G, h
        The non-box rows of ``F`` with a finite limit and a nonzero row,
        i.e. what a solver needs besides ``lb <= x <= ub``.
    g_rows
        Which of the non-box rows the rows of ``G`` are: the 6 (N+1) rows of
        ``F[4n:]``, then, with a terminal condition, ``theta`` and ``d`` after
        the last input (upper, lower, upper, lower: indices 6n .. 6n + 3).
    A_eq, b_eq
        With a terminal condition, the row ``v(after the last input) = 0``
        (``None`` otherwise).

    A window that starts from a vestibular error state ``x0`` has the free
    response ``f = C A^k x0`` in its error, ``e = K (u - u_a) + f``, so ``c``
    and the constant change; a platform state ``p0`` shifts the limits of the
    rows of ``M`` and ``L`` by its free motion (``G`` is the same, ``h`` not).
    """

    H: Matrix
    c: NDArray[np.float64]
    constant: float
    K: Matrix
    M: sp.csr_matrix
    L: sp.csr_matrix
    F: sp.csr_matrix
    g: NDArray[np.float64]
    G: Matrix
    h: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    n_samples: int
    dense: bool
    g_rows: NDArray[np.int64]
    A_eq: Matrix | None = None
    b_eq: NDArray[np.float64] | None = None

    form = "condensed"

    @property
    def n_var(self) -> int:
        """Number of decision variables."""
        return 2 * self.n_samples

    def to_inputs(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Simulator input ``u_s`` (N+1, 2) from the solution vector."""
        return np.asarray(x, dtype=float).reshape(self.n_samples, 2)

    def from_inputs(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Solution vector from a simulator input (N+1, 2)."""
        return np.asarray(u, dtype=float).reshape(-1).copy()

    def objective(self, x: NDArray[np.float64]) -> float:
        """QP objective ``1/2 x^T H x + c^T x + constant`` (equals J)."""
        return float(0.5 * x @ (self.H @ x) + self.c @ x + self.constant)

    def limit_multipliers(
        self, y: NDArray[np.float64] | None, z: NDArray[np.float64] | None, z_box: NDArray[np.float64] | None
    ) -> NDArray[np.float64] | None:
        """Signed multipliers (N+1, 5) on the physical limit rows, or ``None`` without multipliers."""
        if z_box is None or (z is None and self.g_rows.size) or (y is None and self.A_eq is not None):
            return None
        n = self.n_samples
        terminal = self.A_eq is not None
        zall = np.zeros(6 * n + (4 if terminal else 0))
        if z is not None:
            zall[self.g_rows] = z
        if not terminal:
            return from_rows(zall[: 6 * n], z_box, n)
        assert y is not None
        return from_terminal_rows(zall, z_box, y, n)

    def form_multipliers(self, lam: NDArray[np.float64]) -> dict[str, NDArray[np.float64] | None]:
        """The form's ``y, z, z_box`` for signed limit multipliers (the inverse map)."""
        n = self.n_samples
        z6, z_box = to_rows(lam[:n])
        if self.A_eq is None:
            return {"y": None, "z": z6[self.g_rows], "z_box": z_box}
        t = lam[n]
        z4 = np.array([max(t[2], 0.0), max(-t[2], 0.0), max(t[4], 0.0), max(-t[4], 0.0)])
        return {"y": np.array([t[3]]), "z": np.concatenate([z6, z4])[self.g_rows], "z_box": z_box}


def condensed_form(problem: WashoutProblem, *, dense: bool = False) -> CondensedQP:
    """Build the condensed QP; ``dense=True`` keeps ``H``, ``K`` and ``G`` as ndarrays.

    Time O(N^3) (the pre-step ``K^T Q K``) and memory O(N^2).
    """
    n, dt = problem.n, problem.dt
    h_markov = problem.model.markov_parameters(n)
    K = toeplitz_K(h_markov)
    Qe = np.tile(problem.Q, n)
    Rs = np.tile(problem.R, n)
    KQK = K.T @ (Qe[:, None] * K)
    H = 2.0 * KQK
    H[np.diag_indices_from(H)] += 2.0 * Rs
    H = 0.5 * (H + H.T)
    ua = problem.u_a.reshape(-1)
    KQKua = KQK @ ua
    c = -2.0 * KQKua
    constant = float(ua @ KQKua)
    if problem.x0 is not None:  # e = K (u - u_a) + f, f the free response of x0
        f = problem.free_response().reshape(-1)
        KtQf = K.T @ (Qe * f)
        c += 2.0 * KtQf
        constant += float(f @ (Qe * f)) - 2.0 * float(ua @ KtQf)

    M1 = kinematic_M(n, dt)
    L1 = kinematic_L(n, dt)
    M = sp.kron(M1, sp.eye(2), format="csr")
    select_a = sp.csr_matrix((np.ones(n), (np.arange(n), 2 * np.arange(n) + 1)), shape=(n, 2 * n))
    LN = L1 @ select_a
    eye = sp.eye(2 * n, format="csr")
    F = sp.vstack([eye, -eye, M, -M, LN, -LN], format="csr")
    lim = problem.limit_vector()  # theta_dot, a_x, theta, v, d
    g1 = np.tile(lim[[0, 1]], n)
    g2 = np.tile(lim[[2, 3]], n)
    g3 = np.full(n, lim[4])
    g = np.concatenate([g1, g1, g2, g2, g3, g3])

    rest = F[4 * n :]
    h_rest = g[4 * n :].copy()
    if problem.p0 is not None:  # the platform's free motion from p0 shifts the limits
        off = problem.platform_offsets()[:n]
        shift = np.concatenate([off[:, :2].reshape(-1), off[:, :2].reshape(-1) * -1, off[:, 2], -off[:, 2]])
        h_rest -= shift
    A_eq = b_eq = None
    if problem.terminal:
        end = problem.platform_offsets()[n]
        r_theta = np.zeros(2 * n)
        r_theta[0::2] = dt
        r_v = np.zeros(2 * n)
        r_v[1::2] = dt
        r_d = np.zeros(2 * n)
        r_d[1::2] = 0.5 * dt**2 * (2 * (n - np.arange(n)) - 1)
        rest = sp.vstack([rest, sp.csr_matrix(np.vstack([r_theta, -r_theta, r_d, -r_d]))], format="csr")
        h_rest = np.concatenate(
            [h_rest, [lim[2] - end[0], lim[2] + end[0], lim[4] - end[2], lim[4] + end[2]]]
        )
        A_eq = r_v[None, :] if dense else sp.csc_matrix(r_v[None, :])
        b_eq = np.array([-end[1]])
    keep = np.isfinite(h_rest) & (np.diff(rest.indptr) > 0)
    G_sparse = rest[np.flatnonzero(keep)]
    G: Matrix = G_sparse.toarray() if dense else G_sparse.tocsc()
    return CondensedQP(
        H=H if dense else sp.csc_matrix(H),
        c=c,
        constant=constant,
        K=K if dense else sp.csc_matrix(K),
        M=M,
        L=L1,
        F=F,
        g=g,
        G=G,
        h=h_rest[keep].copy(),
        lb=-g1.copy(),
        ub=g1.copy(),
        n_samples=n,
        dense=dense,
        g_rows=np.flatnonzero(keep).astype(np.int64),
        A_eq=A_eq,
        b_eq=b_eq,
    )
