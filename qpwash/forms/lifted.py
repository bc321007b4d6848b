"""Lifted (sparse, stage-ordered) QP: states as variables, limits as bounds.

Stage ``k = 0..N`` holds ``z_k = [x_e(k) (8), theta(k), v(k), d(k), theta_dot(k), a_x(k)]``
(13 variables); the vector is ``[z_0, z_1, ..., z_N]``. Constraints:

* ``x_e(0) = 0`` and ``theta(0) = v(0) = d(0) = 0`` (simulator at rest);
* ``x_e(k+1) = A^d x_e(k) + B^d (u_s(k) - u_a(k))`` (error dynamics, Eq. 12);
* ``theta(k+1) = theta(k) + dt theta_dot(k)``, ``v(k+1) = v(k) + dt a_x(k)``,
  ``d(k+1) = d(k) + dt v(k) + dt^2/2 a_x(k)`` (Eq. 14 recursions);
* every limit as a simple bound.

Cost ``J = sum_k e_k^T Q e_k + u_k^T R u_k`` with
``e_k = C^d x_e(k) + D^d (u_s(k) - u_a(k))``, written ``1/2 x^T P x + q^T x + constant``.
Nonzeros are O(N); the KKT system is block-banded, which is what sparse and
multistage solvers exploit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..problem import WashoutProblem

__all__ = ["N_STATES", "STAGE_SIZE", "LiftedQP", "StageMatrices", "lifted_form", "stage_matrices"]

N_STATES = 11
"""States per stage: 8 vestibular error states and theta, v, d."""
STAGE_SIZE = 13
"""Variables per stage: the states and the two inputs."""
_LIMIT_COLUMNS = [11, 12, 8, 9, 10]
"""Stage columns of theta_dot, a_x, theta, v, d (:data:`~qpwash.simulator.LIMIT_NAMES` order)."""


@dataclass(frozen=True, eq=False)
class LiftedQP:
    """The lifted washout QP ``min 1/2 x'Px + q'x  s.t.  Ax = b, Gx <= h, lb <= x <= ub``.

    ``G`` and ``h`` exist only with a terminal condition (``theta`` and ``d``
    after the last input inside their limits; ``v = 0`` there is the last row
    of ``A``). A window's initial states are the first rows of ``b``.
    """

    P: sp.csc_matrix
    q: NDArray[np.float64]
    constant: float
    A: sp.csc_matrix
    b: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    n_samples: int
    problem: WashoutProblem | None = None
    G: sp.csc_matrix | None = None
    h: NDArray[np.float64] | None = None
    g_rows: NDArray[np.int64] | None = None

    form = "lifted"

    @property
    def n_var(self) -> int:
        """Number of decision variables."""
        return STAGE_SIZE * self.n_samples

    def to_inputs(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Simulator input ``u_s`` (N+1, 2) from the solution vector."""
        return np.asarray(x, dtype=float).reshape(self.n_samples, STAGE_SIZE)[:, N_STATES:].copy()

    def objective(self, x: NDArray[np.float64]) -> float:
        """QP objective including the constant (equals J on feasible points)."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x + self.constant)

    def limit_multipliers(
        self, y: NDArray[np.float64] | None, z: NDArray[np.float64] | None, z_box: NDArray[np.float64] | None
    ) -> NDArray[np.float64] | None:
        """Signed multipliers (N+1, 5) on the physical limit rows: the bound multipliers of the stage.

        The equality multipliers ``y`` (the adjoint of the dynamics) are
        eliminated: the bounds on ``theta, v, d`` are the rows ``M u``,
        ``L u`` of the condensed form, with the same multipliers.
        """
        if z_box is None or (self.G is not None and (z is None or y is None)):
            return None
        stage = np.asarray(z_box, dtype=float).reshape(self.n_samples, STAGE_SIZE)
        lam = np.ascontiguousarray(stage[:, _LIMIT_COLUMNS])
        if self.G is None:
            return lam
        assert self.g_rows is not None and z is not None and y is not None
        z4 = np.zeros(4)
        z4[self.g_rows] = z
        last = np.array([[0.0, 0.0, z4[0] - z4[1], float(np.asarray(y)[-1]), z4[2] - z4[3]]])
        return np.vstack([lam, last])

    def form_multipliers(self, lam: NDArray[np.float64]) -> dict[str, NDArray[np.float64] | None]:
        """The form's ``y, z, z_box`` for signed limit multipliers (``y`` not rebuilt: ``None``)."""
        n = self.n_samples
        z_box = np.zeros((n, STAGE_SIZE))
        z_box[:, _LIMIT_COLUMNS] = lam[:n]
        if self.G is None:
            return {"y": None, "z": None, "z_box": z_box.reshape(-1)}
        assert self.g_rows is not None
        t = lam[n]
        z4 = np.array([max(t[2], 0.0), max(-t[2], 0.0), max(t[4], 0.0), max(-t[4], 0.0)])
        y = np.zeros(self.A.shape[0])
        y[-1] = t[3]
        return {"y": y, "z": z4[self.g_rows], "z_box": z_box.reshape(-1)}

    def from_inputs(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The stage vector of the input ``u`` (N+1, 2), its states simulated from the problem's start."""
        if self.problem is None:
            raise ValueError("this lifted form does not know its problem")
        p = self.problem
        u = np.asarray(u, dtype=float)
        A, B, dt = p.model.A, p.model.B, p.dt
        stage = np.zeros((self.n_samples, STAGE_SIZE))
        x = np.zeros(A.shape[0]) if p.x0 is None else p.x0.copy()
        theta, v, d = p.start
        for k in range(self.n_samples):
            stage[k, :8] = x
            stage[k, 8:N_STATES] = (theta, v, d)
            stage[k, N_STATES:] = u[k]
            x = A @ x + B @ (u[k] - p.u_a[k])
            theta, v, d = theta + dt * u[k, 0], v + dt * u[k, 1], d + dt * v + 0.5 * dt * dt * u[k, 1]
        return stage.reshape(-1)


@dataclass(frozen=True, eq=False)
class StageMatrices:
    """The matrices every stage of the lifted form shares (the problem is time-invariant).

    Attributes
    ----------
    W
        Stage Hessian (13, 13) in ``z_k = [x_e, theta, v, d, theta_dot, a_x]``:
        ``W = 2 (E^T Q E + diag(0, R))`` with ``e_k = E z_k - D u_a(k)``.
    E
        Sensation error map (2, 13): ``[C^d, 0, D^d]``.
    Phi, Gamma
        Dynamics of the 11 states, ``x(k+1) = Phi x(k) + Gamma u(k) + w(k)``
        (11, 11) and (11, 2).
    """

    W: NDArray[np.float64]
    E: NDArray[np.float64]
    Phi: NDArray[np.float64]
    Gamma: NDArray[np.float64]


def stage_matrices(problem: WashoutProblem) -> StageMatrices:
    """The stage blocks of the lifted form of ``problem`` (:class:`StageMatrices`)."""
    dt = problem.dt
    Ad, Bd, Cd, Dd = problem.model.A, problem.model.B, problem.model.C, problem.model.D
    Q = np.diag(problem.Q)
    R = np.diag(problem.R)
    # Stage cost: e = E z - D u_a, E = [C, 0, D].
    E = np.zeros((2, STAGE_SIZE))
    E[:, :8] = Cd
    E[:, N_STATES:] = Dd
    W = E.T @ Q @ E
    W[N_STATES:, N_STATES:] += R
    W = 2.0 * W
    Phi = np.zeros((N_STATES, N_STATES))
    Phi[:8, :8] = Ad
    Phi[8:, 8:] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, dt, 1.0]]
    Gamma = np.zeros((N_STATES, 2))
    Gamma[:8] = Bd
    Gamma[8:] = [[dt, 0.0], [0.0, dt], [0.0, 0.5 * dt**2]]
    return StageMatrices(W=W, E=E, Phi=Phi, Gamma=Gamma)


