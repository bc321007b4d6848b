r"""The lifted QP as an optimal-control QP whose per-stage dimensions are data (HPIPM's ``d_ocp_qp``).

Structure-exploiting interior points (HPIPM, FATROP) take a QP stage by stage:

.. math::
    \min \sum_{i=0}^{N} \tfrac12 \begin{bmatrix} u_i \\ x_i \end{bmatrix}^T
    \begin{bmatrix} R_i & S_i \\ S_i^T & Q_i \end{bmatrix}
    \begin{bmatrix} u_i \\ x_i \end{bmatrix} + r_i^T u_i + q_i^T x_i
    \quad\text{s.t.}\quad x_{i+1} = A_i x_i + B_i u_i + b_i, \quad
    \underline{x}_i \le x_i[\mathcal{I}^x_i] \le \overline{x}_i, \quad
    \underline{u}_i \le u_i[\mathcal{I}^u_i] \le \overline{u}_i,

some box rows being equalities. :func:`ocp_form` writes a
:class:`~qpwash.forms.lifted.LiftedQP` (``n`` samples) this way, with ``N = n``:

* stage 0: ``nx = 0``, ``nu = 2``: the start state (vestibular error ``x0``,
  platform ``p0``) is data, folded into ``b_0`` and ``r_0`` (never a
  variable fixed by equal bounds);
* stages ``1 .. n-1``: the 11 states and the 2 inputs of the lifted stage,
  the finite limits as boxes;
* stage ``n``: ``nu = 0``; with a terminal condition ``nx = 3``, the platform
  state ``(theta, v, d)`` after the last input, ``theta`` and ``d`` boxed and
  ``v = 0`` an equality box; without one ``nx = 0`` (an empty stage).

The lifted form's matrices are the same at every stage (time-invariant
problem), so the stage matrices are drawn from a small pool
(:class:`Pool`): ``A[i]`` is ``pool[index[i]]``, which is also how a backend
hands them over (one pointer per stage, a few distinct arrays). Vectors are
padded 2-D arrays, one row per stage, of which stage ``i`` uses the first
``nx[i]`` (or ``nu[i]``, ``nbx[i]`` ...) entries.

:meth:`OcpQP.lifted_solution` maps a stage-wise primal-dual answer back to
the lifted form's variables and multipliers in qpsolvers' convention, so that
the pipeline judges it like every other answer. Sign convention of the stage
answer (HPIPM's): stationarity is
``H_i [u_i; x_i] + [r_i; q_i] + [B_i A_i]^T pi_i - [0; pi_{i-1}] + (lam_ub - lam_lb)[idxb] = 0``
with ``lam_lb, lam_ub >= 0``, box rows ordered inputs first, then states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..problem import WashoutProblem
from .lifted import N_STATES, STAGE_SIZE, LiftedQP, stage_matrices

__all__ = ["PLATFORM", "OcpQP", "Pool", "ocp_form"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]

PLATFORM = slice(8, N_STATES)
"""The platform states ``(theta, v, d)`` within the 11 states of a stage."""
_INPUTS = slice(N_STATES, STAGE_SIZE)


@dataclass(frozen=True, eq=False)
class Pool:
    """Per-stage matrices drawn from a few distinct ones: stage ``i`` has ``mats[index[i]]``.

    The matrices are Fortran-ordered (column-major, what HPIPM's ``*_set_all`` reads).
    """

    mats: tuple[FloatArray, ...]
    index: NDArray[np.intp]

    def __getitem__(self, i: int) -> FloatArray:
        return self.mats[int(self.index[i])]

    def __len__(self) -> int:
        return int(self.index.size)


def _pool(mats: list[FloatArray], index: list[int] | NDArray[np.intp]) -> Pool:
    return Pool(tuple(np.asfortranarray(m, dtype=float) for m in mats), np.asarray(index, dtype=np.intp))


@dataclass(frozen=True, eq=False)
class OcpQP:
    """A lifted washout QP stage by stage (module docstring); ``N`` dynamics steps, stages ``0..N``.

    Attributes
    ----------
    nx, nu, nbx, nbu, nbxe
        Per stage (N+1,): states, inputs, state boxes, input boxes, state
        boxes that are equalities.
    A, B
        Dynamics, ``N`` stages: ``A[i]`` (nx[i+1], nx[i]), ``B[i]`` (nx[i+1], nu[i]).
    Q, S, R
        Cost, ``N + 1`` stages: ``Q[i]`` (nx, nx), ``S[i]`` (nu, nx), ``R[i]`` (nu, nu).
    b
        (N, 11) padded: the affine term of the dynamics.
    q, r
        (N+1, 11) and (N+1, 2) padded: the linear cost.
    idxbx, lbx, ubx
        (N+1, 3) padded: boxed state indices (within the stage's states) and
        their bounds (finite limits only).
    idxbu, lbu, ubu
        (N+1, 2) padded: boxed input indices and bounds.
    idxbxe
        (N+1, 1) padded: which state boxes (index within the stage's box list
        ``idxbx``) are equalities.
    constant
        ``J`` of the lifted form minus the stage costs (the start state's share included).
    lifted
        The lifted form this was built from (for :meth:`lifted_solution`).
    """

    nx: IntArray
    nu: IntArray
    nbx: IntArray
    nbu: IntArray
    nbxe: IntArray
    A: Pool
    B: Pool
    Q: Pool
    S: Pool
    R: Pool
    b: FloatArray
    q: FloatArray
    r: FloatArray
    idxbx: IntArray
    lbx: FloatArray
    ubx: FloatArray
    idxbu: IntArray
    lbu: FloatArray
    ubu: FloatArray
    idxbxe: IntArray
    constant: float
    lifted: LiftedQP

    @property
    def N(self) -> int:
        """Number of dynamics steps (stages ``0..N``)."""
        return int(self.nx.size) - 1

    @property
    def nb(self) -> IntArray:
        """Box rows per stage (inputs, then states)."""
        return (self.nbu + self.nbx).astype(np.int32)

    @property
    def terminal(self) -> bool:
        """Whether the last stage carries the window's terminal condition."""
        return bool(self.nx[-1] > 0)

    def key(self) -> tuple[bytes, ...]:
        """What fixes a backend's memory: the per-stage dimensions and box indices."""
        return tuple(
            a.tobytes() for a in (self.nx, self.nu, self.nbx, self.nbu, self.nbxe, self.idxbx, self.idxbu)
        )

    def stage_guess(self, x_lifted: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(u, x)`` padded (N+1, 2) and (N+1, 11) from a point of the lifted form (a warm start)."""
        n = self.lifted.n_samples
        z = np.asarray(x_lifted, dtype=float).reshape(n, STAGE_SIZE)
        u = np.zeros((self.N + 1, 2))
        x = np.zeros((self.N + 1, N_STATES))
        u[:n] = z[:, _INPUTS]
        x[1:n] = z[1:, :N_STATES]
        if self.terminal:
            blocks = stage_matrices(self._problem)
            after = blocks.Phi @ z[-1, :N_STATES] + blocks.Gamma @ z[-1, _INPUTS]
            x[n, :3] = after[PLATFORM]
        return u, x

    @property
    def _problem(self) -> WashoutProblem:
        if self.lifted.problem is None:
            raise ValueError("this lifted form does not know its problem")
        return self.lifted.problem

    def lifted_solution(
        self, u: FloatArray, x: FloatArray, pi: FloatArray, lam_lb: FloatArray, lam_ub: FloatArray
    ) -> dict[str, FloatArray | None]:
        """The lifted form's ``x, y, z, z_box`` (qpsolvers' convention) from a stage-wise answer.

        Parameters
        ----------
        u, x
            Padded (N+1, 2) and (N+1, 11): inputs and states per stage.
        pi
            Padded (N, 11): multipliers of the dynamics (HPIPM's sign, module docstring).
        lam_lb, lam_ub
            Padded (N+1, 5): box multipliers (>= 0), inputs first, then states.

        Returns
        -------
        dict
            ``x``, ``y`` (the start rows' multipliers recovered from
            stationarity at the fixed start state), ``z`` (terminal rows, or
            ``None``) and ``z_box``.
        """
        lifted = self.lifted
        n = lifted.n_samples
        stage = np.empty((n, STAGE_SIZE))
        stage[0, :N_STATES] = lifted.b[:N_STATES]
        stage[1:, :N_STATES] = x[1:n]
        stage[:, _INPUTS] = u[:n]
        net = lam_ub - lam_lb
        box = np.zeros((n, STAGE_SIZE))
        rows = np.arange(n)
        for j in range(int(self.nbu.max(initial=0))):
            on = rows[self.nbu[:n] > j]
            box[on, N_STATES + self.idxbu[on, j]] = net[on, j]
        for j in range(int(self.nbx.max(initial=0))):
            on = rows[self.nbx[:n] > j]
            box[on, self.idxbx[on, j]] = net[on, self.nbu[on] + j]
        x_vec = stage.reshape(-1)
        z_box = box.reshape(-1)
        m_dyn = n * N_STATES
        y = np.zeros(lifted.A.shape[0])
        y[N_STATES:m_dyn] = -pi[: n - 1].reshape(-1)
        z = None
        if self.terminal:
            last = net[self.N, self.nbu[self.N] :][: self.nbx[self.N]]
            where = dict(zip(self.idxbx[self.N, : self.nbx[self.N]].tolist(), last.tolist(), strict=True))
            y[m_dyn] = where[1]  # v after the last input = 0
            theta, d = where.get(0, 0.0), where.get(2, 0.0)
            z4 = np.array([max(theta, 0.0), max(-theta, 0.0), max(d, 0.0), max(-d, 0.0)])
            assert lifted.g_rows is not None
            z = z4[lifted.g_rows]
        # Stationarity at the start state (the first N_STATES rows of A select it): recover their y.
        grad = lifted.P @ x_vec + lifted.q + lifted.A.T @ y + z_box
        if lifted.G is not None and z is not None:
            grad += lifted.G.T @ z
        y[:N_STATES] = -grad[:N_STATES]
        return {"x": x_vec, "y": y, "z": z, "z_box": z_box}


def ocp_form(lifted: LiftedQP) -> OcpQP:
    """The stage-wise form of a lifted QP (module docstring), built in O(N) from its arrays."""
    if lifted.problem is None:
        raise ValueError("the OCP form needs a lifted form that knows its problem")
    blocks = stage_matrices(lifted.problem)
    W, Phi, Gamma = blocks.W, blocks.Phi, blocks.Gamma
    n = lifted.n_samples
    terminal = lifted.A.shape[0] > n * N_STATES  # the terminal row v = 0 follows the dynamics
    N = n
    nx = np.full(N + 1, N_STATES, dtype=np.int32)
    nx[0] = 0
    nx[N] = 3 if terminal else 0
    nu = np.full(N + 1, 2, dtype=np.int32)
    nu[N] = 0

    q_l = lifted.q.reshape(n, STAGE_SIZE)
    b_l = lifted.b[: n * N_STATES].reshape(n, N_STATES)
    lb_l = lifted.lb.reshape(n, STAGE_SIZE)
    ub_l = lifted.ub.reshape(n, STAGE_SIZE)
    start = b_l[0].copy()
    Wxx, Wux, Wuu = W[:N_STATES, :N_STATES], W[_INPUTS, :N_STATES], W[_INPUTS, _INPUTS]
    Phi_end = Phi[PLATFORM] if terminal else np.zeros((0, N_STATES))
    Gamma_end = Gamma[PLATFORM] if terminal else np.zeros((0, 2))

    # Dynamics: pool [start -> full, full -> full, full -> end, start -> end].
    A_index = np.ones(N, dtype=np.intp)
    A_index[0] = 0
    A_index[N - 1] = 2 if N > 1 else 3
    A = _pool([np.zeros((N_STATES, 0)), Phi, Phi_end, np.zeros((Phi_end.shape[0], 0))], A_index)
    B_index = np.zeros(N, dtype=np.intp)
    B_index[N - 1] = 1
    B = _pool([Gamma, Gamma_end], B_index)
    b = np.zeros((N, N_STATES))
    b[: N - 1] = b_l[1:]
    if N > 1:
        b[0] += Phi @ start
    else:
        b[0, : Phi_end.shape[0]] = Phi_end @ start

    cost_index = np.ones(N + 1, dtype=np.intp)
    cost_index[0] = 0
    cost_index[N] = 2
    nxe = 3 if terminal else 0
    Q = _pool([np.zeros((0, 0)), Wxx, np.zeros((nxe, nxe))], cost_index)
    S = _pool([np.zeros((2, 0)), Wux, np.zeros((0, nxe))], cost_index)
    R = _pool([Wuu, np.zeros((0, 0))], (cost_index == 2).astype(np.intp))
    q = np.zeros((N + 1, N_STATES))
    q[1:n] = q_l[1:, :N_STATES]
    r = np.zeros((N + 1, 2))
    r[:n] = q_l[:, _INPUTS]
    r[0] += Wux @ start
    constant = float(lifted.constant + 0.5 * start @ Wxx @ start + q_l[0, :N_STATES] @ start)

    # Boxes: the finite limits of each stage (stage 0's states are data, not boxed).
    nbu = np.zeros(N + 1, dtype=np.int32)
    idxbu = np.zeros((N + 1, 2), dtype=np.int32)
    lbu = np.zeros((N + 1, 2))
    ubu = np.zeros((N + 1, 2))
    nbx = np.zeros(N + 1, dtype=np.int32)
    idxbx = np.zeros((N + 1, 3), dtype=np.int32)
    lbx = np.zeros((N + 1, 3))
    ubx = np.zeros((N + 1, 3))
    finite_u = np.isfinite(ub_l[:, _INPUTS]) | np.isfinite(lb_l[:, _INPUTS])
    finite_x = np.isfinite(ub_l[:, PLATFORM]) | np.isfinite(lb_l[:, PLATFORM])
    finite_x[0] = False
    _boxes(finite_u, lb_l[:, _INPUTS], ub_l[:, _INPUTS], nbu[:n], idxbu[:n], lbu[:n], ubu[:n], offset=0)
    _boxes(finite_x, lb_l[:, PLATFORM], ub_l[:, PLATFORM], nbx[:n], idxbx[:n], lbx[:n], ubx[:n], offset=8)
    nbxe = np.zeros(N + 1, dtype=np.int32)
    idxbxe = np.zeros((N + 1, 1), dtype=np.int32)
    if terminal:
        assert lifted.h is not None and lifted.g_rows is not None
        h_all = np.full(4, np.inf)
        h_all[lifted.g_rows] = lifted.h
        v_end = float(lifted.b[-1])  # the last row of A: v after the last input = 0
        entries = [(0, -h_all[1], h_all[0]), (1, v_end, v_end), (2, -h_all[3], h_all[2])]
        entries = [e for e in entries if e[0] == 1 or np.isfinite(e[2])]
        nbx[N] = len(entries)
        for j, (i, lo, hi) in enumerate(entries):
            idxbx[N, j], lbx[N, j], ubx[N, j] = i, lo, hi
            if i == 1:
                idxbxe[N, 0] = j
        nbxe[N] = 1
    return OcpQP(
        nx=nx,
        nu=nu,
        nbx=nbx,
        nbu=nbu,
        nbxe=nbxe,
        A=A,
        B=B,
        Q=Q,
        S=S,
        R=R,
        b=b,
        q=q,
        r=r,
        idxbx=idxbx,
        lbx=lbx,
        ubx=ubx,
        idxbu=idxbu,
        lbu=lbu,
        ubu=ubu,
        idxbxe=idxbxe,
        constant=constant,
        lifted=lifted,
    )


def _boxes(
    finite: NDArray[np.bool_],
    lo: FloatArray,
    hi: FloatArray,
    count: IntArray,
    index: IntArray,
    lower: FloatArray,
    upper: FloatArray,
    *,
    offset: int,
) -> None:
    """Fill padded box arrays (in place) with the finite columns of ``lo``/``hi``, in column order."""
    count[:] = finite.sum(axis=1)
    slot = np.cumsum(finite, axis=1) - 1
    rows, cols = np.nonzero(finite)
    j = slot[rows, cols]
    index[rows, j] = cols + offset
    lower[rows, j] = lo[rows, cols]
    upper[rows, j] = hi[rows, cols]
