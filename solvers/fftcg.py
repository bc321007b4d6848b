r"""``fftcg``: a matrix-free interior-point method for the washout QP.

The problem is the operator form (Cho et al., Sec. 3.2):

.. math::
    \min_u \tfrac12 u^T H u + c^T u \quad\text{s.t.}\quad
    |u| \le u_{\max},\; |M_\theta u| \le \theta_{\max},\; |M_v u| \le v_{\max},
    \; |L u| \le d_{\max},

with ``H = 2 (K^T Q_e K + R_s)``. Every product with ``H``, ``K``, ``M`` and
``L`` goes through the form's FFT / cumulative-sum operators; only O(N)
numbers are stored.

Method
------
A primal-dual interior-point method (Mehrotra predictor-corrector) started at
the strictly feasible point ``u = 0``. Slacks are updated from the exact change
of ``C u``, so every iterate stays strictly inside all limits. Each Newton step
solves

.. math:: S\,\Delta u = r, \qquad S = H + C^T \Sigma C,

by preconditioned CG (``scipy.sparse.linalg.cg``) with the true ``S`` applied
matrix-free (FFT products), started from the preconditioned right-hand side.
The preconditioner is built from the state-space model that generates ``K``
(:mod:`.riccati`): ``S x = r`` is the optimality condition of a
linear-quadratic control problem whose state is the vestibular state plus
``(theta, v, d)``, solved exactly by a backward Riccati recursion and a forward
sweep in O(N) time, storing 25 numbers per sample. In exact arithmetic it is
``S^{-1}``; CG removes the rounding (a few iterations late in the run, when the
barrier weights span many decades), so the inner iteration count does not grow
with N. The tilt integrator ``g/s`` that makes ``H`` badly conditioned for
plain or circulant-preconditioned CG is a state of the recursion and costs
nothing extra.

(A banded Woodbury preconditioner on the rational form of each channel was
tried first and dropped: it is a normal-equations form of filters with poles
at or near ``z = 1`` and loses accuracy as the barrier weights spread; see
``docs/fftcg.md``.)

Stopping rule
-------------
Let ``merit = max(||H u + c + C^T (z_h - z_l)||_inf, s^T z)`` (dual residual
and complementarity, which bounds the duality gap of the strictly feasible
iterate). Stop with ``optimal`` when ``merit <= eps_abs``; with
``inaccurate`` when it has not improved for ``_STALL`` iterations (rounding),
returning the best iterate; with ``max_iter`` or ``time_limit`` at those limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator, cg

from .riccati import RiccatiFactor, augmented_model

__all__ = ["FFTCGResult", "FFTCGSettings", "fftcg"]

FloatArray = NDArray[np.float64]

_STALL = 5
"""Iterations without a new best dual residual, once complementarity is met, before giving up."""


@dataclass(frozen=True)
class FFTCGSettings:
    """Settings of :func:`fftcg` (keyword-only in use).

    Parameters
    ----------
    eps_abs
        Tolerance on the dual residual and on the complementarity ``s^T z``.
    max_iter
        Maximum number of interior-point iterations.
    cg_rtol
        Relative tolerance of each inner CG solve (on the 2-norm of the residual).
    cg_max_iter
        Maximum CG iterations per solve.
    step_fraction
        Fraction of the step to the boundary taken (``< 1`` keeps iterates interior).
    time_limit_s
        Wall-clock limit [s].
    """

    eps_abs: float = 1e-9
    max_iter: int = 200
    cg_rtol: float = 1e-14
    cg_max_iter: int = 50
    step_fraction: float = 0.995
    time_limit_s: float = math.inf

    def __post_init__(self) -> None:
        if not (self.eps_abs > 0 and math.isfinite(self.eps_abs)):
            raise ValueError(f"eps_abs must be finite and > 0, got {self.eps_abs}")
        if self.max_iter < 1 or self.cg_max_iter < 1:
            raise ValueError("max_iter and cg_max_iter must be >= 1")
        if not 0 < self.step_fraction < 1:
            raise ValueError(f"step_fraction must be in (0, 1), got {self.step_fraction}")
        if not 0 < self.cg_rtol < 1:
            raise ValueError(f"cg_rtol must be in (0, 1), got {self.cg_rtol}")
        if not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s}")


@dataclass
class FFTCGResult:
    """Outcome of :func:`fftcg`.

    ``status`` is one of ``optimal``, ``inaccurate`` (complementarity met, dual
    residual stalled above the tolerance), ``max_iter``, ``time_limit``.
    ``z`` and ``z_box`` are the multipliers in the layout of the operator
    form's standard view (rows ``[M; -M; L N; -L N]`` of ``F`` and the box).
    """

    x: FloatArray
    status: str
    iterations: int
    cg_iterations: list[int]
    dual_residual: float
    complementarity: float
    z: FloatArray
    z_box: FloatArray
    setup_time_s: float
    solve_time_s: float
    history: list[dict[str, float]] = field(default_factory=list)


@dataclass
class _Channel:
    """One limited quantity ``y = P u`` with ``|y(k)| <= lim`` on rows ``k >= first``."""

    name: str
    lim: float
    first: int  # first constrained sample (1 for theta, v, d: they start at 0)


class _Constraints:
    """The limited quantities of the washout QP, applied through the operator form."""

    def __init__(self, op: Any) -> None:
        self.op = op
        self.n = op.n_samples
        names = ("theta_dot", "a_x", "theta", "v", "d")
        first = (0, 0, 1, 1, 1)
        self.channels = [
            _Channel(name, float(lim), f)
            for name, lim, f in zip(names, op.lim, first, strict=True)
            if math.isfinite(lim)
        ]

    def apply(self, u: FloatArray) -> dict[str, FloatArray]:
        """Values of every limited quantity for ``u`` of shape (n, 2)."""
        out: dict[str, FloatArray] = {}
        names = {c.name for c in self.channels}
        if "theta_dot" in names:
            out["theta_dot"] = u[:, 0].copy()
        if "a_x" in names:
            out["a_x"] = u[:, 1].copy()
        if "theta" in names or "v" in names:
            mv = self.op.M.matvec(u.reshape(-1)).reshape(self.n, 2)
            if "theta" in names:
                out["theta"] = mv[:, 0].copy()
            if "v" in names:
                out["v"] = mv[:, 1].copy()
        if "d" in names:
            out["d"] = self.op.L.matvec(u[:, 1])
        return out

    def adjoint(self, w: dict[str, FloatArray]) -> FloatArray:
        """``C^T w`` as an (n, 2) array."""
        out = np.zeros((self.n, 2))
        if "theta_dot" in w:
            out[:, 0] += w["theta_dot"]
        if "a_x" in w:
            out[:, 1] += w["a_x"]
        if "theta" in w or "v" in w:
            y = np.zeros((self.n, 2))
            if "theta" in w:
                y[:, 0] = w["theta"]
            if "v" in w:
                y[:, 1] = w["v"]
            out += self.op.M.rmatvec(y.reshape(-1)).reshape(self.n, 2)
        if "d" in w:
            out[:, 1] += self.op.L.rmatvec(w["d"])
        return out


def fftcg(op: Any, settings: FFTCGSettings | None = None) -> FFTCGResult:
    """Solve the operator-form washout QP; see the module docstring for the method.

    Parameters
    ----------
    op
        A :class:`qpwash.forms.OperatorQP`.
    settings
        :class:`FFTCGSettings`; defaults if omitted.

    Returns
    -------
    FFTCGResult
        The solution ``x`` (interleaved, length 2(N+1)), strictly inside every
        limit, with multipliers and iteration counts.
    """
    settings = settings or FFTCGSettings()
    t_start = time.perf_counter()
    n, dt = op.n_samples, op.dt
    cons = _Constraints(op)
    Qe = op.Qe.reshape(n, 2)
    Rs = op.Rs.reshape(n, 2)
    c = op.c.reshape(n, 2)
    A, B, C, D = op.state_space
    model = augmented_model(A, B, C, D, dt)
    w_out = 2.0 * Qe[0]

    def H(u: FloatArray) -> FloatArray:
        return np.asarray(op.H.matvec(u.reshape(-1))).reshape(n, 2)

    # Strictly feasible start: u = 0, slacks = limits.
    u = np.zeros((n, 2))
    s_l: dict[str, FloatArray] = {}
    s_h: dict[str, FloatArray] = {}
    z_l: dict[str, FloatArray] = {}
    z_h: dict[str, FloatArray] = {}
    masks: dict[str, FloatArray] = {}
    for ch in cons.channels:
        mask = np.ones(n)
        mask[: ch.first] = 0.0
        masks[ch.name] = mask
        s_l[ch.name] = np.full(n, ch.lim)
        s_h[ch.name] = np.full(n, ch.lim)
        z0 = mask * 1.0 / ch.lim
        z_l[ch.name] = z0.copy()
        z_h[ch.name] = z0.copy()
    m_total = sum(2 * float(np.sum(masks[ch.name])) for ch in cons.channels)
    setup_time = time.perf_counter() - t_start

    history: list[dict[str, float]] = []
    cg_counts: list[int] = []
    status = "max_iter"
    iteration = 0
    dual_res = math.inf
    compl = math.inf
    best: tuple[Any, ...] | None = None
    t_solve = time.perf_counter()
    for iteration in range(1, settings.max_iter + 1):
        g = cons.apply(u)
        w = {name: masks[name] * (z_h[name] - z_l[name]) for name in g}
        r_d = H(u) + c + cons.adjoint(w)
        r_lo = {name: masks[name] * (g[name] + lim - s_l[name]) for name, lim in _lims(cons)}
        r_hi = {name: masks[name] * (lim - g[name] - s_h[name]) for name, lim in _lims(cons)}
        compl = float(sum(np.sum(masks[k] * (s_l[k] * z_l[k] + s_h[k] * z_h[k])) for k in g))
        dual_res = float(np.max(np.abs(r_d)))
        history.append({"iteration": iteration, "dual_residual": dual_res, "complementarity": compl})
        merit = max(dual_res, compl)
        if best is None or merit < best[0]:
            best = (merit, iteration, u.copy(), _copy(z_l), _copy(z_h), dual_res, compl)
        if merit <= settings.eps_abs:
            status = "optimal"
            break
        if iteration - best[1] >= _STALL:
            # Rounding (barrier weights spanning many decades) has stopped the
            # progress: return the best iterate seen.
            status = "inaccurate"
            break
        if time.perf_counter() - t_start > settings.time_limit_s:
            status = "time_limit"
            break
        mu = compl / max(m_total, 1.0)
        sigma_l = {k: masks[k] * z_l[k] / s_l[k] for k in g}
        sigma_h = {k: masks[k] * z_h[k] / s_h[k] for k in g}
        sigma = {k: sigma_l[k] + sigma_h[k] for k in g}

        # Preconditioner: the exact Riccati factorisation of S = H + C' Sigma C.
        d_in = 2.0 * Rs.copy()
        if "theta_dot" in sigma:
            d_in[:, 0] += sigma["theta_dot"]
        if "a_x" in sigma:
            d_in[:, 1] += sigma["a_x"]
        w_state = np.zeros((n, 3))
        for col, name in enumerate(("theta", "v", "d")):
            if name in sigma:
                w_state[:, col] = sigma[name]
        pre = RiccatiFactor(model, w_out, d_in, w_state)

        def S(x: FloatArray, sigma: dict[str, FloatArray] = sigma) -> FloatArray:
            x2 = x.reshape(n, 2)
            cx = cons.apply(x2)
            return (H(x2) + cons.adjoint({k: sigma[k] * cx[k] for k in cx})).reshape(-1)

        S_op = LinearOperator((2 * n, 2 * n), matvec=S, dtype=np.float64)
        P_op = LinearOperator(
            (2 * n, 2 * n),
            matvec=lambda r, pre=pre: pre.solve(r.reshape(n, 2)).reshape(-1),
            dtype=np.float64,
        )

        def newton(
            rc_l: dict[str, FloatArray],
            rc_h: dict[str, FloatArray],
            *,
            g: dict[str, FloatArray] = g,
            r_d: FloatArray = r_d,
            r_lo: dict[str, FloatArray] = r_lo,
            r_hi: dict[str, FloatArray] = r_hi,
            pre: RiccatiFactor = pre,
            S_op: LinearOperator = S_op,
            P_op: LinearOperator = P_op,
        ) -> tuple[Any, ...]:
            # rhs = -r_d + C'[ S_l^-1(-rc_l - Z_l r_lo) - S_h^-1(-rc_h - Z_h r_hi) ]
            wv = {
                k: masks[k]
                * ((-rc_l[k] - z_l[k] * r_lo[k]) / s_l[k] - (-rc_h[k] - z_h[k] * r_hi[k]) / s_h[k])
                for k in g
            }
            rhs = (-r_d + cons.adjoint(wv)).reshape(-1)
            count = [0]

            def cb(_: Any) -> None:
                count[0] += 1

            x0 = pre.solve(rhs.reshape(n, 2)).reshape(-1)
            du, _info = cg(
                S_op,
                rhs,
                x0=x0,
                rtol=settings.cg_rtol,
                atol=0.1 * settings.eps_abs,
                maxiter=settings.cg_max_iter,
                M=P_op,
                callback=cb,
            )
            cg_counts.append(count[0])
            du2 = du.reshape(n, 2)
            cdu = cons.apply(du2)
            ds_l = {k: masks[k] * (cdu[k] + r_lo[k]) for k in g}
            ds_h = {k: masks[k] * (-cdu[k] + r_hi[k]) for k in g}
            dz_l = {k: masks[k] * (-rc_l[k] - z_l[k] * ds_l[k]) / s_l[k] for k in g}
            dz_h = {k: masks[k] * (-rc_h[k] - z_h[k] * ds_h[k]) / s_h[k] for k in g}
            return du2, ds_l, ds_h, dz_l, dz_h

        rc_l = {k: masks[k] * s_l[k] * z_l[k] for k in g}
        rc_h = {k: masks[k] * s_h[k] * z_h[k] for k in g}
        du, ds_l, ds_h, dz_l, dz_h = newton(rc_l, rc_h)
        a_p = _max_step([(s_l, ds_l), (s_h, ds_h)], masks)
        a_d = _max_step([(z_l, dz_l), (z_h, dz_h)], masks)
        alpha = min(a_p, a_d)
        mu_aff = float(
            sum(
                np.sum(
                    masks[k]
                    * (
                        (s_l[k] + alpha * ds_l[k]) * (z_l[k] + alpha * dz_l[k])
                        + (s_h[k] + alpha * ds_h[k]) * (z_h[k] + alpha * dz_h[k])
                    )
                )
                for k in g
            )
        ) / max(m_total, 1.0)
        sig = (mu_aff / mu) ** 3 if mu > 0 else 0.0
        rc_l = {k: masks[k] * (s_l[k] * z_l[k] + ds_l[k] * dz_l[k] - sig * mu) for k in g}
        rc_h = {k: masks[k] * (s_h[k] * z_h[k] + ds_h[k] * dz_h[k] - sig * mu) for k in g}
        du, ds_l, ds_h, dz_l, dz_h = newton(rc_l, rc_h)
        a_p = _max_step([(s_l, ds_l), (s_h, ds_h)], masks)
        a_d = _max_step([(z_l, dz_l), (z_h, dz_h)], masks)
        alpha = min(1.0, settings.step_fraction * min(a_p, a_d))
        history[-1]["alpha"] = alpha
        u = u + alpha * du
        for k in g:
            s_l[k] = s_l[k] + alpha * ds_l[k]
            s_h[k] = s_h[k] + alpha * ds_h[k]
            z_l[k] = z_l[k] + alpha * dz_l[k]
            z_h[k] = z_h[k] + alpha * dz_h[k]
    solve_time = time.perf_counter() - t_solve
    if best is not None:
        _, best_iteration, u, z_l, z_h, dual_res, compl = best
        iteration = best_iteration - 1  # Newton steps taken to reach it

    z_std, z_box = _multipliers(cons, z_l, z_h, masks, n)
    return FFTCGResult(
        x=u.reshape(-1),
        status=status,
        iterations=iteration,
        cg_iterations=cg_counts,
        dual_residual=dual_res,
        complementarity=compl,
        z=z_std,
        z_box=z_box,
        setup_time_s=setup_time,
        solve_time_s=solve_time,
        history=history,
    )


def _copy(values: dict[str, FloatArray]) -> dict[str, FloatArray]:
    return {k: v.copy() for k, v in values.items()}


def _lims(cons: _Constraints) -> list[tuple[str, float]]:
    return [(ch.name, ch.lim) for ch in cons.channels]


def _max_step(
    pairs: list[tuple[dict[str, FloatArray], dict[str, FloatArray]]], masks: dict[str, FloatArray]
) -> float:
    """Largest ``a <= 1`` with ``v + a dv >= 0`` for every pair on unmasked rows."""
    step = 1.0
    for values, deltas in pairs:
        for k, v in values.items():
            dv = deltas[k]
            neg = (dv < 0) & (masks[k] > 0)
            if np.any(neg):
                step = min(step, float(np.min(-v[neg] / dv[neg])))
    return step


def _multipliers(
    cons: _Constraints,
    z_l: dict[str, FloatArray],
    z_h: dict[str, FloatArray],
    masks: dict[str, FloatArray],
    n: int,
) -> tuple[FloatArray, FloatArray]:
    """Map the multipliers onto the operator form's standard view (``G = F[4n:]``, box)."""
    z_box = np.zeros((n, 2))
    for col, name in enumerate(("theta_dot", "a_x")):
        if name in z_l:
            z_box[:, col] = masks[name] * (z_h[name] - z_l[name])
    z_m_hi = np.zeros((n, 2))
    z_m_lo = np.zeros((n, 2))
    for col, name in enumerate(("theta", "v")):
        if name in z_l:
            z_m_hi[:, col] = masks[name] * z_h[name]
            z_m_lo[:, col] = masks[name] * z_l[name]
    z_d_hi = masks["d"] * z_h["d"] if "d" in z_l else np.zeros(n)
    z_d_lo = masks["d"] * z_l["d"] if "d" in z_l else np.zeros(n)
    z = np.concatenate([z_m_hi.reshape(-1), z_m_lo.reshape(-1), z_d_hi, z_d_lo])
    return z, z_box.reshape(-1)
