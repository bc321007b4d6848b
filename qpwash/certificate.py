r"""One yardstick for every run: the optimality certificate in the physical variables.

Whatever form a backend solved (condensed, lifted, operator), its answer is
judged in the same variables: the simulator input ``u`` (N+1, 2) and the
physical limit rows, which are the same rows in every form,

.. math::
    -\ell_i \le y_{k,i}(u) \le \ell_i, \qquad
    y_k = (\dot\theta_k, a_{x,k}, \theta_k, v_k, d_k),

with ``theta, v, d`` the platform states (exact ZOH kinematics from rest).
A backend's multipliers are mapped onto these rows by its form
(``form.limit_multipliers``) as one signed multiplier ``lambda_{k,i}`` per row
(positive where the upper limit is active, negative at the lower one; the
lifted form's equality multipliers are eliminated, they do not appear), and
rows whose limit is infinite are ignored, multiplier and all, as qpsolvers
ignores infinite bounds. Then, with ``J`` the cost of the problem:

* **primal**: the largest excess of a limit, relative to the limit
  (``excess_rel``, from :func:`qpwash.trajectory.evaluate`'s kinematics);
* **dual**: the stationarity residual ``r = grad J(u) + C^T lambda``, with
  ``grad J`` evaluated accurately by the state-space recursion and its
  adjoint with compensated (Neumaier) sums, not by FFT or dense products,
  and ``C^T lambda`` by compensated reversed running sums. ``stationarity``
  is ``||r||_inf``; ``stationarity_rel`` divides it by the size of its terms,
  ``max(1, ||2 K^T Q K u||, ||2 K^T Q K u_a||, ||2 R u||, ||C^T lambda||)``
  (infinity norms);
* **gap**: the complementarity ``sum_i |lambda_i| ell_i - lambda_i y_i``
  (``>= 0`` for a feasible ``u``) and the duality gap
  ``|complementarity + r^T u|`` (qpsolvers' formula written in these
  variables), ``gap_rel = gap / max(1, |J|)``;
* **certified lower bound** on the optimum ``J*``, valid for any ``u`` and any
  ``lambda`` (weak duality with the residual accounted for):

  .. math::
      J^* \ge J(u) - \text{complementarity} - \sum_j \delta_j, \qquad
      \delta_j = \min\Big(\frac{r_j^2}{4 R_j},\; |r_j| u_{\max,j} + r_j u_j\Big),

  the first term from the strong convexity ``H >= 2 R`` (when ``R_j > 0``),
  the second from the input box (when the input limit is finite); a
  coordinate with neither gives no bound (``-inf``) unless ``r_j = 0``.

A receding-horizon window (:meth:`qpwash.problem.WashoutProblem.window`)
starts from a vestibular error state and a platform state, which enter ``J``
and the limited quantities; its terminal condition adds one more sample of
rows, the platform state after the last input: ``theta`` and ``d`` inside
their limits and ``v`` equal to 0 (an equality row: its multiplier is free,
its complementarity is ``-lambda (y - 0)``). Complementarity in general is
``sum lambda^+ (hi - y) + lambda^- (y - lo)``.

A run **passes** a profile with tolerance ``eps`` when ``excess_rel`` and
``stationarity_rel`` are at most ``eps`` and so is one of the two gaps,
``gap_rel`` or ``bound_gap_rel`` (:attr:`Certificate.gap_measure`). A run without
multipliers can only be judged on its excess and on its cost against the
best certified lower bound of its instance (done by the results table).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .problem import WashoutProblem
from .simulator import platform_states

__all__ = [
    "Certificate",
    "certificate_terms",
    "certify",
    "combine",
    "cost_and_gradient",
    "limit_adjoint",
    "limit_bounds",
    "limit_quantities",
    "warmup",
]

FloatArray = NDArray[np.float64]

_MEASURES = (
    ("excess_rel", "largest relative limit excess"),
    ("stationarity_rel", "relative dual residual"),
    ("gap_measure", "relative duality gap"),
)


@dataclass(frozen=True)
class Certificate:
    """The yardstick's figures for one answer ``(u, lambda)``; see the module docstring.

    Attributes
    ----------
    cost
        ``J(u)`` by the compensated state-space recursion.
    excess_rel
        Largest limit excess relative to its limit (>= 0).
    has_multipliers
        Whether the run gave multipliers (else the dual figures are ``inf``
        and ``lower_bound`` is ``-inf``).
    stationarity, stationarity_rel
        ``||grad J(u) + C^T lambda||_inf``, absolute and over the size of its terms.
    complementarity
        ``sum |lambda| ell - lambda y`` over the finite limit rows.
    gap, gap_rel
        ``|complementarity + r^T u|``, absolute and over ``max(1, |J|)``.
    lower_bound
        Certified lower bound on the optimal cost.
    bound_gap_rel
        ``(J - lower_bound) / max(1, |J|)``: an upper bound on the relative
        suboptimality of ``u`` when ``u`` is feasible.
    """

    cost: float
    excess_rel: float
    has_multipliers: bool
    stationarity: float = math.inf
    stationarity_rel: float = math.inf
    complementarity: float = math.inf
    gap: float = math.inf
    gap_rel: float = math.inf
    lower_bound: float = -math.inf
    bound_gap_rel: float = math.inf

    @property
    def gap_measure(self) -> float:
        """The gap the verdict uses: the smaller of ``gap_rel`` and ``bound_gap_rel``.

        Either one small proves the answer close to optimal (with a small dual
        residual): ``gap_rel`` is qpsolvers' duality gap, which is loose when
        ``u`` is large (``r^T u``: rides with no limits), ``bound_gap_rel`` the
        certified one, which is loose when a small residual is spread over
        many samples with a small ``R``.
        """
        return min(self.gap_rel, self.bound_gap_rel)

    def failures(self, eps: float) -> list[str]:
        """The measures above ``eps``, in words with the numbers (``[]`` if it passes)."""
        out = []
        for name, label in _MEASURES:
            value = getattr(self, name)
            if not value <= eps:
                if math.isinf(value) and not self.has_multipliers and name != "excess_rel":
                    out.append(f"{label} not defined (no multipliers)")
                elif name == "gap_measure":
                    gaps = f"{self.gap_rel:.2g} and certified bound gap {self.bound_gap_rel:.2g}"
                    out.append(f"{label} {gaps} > {eps:g}")
                else:
                    out.append(f"{label} {value:.2g} > {eps:g}")
        return out

    def passes(self, eps: float) -> bool:
        """Whether excess, relative dual residual and relative gap are all at most ``eps``."""
        return not self.failures(eps)

    def as_dict(self) -> dict[str, Any]:
        """The figures as a plain dictionary (field names as keys)."""
        return asdict(self)


# ---------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _two_sum(s, c, x):  # pragma: no cover - compiled
    """Neumaier's step: ``s + x`` with the rounding error accumulated in ``c``."""
    t = s + x
    if abs(s) >= abs(x):
        c += (s - t) + x
    else:
        c += (x - t) + s
    return t, c


