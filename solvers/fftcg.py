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
matrix-free. The preconditioner is an *exact* structured inverse of ``S`` in
exact arithmetic: each output channel of ``K`` (and ``M``, ``L``) is a rational
filter ``T(den)^{-1} T(num)`` with banded lower-triangular Toeplitz factors, so
with ``S = D + B^T A^{-T} W A^{-1} B`` (``D`` diagonal: input weights and box
barriers; ``W`` diagonal: sensation weights and state barriers) the Woodbury
identity gives

.. math:: S^{-1} r = D^{-1} r - D^{-1} B^T (A W^{-1} A^T + B D^{-1} B^T)^{-1} B D^{-1} r,

where the middle matrix is symmetric positive definite and banded (bandwidth
about ``m (p + 1)`` for ``m`` channels of order ``p``), factored by LAPACK's
banded Cholesky in O(N). Rounding makes it inexact (cancellation in the
subtraction), and CG removes that error in a few iterations; the count does
not grow with N because the preconditioner is exact up to rounding.

The tilt path ``g/s`` that makes ``H`` badly conditioned (its Markov
parameters do not decay) is no obstacle here: its integrator is a factor of
``den`` and is inverted exactly by the banded solve.

Stopping rule
-------------
Stop when the dual residual ``||H u + c + C^T (z_h - z_l)||_inf <= eps_abs``
and the complementarity ``s^T z <= eps_abs`` (which bounds the duality gap of
the strictly feasible iterate), or after ``max_iter`` iterations
(``max_iter``) or ``time_limit_s`` (``time_limit``). If the complementarity is
met but the dual residual has not improved for a few iterations (the inner
solves have lost accuracy), stop with ``inaccurate``.

Known limitation (measured, see ``docs/fftcg.md``): the banded matrix is the
normal-equations form of filters with poles at or near ``z = 1`` (tilt
integrator, SCC adaptation, the kinematic integrators), so its condition
number grows with N and with the spread of the barrier weights; late in the
interior-point run the preconditioner loses accuracy and CG counts grow.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator, cg

__all__ = ["FFTCGResult", "FFTCGSettings", "fftcg"]

FloatArray = NDArray[np.float64]

_REFINE = 0
_STALL = 5
"""Iterations without a new best dual residual, once complementarity is met, before giving up."""
"""Iterative-refinement steps of each banded solve."""
_WRANGE = 1e-10
_SHIFTS = (0.0, 1e-15, 1e-14, 1e-13, 1e-12, 1e-11, 1e-10, 1e-9, 1e-8)
"""Relative diagonal shifts tried, smallest first, on the unit-diagonal-scaled banded matrix."""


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
    cg_rtol: float = 1e-10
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


def _ltoeplitz_filter(coef: FloatArray, x: FloatArray) -> FloatArray:
    """``T(coef) x`` for a short coefficient vector (banded lower-triangular Toeplitz)."""
    return np.convolve(x, coef)[: x.size]


