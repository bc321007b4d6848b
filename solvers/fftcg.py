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
the strictly feasible point ``u = 0``. The slacks are never stored: each
compiled sweep (:mod:`.fftcg_kernels`) recomputes ``y = C u`` by running sums
and takes ``s = lim -+ y``, so every iterate stays strictly inside all limits
(no projection, no tightening). Each Newton step solves

.. math:: S\,\Delta u = r, \qquad S = H + C^T \Sigma C,

exactly by a Riccati recursion (:mod:`.riccati`): ``S x = r`` is the
optimality condition of a linear-quadratic control problem whose state is the
vestibular state plus the platform states with a finite limit, solved by a
backward pass, a backward affine pass and a forward sweep in O(N) time. The
tilt integrator ``g/s`` that makes ``H`` badly conditioned for plain or
circulant-preconditioned CG is a state of the recursion and costs nothing
extra. ``H`` itself is applied once per iteration, by FFT products, for the
residual ``H u + c``; that residual corrects what rounding leaves in a step.
With ``segment`` set the factor keeps the Riccati matrix every ``segment``
samples and recomputes gains per segment (and the barrier weights from the
iterate), so it stores no per-sample number; the predictor's backward pass
runs inside the factor pass.

PCG on the true ``S`` around the Riccati solve (``cg_max_iter > 0``) was the
first design; it gave no accuracy gain and its recurrence residual drifted
late in the run (``docs/fftcg.md``). A banded Woodbury preconditioner on the
rational form of each channel was tried before that and dropped.

Stopping rule
-------------
``optimal`` when the complementarity ``s^T z`` (which bounds the duality gap
of the strictly feasible iterate) is at most ``eps`` and the dual residual
``||H u + c + C^T (z_h - z_l)||_inf`` at most ``eps max(1, ||c||_inf)`` (see
:class:`FFTCGSettings`); ``max_iter`` or ``time_limit`` at those limits.
``inaccurate`` when neither measure (each over its tolerance) has fallen by 10 %
for ``_STALL`` iterations (:class:`_Progress`; judged apart, because far from
the central path ``s^T z`` grows while the dual residual falls by decades), or
when a step breaks down (a direction that is not finite, a division by zero,
no step length that keeps every recomputed slack positive): the iterate
before it is returned with the reason in ``message``, never an exception.

Rounding floor: a slack is recomputed as ``lim -+ y``, so it is known only to
the spacing of the doubles at the limit, and rounding ``u + alpha du`` moves the
running sums of ``theta``, ``v``, ``d`` by about ``dt sqrt(N)`` and
``dt^2 N^1.5`` spacings of ``u``. The corrector never aims a slack below that
level (``_Limits.set_floor``), a step whose recomputed slacks are not all
positive is halved, and inputs are snapped strictly inside their limits. Where
steps had to be cut, or the run stalls or breaks down, with the dual test met
and ``s^T z <= eps max(1, |J|)``, the answer is ``optimal`` with ``message``
saying so (the floor ``sum z delta`` exceeds ``eps`` at N = 1e5 for eps = 1e-9).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator, cg

from . import fftcg_kernels as kern
from .riccati import KINEMATIC, RiccatiFactor, Weights, augmented_model

__all__ = ["FFTCGResult", "FFTCGSettings", "fftcg"]

FloatArray = NDArray[np.float64]

_STALL = 5
"""Iterations without progress (see :class:`_Progress`) before giving up (rounding)."""
_BACKTRACK = 8
"""Halvings of a step whose recomputed slacks are not all positive before giving up."""
_FLOOR = "s'z = {:.3g} ({:.3g} of max(1, |J|)): stopped at the rounding floor of the recomputed slacks"
_FLOOR_FACTOR = 16.0
"""Safety factor on a channel's rounding level for the lowest slack the centring aims at."""
_PROGRESS = 0.9
"""A scaled measure that falls below this fraction of its value at the last progress is progress."""

_NAMES = ("theta_dot", "a_x", "theta", "v", "d")
_FIRST = (0, 0, 1, 1, 1)