@njit(cache=True)
def _forward(A, B, C, D, w, x0, e):  # pragma: no cover - compiled
    """``e_k = C x_k + D w_k``, ``x_{k+1} = A x_k + B w_k`` from ``x_0 = x0``, state in double-double."""
    n, m = w.shape
    nx = A.shape[0]
    p = C.shape[0]
    hi = x0.copy()
    lo = np.zeros(nx)
    new_hi = np.empty(nx)
    new_lo = np.empty(nx)
    for k in range(n):
        for i in range(p):
            s = 0.0
            c = 0.0
            for j in range(nx):
                if C[i, j] != 0.0:
                    s, c = _two_sum(s, c, C[i, j] * hi[j])
                    c += C[i, j] * lo[j]
            for j in range(m):
                if D[i, j] != 0.0:
                    s, c = _two_sum(s, c, D[i, j] * w[k, j])
            e[k, i] = s + c
        for i in range(nx):
            s = 0.0
            c = 0.0
            for j in range(nx):
                if A[i, j] != 0.0:
                    s, c = _two_sum(s, c, A[i, j] * hi[j])
                    c += A[i, j] * lo[j]
            for j in range(m):
                if B[i, j] != 0.0:
                    s, c = _two_sum(s, c, B[i, j] * w[k, j])
            t = s + c
            new_hi[i] = t
            new_lo[i] = c - (t - s)
        hi[:] = new_hi
        lo[:] = new_lo