class _BandedInverse:
    """Exact-in-arithmetic inverse of ``S = D + B^T A^{-T} W A^{-1} B`` (module docstring)."""

    def __init__(
        self,
        channels: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]],
        d: FloatArray,
    ) -> None:
        # channels: (den, num_theta_dot, num_a_x, w) per output channel; d: (n, 2).
        self.channels = channels
        self.d_inv = 1.0 / d
        n = d.shape[0]
        m = len(channels)
        self.n, self.m = n, m
        order = max(max(len(den), len(a), len(b)) for den, a, b, _ in channels) - 1
        self.bw = m * (order + 1)
        ab = np.zeros((self.bw + 1, m * n))
        for j, (den, _, _, w) in enumerate(channels):
            w_inv = 1.0 / w
            for delta in range(len(den)):
                coef = np.zeros(len(den))
                coef[delta:] = den[delta:] * den[: len(den) - delta]
                vals = np.convolve(w_inv, coef)[:n]
                self._add(ab, j, j, delta, vals)
        for i in range(2):
            dinv = self.d_inv[:, i]
            for j, chan_j in enumerate(channels):
                bj = chan_j[1 + i]
                if not np.any(bj):
                    continue
                for jp, chan_jp in enumerate(channels):
                    bjp = chan_jp[1 + i]
                    if not np.any(bjp):
                        continue
                    for delta in range(-(len(bjp) - 1), len(bj)):
                        offset = delta * m + (j - jp)
                        if offset < 0:
                            continue
                        coef = np.zeros(len(bj))
                        for r in range(len(bj)):
                            if 0 <= r - delta < len(bjp):
                                coef[r] = bj[r] * bjp[r - delta]
                        if not np.any(coef):
                            continue
                        vals = np.convolve(dinv, coef)[:n]
                        self._add(ab, j, jp, delta, vals)
        # Symmetric diagonal scaling, then a relative shift: the slow poles of the
        # vestibular filters make T nearly singular in a few low-frequency modes;
        # the shift trades exactness there for a stable factorisation (CG fixes it).
        scale = 1.0 / np.sqrt(ab[0])
        for o in range(self.bw + 1):
            ab[o, : m * n - o] *= scale[o:] * scale[: m * n - o]
        self.scale = scale
        self.ab = ab
        self.shift = 0.0
        for shift in _SHIFTS:
            trial = ab.copy()
            trial[0] += shift
            try:
                self.factor = sla.cholesky_banded(trial, lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                continue
            self.shift = shift
            break
        else:
            raise np.linalg.LinAlgError("banded preconditioner could not be factored")

    def _add(self, ab: FloatArray, j: int, jp: int, delta: int, vals: FloatArray) -> None:
        """Add ``vals[k]`` to ``T[(k, j), (k - delta, jp)]`` for valid ``k``."""
        m, n = self.m, self.n
        offset = delta * m + (j - jp)
        k0 = max(delta, 0)
        k1 = n if delta >= 0 else n + delta
        cols = (np.arange(k0, k1) - delta) * m + jp
        ab[offset, cols] += vals[k0:k1]

    def _matvec_scaled(self, x: FloatArray) -> FloatArray:
        """Product with the scaled, unshifted banded matrix (symmetric, lower storage)."""
        ab = self.ab
        y = ab[0] * x
        for o in range(1, ab.shape[0]):
            band = ab[o, : x.size - o]
            y[o:] += band * x[: x.size - o]
            y[: x.size - o] += band * x[o:]
        return y

    def _solve_scaled(self, rhs: FloatArray) -> FloatArray:
        """Cholesky solve plus iterative refinement against the unshifted matrix."""
        x = sla.cho_solve_banded((self.factor, True), rhs, check_finite=False)
        for _ in range(_REFINE):
            r = rhs - self._matvec_scaled(x)
            x = x + sla.cho_solve_banded((self.factor, True), r, check_finite=False)
        return x

    def _B(self, x: FloatArray) -> FloatArray:
        out = np.empty((self.n, self.m))
        for j, (_, b0, b1, _) in enumerate(self.channels):
            out[:, j] = _ltoeplitz_filter(b0, x[:, 0]) + _ltoeplitz_filter(b1, x[:, 1])
        return out

    def _BT(self, y: FloatArray) -> FloatArray:
        out = np.zeros((self.n, 2))
        for j, (_, b0, b1, _) in enumerate(self.channels):
            rev = y[::-1, j]
            out[:, 0] += _ltoeplitz_filter(b0, rev)[::-1]
            out[:, 1] += _ltoeplitz_filter(b1, rev)[::-1]
        return out

    def solve(self, r: FloatArray) -> FloatArray:
        """Apply the structured inverse to ``r`` of shape (n, 2)."""
        dr = self.d_inv * r
        rhs = self._B(dr).reshape(-1)
        mu = self.scale * self._solve_scaled(self.scale * rhs)
        return self.d_inv * (r - self._BT(mu.reshape(self.n, self.m)))


def _rational_channels(op: Any) -> list[tuple[FloatArray, FloatArray, FloatArray, str]]:
    """``(den, num_theta_dot, num_a_x, name)`` for q_hat and a_hat, in powers of z^-1."""
    rational = op.rational
    out = []
    if (0, 0) in rational:
        num, den = rational[(0, 0)]
        out.append((den, num, np.zeros(1), "q_hat"))
    num_p, den_p = rational[(1, 0)]
    num_a, den_a = rational[(1, 1)]
    # Common denominator: den_p = den_a * (1 - z^-1) (the tilt integrator).
    integrator = np.polydiv(den_p, den_a)
    quotient, remainder = integrator
    if np.max(np.abs(remainder), initial=0.0) > 1e-9 * np.max(np.abs(den_p)):
        # General case: cross-multiply.
        den = np.convolve(den_p, den_a)
        out.append((den, np.convolve(num_p, den_a), np.convolve(num_a, den_p), "a_hat"))
    else:
        out.append((den_p, num_p, np.convolve(num_a, quotient), "a_hat"))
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
    sens = _rational_channels(op)
    weights = {"q_hat": 2.0 * Qe[:, 0], "a_hat": 2.0 * Qe[:, 1]}
    sens = [ch for ch in sens if np.any(weights[ch[3]] > 0)]
    state_filters = {
        "theta": (np.array([1.0, -1.0]), np.array([0.0, dt]), np.zeros(1)),
        "v": (np.array([1.0, -1.0]), np.zeros(1), np.array([0.0, dt])),
        "d": (np.array([1.0, -2.0, 1.0]), np.zeros(1), 0.5 * dt**2 * np.array([0.0, 1.0, 1.0])),
    }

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
        if dual_res <= settings.eps_abs and compl <= settings.eps_abs:
            status = "optimal"
            iteration -= 1
            break
        best = min(h["dual_residual"] for h in history)
        if (
            compl <= settings.eps_abs
            and len(history) > _STALL
            and all(h["dual_residual"] > best for h in history[-_STALL:])
        ):
            # Complementarity has converged but the inner solves no longer
            # reduce the dual residual: the multipliers are inaccurate.
            status = "inaccurate"
            iteration -= 1
            break
        if time.perf_counter() - t_start > settings.time_limit_s:
            status = "time_limit"
            iteration -= 1
            break
        mu = compl / max(m_total, 1.0)
        sigma_l = {k: masks[k] * z_l[k] / s_l[k] for k in g}
        sigma_h = {k: masks[k] * z_h[k] / s_h[k] for k in g}
        sigma = {k: sigma_l[k] + sigma_h[k] for k in g}

        # Preconditioner for S = H + C' Sigma C.
        d = 2.0 * Rs.copy()
        if "theta_dot" in sigma:
            d[:, 0] += sigma["theta_dot"]
        if "a_x" in sigma:
            d[:, 1] += sigma["a_x"]
        d = np.maximum(d, 1e-12 * max(float(np.max(d)), 1.0))
        chans = [(den, b0, b1, weights[name]) for den, b0, b1, name in sens]
        for name in ("theta", "v", "d"):
            if name in sigma:
                wv = sigma[name].copy()
                wv = np.maximum(wv, _WRANGE * max(float(np.max(wv)), 1e-300))
                den, b0, b1 = state_filters[name]
                chans.append((den, b0, b1, wv))
        pre = _BandedInverse(chans, d)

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
            pre: _BandedInverse = pre,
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
        u = u + alpha * du
        for k in g:
            s_l[k] = s_l[k] + alpha * ds_l[k]
            s_h[k] = s_h[k] + alpha * ds_h[k]
            z_l[k] = z_l[k] + alpha * dz_l[k]
            z_h[k] = z_h[k] + alpha * dz_h[k]
    solve_time = time.perf_counter() - t_solve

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