@dataclass(frozen=True)
class FFTCGSettings:
    """Settings of :func:`fftcg` (keyword-only in use).

    Parameters
    ----------
    eps
        Tolerance: stop when the complementarity ``s^T z`` (which bounds the
        duality gap of the strictly feasible iterate) is at most ``eps`` and
        the dual residual at most ``eps max(1, ||c||_inf)``. The dual test is
        relative because an FFT product with ``H`` carries a rounding error of
        about ``1e-16 ||H|| ||u||``, and ``||H||`` grows like ``N^2`` (the tilt
        integrator).
    max_iter
        Maximum number of interior-point iterations.
    segment
        ``None`` stores the Riccati gains of the whole horizon (fastest; 23 to
        25 numbers per sample); an integer ``B`` keeps the Riccati matrix every
        ``B`` samples and recomputes gains per segment (``O(B + N/B)`` memory
        for the factor, about three times the factorisation work).
    cg_max_iter
        PCG refinement iterations on the true ``S`` (FFT products) after each
        Riccati solve; 0 (the default) trusts the Riccati solve, which was
        measured to be as accurate as the FFT products themselves.
    cg_rtol
        Relative tolerance of the PCG refinement.
    step_fraction
        Fraction of the step to the boundary taken (``< 1`` keeps iterates interior).
    time_limit_s
        Wall-clock limit [s].
    """

    eps: float = 1e-9
    max_iter: int = 200
    segment: int | None = None
    cg_max_iter: int = 0
    cg_rtol: float = 1e-14
    step_fraction: float = 0.995
    time_limit_s: float = math.inf

    def __post_init__(self) -> None:
        if not (0 < self.eps < 1):
            raise ValueError(f"eps must be in (0, 1), got {self.eps}")
        if self.max_iter < 1 or self.cg_max_iter < 0:
            raise ValueError("max_iter must be >= 1 and cg_max_iter >= 0")
        if self.segment is not None and self.segment < 1:
            raise ValueError(f"segment must be >= 1 or None, got {self.segment}")
        if not 0 < self.step_fraction < 1:
            raise ValueError(f"step_fraction must be in (0, 1), got {self.step_fraction}")
        if not 0 < self.cg_rtol < 1:
            raise ValueError(f"cg_rtol must be in (0, 1), got {self.cg_rtol}")
        if not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s}")