def lifted_form(problem: WashoutProblem) -> LiftedQP:
    """Build the lifted QP in O(N) time and memory."""
    n, dt = problem.n, problem.dt
    Bd, Dd = problem.model.B, problem.model.D
    Q = np.diag(problem.Q)
    blocks = stage_matrices(problem)
    E, W, Phi, Gamma = blocks.E, blocks.W, blocks.Phi, blocks.Gamma
    P = sp.kron(sp.eye(n), sp.csc_matrix(W), format="csc")
    ua = problem.u_a
    q = (-2.0 * (ua @ (E.T @ Q @ Dd).T)).reshape(-1)
    constant = float(np.einsum("ki,ij,kj->", ua, Dd.T @ Q @ Dd, ua))

    # Dynamics z_state(k+1) = Phi z_state(k) + Gamma u(k) + w(k).
    select = np.hstack([np.eye(N_STATES), np.zeros((N_STATES, 2))])
    step = np.hstack([Phi, Gamma])
    A = (sp.kron(sp.eye(n), sp.csc_matrix(select)) - sp.kron(sp.eye(n, k=-1), sp.csc_matrix(step))).tocsc()
    A.eliminate_zeros()
    b = np.zeros((n, N_STATES))
    b[1:, :8] = -(ua[:-1] @ Bd.T)
    if problem.x0 is not None:
        b[0, :8] = problem.x0
    b[0, 8:] = problem.start
    b_vec = b.reshape(-1)
    lim = problem.limit_vector()  # theta_dot, a_x, theta, v, d
    stage_ub = np.concatenate([np.full(8, np.inf), lim[[2, 3, 4]], lim[[0, 1]]])
    ub = np.tile(stage_ub, n)
    lb = -ub
    if problem.p0 is not None:  # the first stage's platform states are fixed by b: no bound there
        ub[8:N_STATES] = np.inf
        lb[8:N_STATES] = -np.inf
    G = h = g_rows = None
    if problem.terminal:
        last = (n - 1) * STAGE_SIZE
        v_row = sp.csr_matrix(([1.0, dt], ([0, 0], [last + 9, last + 12])), shape=(1, STAGE_SIZE * n))
        A = sp.vstack([A, v_row], format="csc")
        b_vec = np.concatenate([b_vec, [0.0]])
        theta_row = np.zeros(STAGE_SIZE * n)
        theta_row[[last + 8, last + 11]] = [1.0, dt]
        d_row = np.zeros(STAGE_SIZE * n)
        d_row[[last + 10, last + 9, last + 12]] = [1.0, dt, 0.5 * dt**2]
        rows = np.vstack([theta_row, -theta_row, d_row, -d_row])
        h_all = np.array([lim[2], lim[2], lim[4], lim[4]])
        g_rows = np.flatnonzero(np.isfinite(h_all)).astype(np.int64)
        G = sp.csc_matrix(rows[g_rows])
        h = h_all[g_rows]
    return LiftedQP(
        P=P,
        q=q,
        constant=constant,
        A=A,
        b=b_vec,
        lb=lb,
        ub=ub,
        n_samples=n,
        problem=problem,
        G=G,
        h=h,
        g_rows=g_rows,
    )