@njit(cache=True)
def _adjoint(A, B, C, D, q2, e, g):  # pragma: no cover - compiled
    """``g_k = D^T q2 e_k + B^T mu_{k+1}``, ``mu_k = C^T q2 e_k + A^T mu_{k+1}``, ``mu_n = 0``."""
    n, m = g.shape
    nx = A.shape[0]
    p = C.shape[0]
    hi = np.zeros(nx)
    lo = np.zeros(nx)
    new_hi = np.empty(nx)
    new_lo = np.empty(nx)
    qe = np.empty(p)
    for k in range(n - 1, -1, -1):
        for i in range(p):
            qe[i] = q2[i] * e[k, i]
        for j in range(m):
            s = 0.0
            c = 0.0
            for i in range(p):
                if D[i, j] != 0.0:
                    s, c = _two_sum(s, c, D[i, j] * qe[i])
            for i in range(nx):
                if B[i, j] != 0.0:
                    s, c = _two_sum(s, c, B[i, j] * hi[i])
                    c += B[i, j] * lo[i]
            g[k, j] = s + c
        for j in range(nx):
            s = 0.0
            c = 0.0
            for i in range(p):
                if C[i, j] != 0.0:
                    s, c = _two_sum(s, c, C[i, j] * qe[i])
            for i in range(nx):
                if A[i, j] != 0.0:
                    s, c = _two_sum(s, c, A[i, j] * hi[i])
                    c += A[i, j] * lo[i]
            t = s + c
            new_hi[j] = t
            new_lo[j] = c - (t - s)
        hi[:] = new_hi
        lo[:] = new_lo


@njit(cache=True)
def _weighted_sum(e, q):  # pragma: no cover - compiled
    """``sum_k sum_i q_i e_{k,i}^2``, compensated."""
    s = 0.0
    c = 0.0
    for k in range(e.shape[0]):
        for i in range(e.shape[1]):
            s, c = _two_sum(s, c, q[i] * e[k, i] * e[k, i])
    return s + c


@njit(cache=True)
def _limit_adjoint(lam, dt, out):  # pragma: no cover - compiled
    """``out = C^T lam`` for the rows (theta_dot, a_x, theta, v, d), compensated running sums."""
    n = lam.shape[0]
    h = 0.5 * dt * dt
    st = ct = sv = cv = sw = cw = 0.0
    for j in range(n - 1, -1, -1):
        w = sw + cw
        out[j, 0] = lam[j, 0] + dt * (st + ct)
        out[j, 1] = lam[j, 1] + dt * (sv + cv) + h * w
        st, ct = _two_sum(st, ct, lam[j, 2])
        sv, cv = _two_sum(sv, cv, lam[j, 3] + dt * w)
        sw, cw = _two_sum(sw, cw, lam[j, 4])


@njit(cache=True)
def _complementarity(lam, y, lo, hi):  # pragma: no cover - compiled
    """``sum lam^+ (hi - y) + lam^- (y - lo)`` (multipliers of infinite bounds are 0), compensated."""
    s = 0.0
    c = 0.0
    for k in range(lam.shape[0]):
        for i in range(lam.shape[1]):
            x = lam[k, i]
            if x > 0.0:
                s, c = _two_sum(s, c, x * hi[k, i])
                s, c = _two_sum(s, c, -x * y[k, i])
            elif x < 0.0:
                s, c = _two_sum(s, c, -x * y[k, i])
                s, c = _two_sum(s, c, x * lo[k, i])
    return s + c