@dataclass
class FFTCGResult:
    """Outcome of :func:`fftcg`.

    ``status`` is one of ``optimal``, ``inaccurate`` (no progress for
    ``_STALL`` iterations, or a step broke down), ``max_iter``, ``time_limit``,
    ``error`` (a residual at the iterate is not finite: bad data); ``message``
    gives the reason of any but a plain ``optimal``, ``max_iter`` or
    ``time_limit``. The last iterate is returned in every case (strictly
    feasible). ``z`` and ``z_box`` are the multipliers in the layout of the
    operator form's standard view (rows ``[M; -M; L N; -L N]`` of ``F`` and the
    box).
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
    message: str = ""


class _Limits:
    """The finite limits of the problem, in the layout of :mod:`.fftcg_kernels`."""

    def __init__(self, op: Any) -> None:
        active = [i for i in range(5) if math.isfinite(op.lim[i])]
        self.dt = float(op.dt)
        self.chan = np.array(active, dtype=np.int64)
        self.lim = np.array([op.lim[i] for i in active], dtype=float)
        self.first = np.array([_FIRST[i] for i in active], dtype=np.int64)
        self.kinematic = tuple(KINEMATIC[i - 2] for i in active if i >= 2)
        needed = set(self.kinematic) | ({"v"} if "d" in self.kinematic else set())
        kept = [name for name in KINEMATIC if name in needed]
        self.state_col = np.array([kept.index(k) if k in kept else -1 for k in KINEMATIC], dtype=np.int64)
        self.n_states = len(kept)
        self.n_rows = int(sum(op.n_samples - f for f in self.first))
        self.floor = np.zeros(len(active))

    def floor_gap(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray) -> float:
        """``sum_c floor_c sum_k (z_l + z_h)_kc``: the share of ``s'z`` the rounding floor explains."""
        self.set_floor(u)
        return float(np.sum(self.floor * (z_l.sum(axis=0) + z_h.sum(axis=0))))

    def set_floor(self, u: FloatArray) -> None:
        """Set the rounding level ``floor[c]`` of each channel's slacks (the centring keeps slacks above it).

        ``floor[c]`` is ``_FLOOR_FACTOR`` times the spacing of the doubles at the
        limit (a recomputed slack ``lim - y`` is exact only to that) plus how far
        rounding ``u + alpha du`` to doubles (one spacing of ``max |u|`` per
        sample, random signs) moves the channel's running sums over the horizon:
        ``dt sqrt(N)`` for ``theta`` and ``v``, ``dt^2 N^1.5 / sqrt(3)`` for ``d``.
        Below it a slack and its step are rounding noise, and the multiplier
        step ``-(r_c + z ds) / s`` with it.
        """
        n, dt = u.shape[0], self.dt
        ulp_u = np.spacing(np.max(np.abs(u), axis=0, initial=1.0))
        gain = (1.0, 1.0, dt * math.sqrt(n), dt * math.sqrt(n), dt * dt * n**1.5 / math.sqrt(3.0))
        for col, q in enumerate(self.chan):
            level = float(np.spacing(self.lim[col])) + gain[q] * float(ulp_u[0 if q in (0, 2) else 1])
            self.floor[col] = _FLOOR_FACTOR * level

    def snap_inputs(self, u: FloatArray) -> None:
        """Clip the limited inputs of ``u`` in place to the largest doubles strictly inside their limits.

        A step that lands within rounding of an input limit (predicted slack
        below the spacing of the doubles there) would otherwise leave a slack
        of exactly 0; the clip moves ``u`` by at most one spacing.
        """
        for col, q in enumerate(self.chan):
            if q < 2:
                inner = float(np.nextafter(self.lim[col], 0.0))
                np.clip(u[:, q], -inner, inner, out=u[:, q])

    def barrier_weights(
        self, u: FloatArray, z_l: FloatArray, z_h: FloatArray, two_r: FloatArray, segment: int | None
    ) -> Weights:
        """``weights(k0, k1)`` of the Newton matrix: ``2R + Sigma`` on the inputs, ``Sigma`` on the states.

        Computed per segment from the iterate (no per-sample array is kept):
        the platform states at each segment start are stored instead.
        """
        n = u.shape[0]
        step = n if segment is None else min(segment, n)
        kin = np.empty((-(-n // step), 6))
        kern.kinematics_at(u, self.dt, step, kin)
        n_states = self.n_states

        def weights(k0: int, k1: int) -> tuple[FloatArray, FloatArray]:
            d_in = np.empty((k1 - k0, 2))
            d_in[:] = two_r
            w_state = np.zeros((k1 - k0, n_states))
            args = (self.lim, self.chan, self.first, self.state_col, k0, kin[k0 // step])
            kern.sigma(u, self.dt, z_l, z_h, *args, d_in, w_state)
            return d_in, w_state

        return weights

    def sweep(
        self, mode: int, du: FloatArray, dua: FloatArray | None, smu: float, alpha: float, *state: Any
    ) -> Any:
        """Run :func:`.fftcg_kernels.sweep` (``dua``: the predictor's step, for the corrector)."""
        corr = dua is not None
        other = dua if dua is not None else du
        u, z_l, z_h, work = state
        args = (u, z_l, z_h, self.lim, self.floor, self.dt, self.chan, self.first, work)
        return kern.sweep(mode, du, other, corr, smu, alpha, *args)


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
    lims = _Limits(op)
    nc = len(lims.chan)
    A, B, C, D = op.state_space
    model = augmented_model(A, B, C, D, dt, lims.kinematic)
    w_out = 2.0 * np.asarray(op.Q, dtype=float)
    two_r = 2.0 * np.asarray(op.R, dtype=float)
    c = op.c.reshape(n, 2)
    tol_dual = settings.eps * max(1.0, float(np.max(np.abs(c))))

    # Strictly feasible start: u = 0, slacks = limits, z = 1 / limit.
    u = np.zeros((n, 2))
    z_l = np.empty((n, nc))
    for col in range(nc):
        z_l[:, col] = 1.0 / lims.lim[col]
        z_l[: lims.first[col], col] = 0.0
    z_h = z_l.copy()
    setup_time = time.perf_counter() - t_start

    history: list[dict[str, float]] = []
    cg_counts: list[int] = []
    status, message = "max_iter", ""
    iteration = 0
    dual_res = compl = math.inf
    progress = _Progress()
    rounded = False  # the last step was cut because rounding left a slack <= 0
    t_solve = time.perf_counter()
    for iteration in range(1, settings.max_iter + 1):
        # Residuals: g = H u + c, r_d = g + C'(z_h - z_l); complementarity s'z.
        g = np.asarray(op.H.matvec(u.reshape(-1))).reshape(n, 2)
        g += c
        cost = 0.5 * float(np.vdot(u, g + c)) + op.constant
        r_d = g.copy()
        kern.adjoint_add(z_h, z_l, True, dt, lims.chan, lims.first, r_d)
        dual_res = float(np.max(np.abs(r_d)))
        del r_d
        compl, s_min = kern.merit(u, dt, z_l, z_h, lims.lim, lims.chan, lims.first)
        history.append(
            {
                "iteration": iteration,
                "dual_residual": dual_res,
                "complementarity": compl,
                "cost": cost,
                "min_slack": s_min,
            }
        )
        if not (math.isfinite(dual_res) and math.isfinite(compl) and s_min > 0):
            status, message = "error", f"iterate {iteration} is not strictly feasible or not finite"
            break
        rel_dual, rel_compl = dual_res / tol_dual, compl / settings.eps
        # At the rounding floor (s'z within eps of sum z floor, or a step was cut because
        # recomputed slacks came out <= 0) the complementarity is judged relative to the cost,
        # as the dual residual is to ||c||.
        floor_ok = rel_dual <= 1.0 and compl <= settings.eps * max(1.0, abs(cost))
        at_floor = rounded or compl <= settings.eps + lims.floor_gap(u, z_l, z_h)
        if max(rel_dual, rel_compl) <= 1.0 or (floor_ok and at_floor):
            status = "optimal"
            if rel_compl > 1.0:
                message = _FLOOR.format(compl, compl / max(1.0, abs(cost)))
            break
        if progress.stalled(iteration, rel_dual, rel_compl):
            status = "optimal" if floor_ok else "inaccurate"
            message = (
                _FLOOR.format(compl, compl / max(1.0, abs(cost)))
                if floor_ok
                else (f"no progress in {_STALL} iterations (dual residual {dual_res:.3g}, s'z {compl:.3g})")
            )
            break
        if time.perf_counter() - t_start > settings.time_limit_s:
            status = "time_limit"
            break
        try:
            alpha, rounded = _step(
                op, lims, settings, model, (w_out, two_r), cg_counts, g, compl, (u, z_l, z_h)
            )
        except _Breakdown as exc:
            status = "optimal" if floor_ok else "inaccurate"
            message = f"iteration {iteration}: {exc}; the last iterate is returned"
            if floor_ok:
                message += "; " + _FLOOR.format(compl, compl / max(1.0, abs(cost)))
            break
        history[-1]["alpha"] = alpha
        del g
    solve_time = time.perf_counter() - t_solve

    z_std, z_box = _multipliers(lims, z_l, z_h, n)
    return FFTCGResult(
        x=u.reshape(-1),
        status=status,
        iterations=iteration - 1,  # Newton steps taken to reach the returned iterate
        cg_iterations=cg_counts,
        dual_residual=dual_res,
        complementarity=compl,
        z=z_std,
        message=message,
        z_box=z_box,
        setup_time_s=setup_time,
        solve_time_s=solve_time,
        history=history,
    )


class _Breakdown(ArithmeticError):
    """A Newton step that cannot be taken (non-finite numbers, a slack lost to rounding)."""


class _Progress:
    """The stall rule: progress is a 10 % fall of either scaled measure (above 1) since the last progress.

    The dual residual and the complementarity are judged apart: early on the
    complementarity often grows while the dual residual falls by decades (a
    start far from the central path), and one merit ``max(...)`` then reads
    as a stall although the method is converging.
    """

    def __init__(self) -> None:
        self.ref = (math.inf, math.inf)
        self.iteration = 0

    def stalled(self, iteration: int, rel_dual: float, rel_compl: float) -> bool:
        """Record the scaled measures of ``iteration``; ``True`` once ``_STALL`` passed without progress."""
        now = (max(rel_dual, 1.0), max(rel_compl, 1.0))
        if any(x < _PROGRESS * ref and ref > 1.0 for x, ref in zip(now, self.ref, strict=True)):
            self.ref, self.iteration = now, iteration
        return iteration - self.iteration >= _STALL


def _step(
    op: Any,
    lims: _Limits,
    settings: FFTCGSettings,
    model: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    weights: tuple[FloatArray, FloatArray],
    cg_counts: list[int],
    g: FloatArray,
    compl: float,
    iterate: tuple[FloatArray, FloatArray, FloatArray],
) -> tuple[float, bool]:
    """One Mehrotra predictor-corrector step, applied to ``iterate`` in place.

    Returns the step length and whether it had to be cut because rounding
    left a recomputed slack at or below 0.

    ``g`` holds ``H u + c`` and is overwritten. Raises :class:`_Breakdown`
    (the iterate untouched) when a direction is not finite or the step would
    leave a slack at or below the rounding of its limit.
    """
    u, z_l, z_h = iterate
    n, dt, nc = op.n_samples, op.dt, len(lims.chan)
    w_out, two_r = weights
    mu = compl / max(lims.n_rows, 1)
    lims.set_floor(u)
    try:
        # Newton matrix S = H + C' Sigma C, factorised exactly by the Riccati recursion; the
        # predictor's right-hand side -(H u + c) rides along with the factor pass.
        np.negative(g, out=g)
        factor = RiccatiFactor.from_weights(
            model,
            w_out,
            n,
            lims.n_states,
            lims.barrier_weights(u, z_l, z_h, two_r, settings.segment),
            segment=settings.segment,
            rhs=g,
        )
        state = (u, z_l, z_h, np.empty((1, nc)))  # MODE_RHS alone writes into the last one
        extra = (op, lims, settings, cg_counts, (u, z_l, z_h))

        # Predictor (affine) direction: S du = -(H u + c).
        du_aff = _newton(factor, g, *extra, x=factor.first_solution())
        _finite(du_aff, "predictor")
        a_p, a_d = lims.sweep(kern.MODE_MAX_STEP, du_aff, None, 0.0, 0.0, *state)
        mu_aff, _ = lims.sweep(kern.MODE_MU, du_aff, None, 0.0, min(1.0, a_p, a_d), *state)
        smu = (mu_aff / max(lims.n_rows, 1) / mu) ** 3 * mu if mu > 0 else 0.0

        # Corrector: rhs = -(H u + c) + C'[(ds_h dz_h - sigma mu)/s_h - (ds_l dz_l - sigma mu)/s_l].
        work = np.empty_like(z_l)
        lims.sweep(kern.MODE_RHS, du_aff, None, smu, 0.0, u, z_l, z_h, work)
        kern.adjoint_add(work, work, False, dt, lims.chan, lims.first, g)
        del work
        du = _newton(factor, g, *extra)
        _finite(du, "corrector")
        del factor
        a_p, a_d = lims.sweep(kern.MODE_MAX_STEP, du, du_aff, smu, 0.0, *state)
    except (ZeroDivisionError, FloatingPointError, OverflowError) as exc:
        raise _Breakdown(f"Newton step failed ({type(exc).__name__}: {exc})") from None
    alpha = min(1.0, settings.step_fraction * min(a_p, a_d))
    if not (math.isfinite(alpha) and alpha > 0):
        raise _Breakdown(f"no step possible (primal {a_p:.3g}, dual {a_d:.3g})")
    # The step to the boundary is computed from C du; the new slacks are recomputed from the
    # rounded u + alpha du, whose rounding the double integrator of d amplifies (about
    # dt^2 N^1.5 ulp(u), 1e-13 m at N = 1e5). Near the end a slack of that size would come out
    # zero or negative: shorten the step until every recomputed slack is positive.
    trial = np.empty_like(u)
    rounded = False
    for _ in range(_BACKTRACK):
        np.multiply(du, alpha, out=trial)
        trial += u
        lims.snap_inputs(trial)
        _, s_min = kern.merit(trial, dt, z_l, z_h, lims.lim, lims.chan, lims.first)
        if s_min > 0:
            break
        alpha *= 0.5
        rounded = True
    else:
        raise _Breakdown(f"a slack is lost to rounding at every step length down to {alpha:.3g}")
    lims.sweep(kern.MODE_UPDATE, du, du_aff, smu, alpha, *state)
    u[:] = trial
    return alpha, rounded


def _finite(x: FloatArray, what: str) -> None:
    if not np.isfinite(x).all():
        raise _Breakdown(f"the {what} direction is not finite")


def _newton(
    factor: RiccatiFactor,
    rhs: FloatArray,
    op: Any,
    lims: _Limits,
    settings: FFTCGSettings,
    cg_counts: list[int],
    iterate: tuple[FloatArray, FloatArray, FloatArray],
    x: FloatArray | None = None,
) -> FloatArray:
    """``S^{-1} rhs`` by the Riccati solve (or ``x``, already solved), refined by PCG if asked."""
    if x is None:
        x = factor.solve(rhs)
    if settings.cg_max_iter == 0:
        cg_counts.append(0)
        return x
    n, dt = op.n_samples, op.dt
    u, z_l, z_h = iterate
    y = np.empty_like(z_l)
    kern.limited(u, dt, lims.chan, y)
    sig = z_l / (y + lims.lim) + z_h / (lims.lim - y)
    for col, first in enumerate(lims.first):
        sig[:first, col] = 0.0
    cx = y  # reused as the work array of the products

    def S(v: FloatArray) -> FloatArray:
        out = np.asarray(op.H.matvec(v)).reshape(n, 2).copy()
        kern.limited(v.reshape(n, 2), dt, lims.chan, cx)
        cx[:] *= sig
        kern.adjoint_add(cx, cx, False, dt, lims.chan, lims.first, out)
        return out.reshape(-1)

    def precondition(r: FloatArray) -> FloatArray:
        return factor.solve(r.reshape(n, 2)).reshape(-1)

    count = [0]

    def callback(_: Any) -> None:
        count[0] += 1

    size = 2 * n
    S_op = LinearOperator((size, size), matvec=S, dtype=np.float64)
    P_op = LinearOperator((size, size), matvec=precondition, dtype=np.float64)
    refined, _info = cg(
        S_op,
        rhs.reshape(-1),
        x0=x.reshape(-1),
        rtol=settings.cg_rtol,
        maxiter=settings.cg_max_iter,
        M=P_op,
        callback=callback,
    )
    cg_counts.append(count[0])
    return np.asarray(refined).reshape(n, 2)


def _multipliers(lims: _Limits, z_l: FloatArray, z_h: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """Map the multipliers onto the operator form's standard view (``G = F[4n:]``, box).

    ``z`` is filled in place, block by block: ``[M hi (n, 2); M lo (n, 2); L hi; L lo]``.
    """
    z = np.zeros(6 * n)
    z_box = np.zeros((n, 2))
    m_hi = z[: 2 * n].reshape(n, 2)
    m_lo = z[2 * n : 4 * n].reshape(n, 2)
    for col, q in enumerate(lims.chan):
        if q < 2:
            np.subtract(z_h[:, col], z_l[:, col], out=z_box[:, q])
        elif q < 4:
            m_hi[:, q - 2] = z_h[:, col]
            m_lo[:, q - 2] = z_l[:, col]
        else:
            z[4 * n : 5 * n] = z_h[:, col]
            z[5 * n :] = z_l[:, col]
    return z, z_box.reshape(-1)