@njit(cache=True)
def _scan(u, lam, use_lam, dt, p0, lim, terminal):  # pragma: no cover - compiled
    """One pass over the limit rows from ``u`` alone: ``(largest relative excess, complementarity)``.

    The platform states are running compensated sums from ``p0`` (no array of
    limited quantities is formed), with no product inside them: ``theta / dt``,
    ``v / dt`` and ``d / dt^2`` are sums of the inputs (``D += V + a / 2``), so
    each is exact up to its compensation's rounding and a slack is known to the
    spacing at its bound at any ``N``, as the in-house solver's rows
    (:mod:`qpwash.solvers.ipm.gen_rows`; a product ``dt a`` in a sum rounds at
    every sample, and ``d`` integrates that twice: ``eps dt^2 N^1.5 |a|``).
    Rows of an infinite limit are skipped, their multipliers with them. The
    terminal row (after the last input, when ``terminal``) bounds ``theta``
    and ``d`` by their limits and ``v`` to 0.
    """
    n = u.shape[0]
    dt2 = dt * dt
    th, v, d = p0[0] / dt, p0[1] / dt, p0[2] / dt2
    cth = cv = cd = 0.0
    worst = 0.0
    s = 0.0
    c = 0.0
    y = np.empty(5)
    for k in range(n + (1 if terminal else 0)):
        last = k == n
        a0 = 0.0 if last else u[k, 0]
        a1 = 0.0 if last else u[k, 1]
        y[0] = a0
        y[1] = a1
        y[2] = dt * (th + cth)
        y[3] = dt * (v + cv)
        y[4] = dt2 * (d + cd)
        for i in range(5):
            if last and i < 2:
                continue
            equality = last and i == 3
            lo = 0.0 if equality else -lim[i]
            hi = 0.0 if equality else lim[i]
            if not np.isfinite(lim[i]) and not equality:
                continue
            unit = lim[i] if np.isfinite(lim[i]) else 1.0
            over = max(y[i] - hi, lo - y[i], 0.0) / unit
            worst = max(worst, over)
            if use_lam:
                x = lam[k, i]
                if x > 0.0:
                    s, c = _two_sum(s, c, x * (hi - y[i]))
                elif x < 0.0:
                    s, c = _two_sum(s, c, -x * (y[i] - lo))
        if not last:
            d, cd = _two_sum(d, cd, v)
            cd += cv
            d, cd = _two_sum(d, cd, 0.5 * a1)
            th, cth = _two_sum(th, cth, a0)
            v, cv = _two_sum(v, cv, a1)
    return worst, s + c


# ---------------------------------------------------------------- public
def cost_and_gradient(
    problem: WashoutProblem, u: FloatArray, x0: FloatArray | None = None
) -> tuple[float, FloatArray, float, float]:
    """``J(u)`` and ``grad J(u)`` by the compensated state-space recursion and its adjoint.

    Returns
    -------
    cost, grad, sensation_term, ride_term
        ``J``, its gradient (N+1, 2), and the infinity norms of the parts of
        the gradient ``2 K^T Q K u`` and ``2 K^T Q K u_a`` (the larger of it
        and the free response's term ``2 K^T Q f`` for a window that starts
        from a vestibular state): the scale of the dual residual.
    """
    m = problem.model
    A, B, C, D = (np.ascontiguousarray(x, dtype=float) for x in (m.A, m.B, m.C, m.D))
    u = np.ascontiguousarray(u, dtype=float)
    if x0 is None:
        x0 = problem.x0
    x0 = np.zeros(A.shape[0]) if x0 is None else np.ascontiguousarray(x0, dtype=float)
    q2 = 2.0 * np.asarray(problem.Q, dtype=float)
    e = np.empty((u.shape[0], C.shape[0]))
    grad = np.empty_like(u)
    norms = []
    starts = [(u, np.zeros_like(x0)), (np.ascontiguousarray(problem.u_a), np.zeros_like(x0))]
    if np.any(x0):  # a window's free response is a term of the gradient too
        starts.append((np.zeros_like(u), x0))
    for w, start in starts:
        _forward(A, B, C, D, w, start, e)
        _adjoint(A, B, C, D, q2, e, grad)
        norms.append(float(np.max(np.abs(grad), initial=0.0)))
    norms[1] = max(norms[1:])
    _forward(A, B, C, D, u - problem.u_a, x0, e)
    cost = _weighted_sum(e, np.asarray(problem.Q, dtype=float)) + _weighted_sum(u, np.asarray(problem.R))
    _adjoint(A, B, C, D, q2, e, grad)
    grad += 2.0 * np.asarray(problem.R) * u
    return float(cost), grad, norms[0], norms[1]


def limit_quantities(problem: WashoutProblem, u: FloatArray) -> FloatArray:
    """The limited quantities ``y`` in :data:`~qpwash.simulator.LIMIT_NAMES` order.

    Shape (N+1, 5); with a terminal condition one more row, the platform state
    after the last input (its input columns 0). The platform starts at ``p0``.
    """
    u = np.asarray(u, dtype=float)
    rows = problem.n + int(problem.terminal)
    padded = np.zeros((rows, 2))
    padded[: problem.n] = u
    theta, v, d = platform_states(padded, problem.dt)
    y = np.column_stack([padded[:, 0], padded[:, 1], theta, v, d])
    if problem.p0 is not None:
        y[:, 2:] += problem.platform_offsets()[:rows]
    return y


def limit_bounds(problem: WashoutProblem) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds of the rows of :func:`limit_quantities` (``+-inf``: no row)."""
    lim = problem.limit_vector()
    rows = problem.n + int(problem.terminal)
    hi = np.tile(lim, (rows, 1))
    if problem.terminal:
        hi[-1, :2] = np.inf  # no input after the last one
        hi[-1, 3] = 0.0  # v = 0: an equality
    lo = -hi
    if problem.terminal:
        lo[-1, 3] = 0.0
    return lo, hi


def limit_adjoint(problem: WashoutProblem, lam: FloatArray) -> FloatArray:
    """``C^T lambda`` (N+1, 2) for multipliers on the limit rows (one more row with a terminal condition)."""
    out = np.empty((lam.shape[0], 2))
    _limit_adjoint(np.ascontiguousarray(lam, dtype=float), float(problem.dt), out)
    return out[: problem.n]


@dataclass(frozen=True)
class _Terms:
    """The raw sums of one certificate; those of independent problems add (:func:`combine`)."""

    cost: float
    excess_rel: float
    has_multipliers: bool
    finite: bool = False
    stationarity: float = math.inf
    scale: float = 1.0
    complementarity: float = math.inf
    r_dot_u: float = math.inf
    slack: float = math.inf

    def certificate(self) -> Certificate:
        if not (self.has_multipliers and self.finite):
            return Certificate(
                cost=self.cost, excess_rel=self.excess_rel, has_multipliers=self.has_multipliers
            )
        gap = abs(self.complementarity + self.r_dot_u)
        lower = self.cost - self.complementarity - self.slack
        denominator = max(1.0, abs(self.cost))
        return Certificate(
            cost=self.cost,
            excess_rel=self.excess_rel,
            has_multipliers=True,
            stationarity=self.stationarity,
            stationarity_rel=float(self.stationarity / self.scale),
            complementarity=self.complementarity,
            gap=gap,
            gap_rel=gap / denominator,
            lower_bound=lower,
            bound_gap_rel=(self.cost - lower) / denominator,
        )


def certify(
    problem: WashoutProblem,
    u: FloatArray,
    lam: FloatArray | None,
    *,
    excess_rel: float | None = None,
) -> Certificate:
    """Judge the answer ``(u, lambda)`` by the yardstick of the module docstring.

    Parameters
    ----------
    problem
        The washout problem.
    u
        Simulator input (N+1, 2).
    lam
        Signed multipliers (N+1, 5) on the limit rows, or ``None``.
    excess_rel
        The largest relative limit excess if already known (from the judged
        trajectory); computed here otherwise.
    """
    return certificate_terms(problem, u, lam, excess_rel=excess_rel).certificate()


def combine(parts: list[_Terms]) -> Certificate:
    """One certificate of a sum of independent problems (the pairs of a six-DOF problem).

    The costs, complementarities, ``r^T u`` and the lower bounds' residual
    shares add; the excess and the dual residual are the largest, the latter
    over the largest size of its terms: exactly the certificate of the whole
    problem, whose variables and rows are the union of the parts'.
    """
    if not parts:
        raise ValueError("combine needs at least one part")
    has = all(p.has_multipliers for p in parts)
    finite = all(p.finite for p in parts)
    return _Terms(
        cost=sum(p.cost for p in parts),
        excess_rel=max(p.excess_rel for p in parts),
        has_multipliers=has,
        finite=finite,
        stationarity=max(p.stationarity for p in parts),
        scale=max(p.scale for p in parts),
        complementarity=sum(p.complementarity for p in parts),
        r_dot_u=sum(p.r_dot_u for p in parts),
        slack=sum(p.slack for p in parts),
    ).certificate()


def certificate_terms(
    problem: WashoutProblem,
    u: FloatArray,
    lam: FloatArray | None,
    *,
    excess_rel: float | None = None,
    extra_adjoint: FloatArray | None = None,
) -> _Terms:
    """The raw terms of :func:`certify` (for :func:`combine`).

    ``extra_adjoint`` (N+1, 5), if given, is added to ``lambda`` in the
    stationarity residual only: the multipliers of rows that are not this
    problem's own limit rows (coupling rows of a six-DOF workspace, whose
    complementarity the caller accounts for) mapped onto the same quantities.
    """
    u = np.ascontiguousarray(u, dtype=float)
    if u.shape != problem.u_a.shape:
        raise ValueError(f"u must have shape {problem.u_a.shape}, got {u.shape}")
    lim = problem.limit_vector()
    rows = (problem.n + int(problem.terminal), len(lim))
    has = lam is not None
    lam_arr = np.ascontiguousarray(lam, dtype=float) if has else np.zeros((1, len(lim)))
    if has and lam_arr.shape != rows:
        raise ValueError(f"multipliers must have shape {rows}, got {lam_arr.shape}")
    finite_lam = has and bool(np.all(np.isfinite(lam_arr)))
    args = (float(problem.dt), np.ascontiguousarray(problem.start), lim, bool(problem.terminal))
    worst, compl = _scan(u, lam_arr, finite_lam, *args)
    if excess_rel is None:
        excess_rel = float(worst)
    cost, grad, t_sens, t_ride = cost_and_gradient(problem, u)
    if not has or not finite_lam:
        return _Terms(cost=cost, excess_rel=excess_rel, has_multipliers=has)
    if not np.all(np.isfinite(lim)):  # infinite limits are ignored, as qpsolvers does
        lam_arr = lam_arr.copy()
        lam_arr[:, ~np.isfinite(lim)] = 0.0
        if problem.terminal:
            lam_arr[-1, 3] = np.asarray(lam, dtype=float)[-1, 3]  # v = 0 after the window: an equality
    if extra_adjoint is not None:
        lam_arr = lam_arr + np.asarray(extra_adjoint, dtype=float)
    ct_lam = limit_adjoint(problem, lam_arr)
    del lam_arr
    R = np.asarray(problem.R, dtype=float)
    scale = max(
        1.0,
        t_sens,
        t_ride,
        float(np.max(np.abs(2.0 * R * u), initial=0.0)),
        float(np.max(np.abs(ct_lam), initial=0.0)),
    )
    r = grad
    r += ct_lam
    del ct_lam
    return _Terms(
        cost=cost,
        excess_rel=excess_rel,
        has_multipliers=True,
        finite=True,
        stationarity=float(np.max(np.abs(r), initial=0.0)),
        scale=scale,
        complementarity=float(compl),
        r_dot_u=float(np.sum(r * u)),
        slack=_residual_slack(r, u, R, lim[:2]),
    )


def _residual_slack(r: FloatArray, u: FloatArray, R: FloatArray, u_max: FloatArray) -> float:
    """``sum_j delta_j`` of the lower bound (module docstring); ``inf`` where no bound applies."""
    total = 0.0
    for j in range(r.shape[1]):
        rj, uj = r[:, j], u[:, j]
        candidates = []
        if R[j] > 0:
            candidates.append(rj * rj / (4.0 * R[j]))
        if math.isfinite(u_max[j]):
            candidates.append(np.abs(rj) * u_max[j] + rj * uj)
        if not candidates:
            if np.any(rj != 0):
                return math.inf
            continue
        total += float(np.sum(np.minimum.reduce(candidates)))
    return total


def warmup() -> None:
    """Load the compiled kernels (numba cache, or compile them) with certificates of 4-sample problems.

    Benchmark children call it before they take their memory baseline and
    start the clock, so that no run pays for the compilation. Both array
    kinds a run meets are covered: a scenario's read-only ride and weights
    (numba compiles read-only arrays apart) and writable ones.
    """
    from .discretize import discretize
    from .simulator import SIMULATOR_PRESETS
    from .vestibular import VESTIBULAR_PRESETS

    model = discretize(VESTIBULAR_PRESETS["telban-cardullo"], 0.01)
    for writable in (False, True):
        u_a, Q, R = np.zeros((4, 2)), np.ones(2), np.ones(2)
        for array in (u_a, Q, R):
            array.setflags(write=writable)
        problem = WashoutProblem(model, u_a, SIMULATOR_PRESETS["eclipse-ii"], Q, R)
        certify(problem, np.zeros((4, 2)), np.zeros((4, 5)))
        window = problem.window(u_a, x0=np.ones(8), p0=np.ones(3) * 1e-3, terminal=True)
        certify(window, u_a, np.zeros((5, 5)))
