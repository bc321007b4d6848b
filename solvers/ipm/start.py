r"""A strictly feasible start for the interior point (:mod:`.loop`).

* **At rest** (a whole ride) ``u = 0`` is strictly inside every limit of a
  pair (symmetric limits) and, usually, every coupled row (``lo < 0 < hi``).
  When a coupled row excludes it (a sequential QP's trust region around a pose
  away from rest), the structure's start hint scaled by the largest
  ``a < 1`` that is strictly inside every row (:func:`_scaled`).
* **A window** (a start ``p0`` away from rest, or a terminal condition): each
  pair's own start (:func:`pair_start`): brake ``v`` to 0 at a fraction of the
  acceleration limit, move ``d`` half-way back to the centre by a symmetric
  pulse, let ``theta`` decay towards 0; when none of those candidates is
  strictly inside every row (a platform that must brake at nearly its full
  acceleration to stop inside its travel), a phase-one LP on ``a_x``
  (:func:`_phase_one`, HiGHS through SciPy, O(n^2) nonzeros: windows are short)
  finds the input with the largest margin ``t`` relative to every limit, and
  damped Newton steps move that vertex to the analytic centre of the ``a_x``
  rows (:func:`_centre`: the vertex may leave many rows exactly ``t`` from their
  limits). ``t < 0`` proves the window infeasible (status ``infeasible``);
  a margin below ``eps / 10`` (:data:`THIN`) is a window whose feasible set has no
  interior an interior point can start in, e.g. the state reached by braking at
  exactly the limit (status ``error``, "no strictly feasible start": the caller
  falls back; no limit is ever widened). The pairs' starts together must be
  strictly inside the coupled rows too.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .rows import Rows
from .structure import Stages

__all__ = ["THIN", "WARM", "pair_start", "shifted_start", "start"]

WARM = "started from the previous plan shifted"
"""The note of a start from the shifted plan (:func:`shifted_start`)."""

FloatArray = NDArray[np.float64]

THIN = 0.1
"""A start whose smallest slack is below ``THIN eps`` of its limit is no interior (``eps``: the tolerance)."""
_BRAKE = (0.5, 0.8, 0.95, 0.99)
"""Fractions of the acceleration limit tried for braking, gentlest first."""
_CENTRE_STEPS = 50
"""Newton steps towards the analytic centre at most (:func:`_centre`)."""
_CENTRE_TOL = 1.0
"""Newton decrement ``lambda^2`` at which :func:`_centre` stops (the centre need not be exact)."""
_THETA_TAU = 10
"""Samples of the time constant with which the start's ``theta`` decays towards 0."""
_GOOD_MARGIN = 1e-3
"""A start candidate with every slack above this fraction of its limit is taken at once.

Below it the next candidates and the phase-one LP are tried, and the one with the largest
margin is taken: an interior-point method started a rounding error away from a limit (a
braking candidate that stops just short of the travel limit) takes steps of 1e-12 and stalls.
"""
_START_SCALES = tuple(1.0 - np.geomspace(1e-5, 0.7, 17))
_BLEND = (1e-3, 1e-2, 0.1, 0.5)
WARM_MARGIN = 1e-4
"""A shifted start is taken as it is, or with the lightest blend, once every slack is above this fraction.

The shifted plan alone is inside its rows by the grade's step (2e-7 of a limit): started there,
5 of 301 windows of the pitch-surge ride at H = 1 s stalled (``s'z`` stuck near 1). A blend
with a braking input that leaves every slack above 1e-4 (or 1e-6, or 1e-3: the same windows)
stalled on none.
"""
"""Weights of a braking candidate blended into the shifted plan (:func:`shifted_start`), lightest first."""
"""Scales of the start hint tried when rest is outside a coupled row (:func:`_scaled`)."""
_HINT_DEPTH = 1e-10
"""The least depth (relative to each row's width) of a blended window start (:func:`start`).

Below :data:`THIN` ``eps``: the hint is the previous plan shifted, a converged answer whose active
rows sit a barrier's width inside; far above rounding (1e-16), where an interior point stalls.
"""
_BLENDS = (1.0, *(1.0 - np.geomspace(1e-8, 1.0, 33)))
"""Weights of a window's start hint blended with the pairs' own starts (:func:`start`): mostly close to 1
(the hint is a rounding error inside a row where the pairs' starts are outside one by far more)."""


def start(
    stages: Stages,
    rows: Rows,
    eps: float,
    zeros: FloatArray,
    initial: FloatArray | None = None,
    phase_one: bool = True,
) -> tuple[FloatArray | None, str, str]:
    """A strictly feasible input (n, m), a note on how it was found, and why not (``""`` if found).

    The reason is ``"infeasible"`` (a pair's phase-one LP has a negative margin), ``"no
    interior"`` (no start strictly inside by more than :data:`THIN` ``eps``), or ``"coupled"``
    (no start strictly inside the coupled rows). ``zeros`` is a multiplier array of zeros (the
    rows' shape), which the checks read. ``initial``: a window's shifted previous plan, tried
    first (:func:`shifted_start`); ``phase_one=False`` leaves out the phase-one LP and its
    centring (O(n^2)): a window with neither a shifted nor a braking start is then "no interior".
    """
    n, m = stages.n, stages.m
    if initial is not None and stages.window:
        u0, _ = shifted_start(stages, rows, eps, initial)
        if u0 is not None:
            return u0, WARM, ""
    if not stages.window:
        rest = np.zeros((n, m))
        if rows.merit(rest, zeros, zeros)[1] > 0:
            return rest, "", ""
        if stages.start is None:
            return None, "", "coupled"
        scaled, scale = _scaled(rows, stages.start)
        if scaled is None:
            return None, "", "coupled"
        return scaled, f"started from the given start scaled by {scale:g} (rest is outside a coupled row)", ""
    if len(stages.pairs) == 1 and not stages.n_coupled:
        u, why = pair_start(stages.pairs[0], rows, eps, phase_one)
        return u, "", why
    parts = []
    for op in stages.pairs:
        u_p, why = pair_start(op, Rows(Stages.of_pair(op)), eps)
        if u_p is None:
            return None, "", why
        parts.append(u_p)
    u = np.ascontiguousarray(np.concatenate(parts, axis=1))
    if rows.merit(u, zeros, zeros)[1] > 0:
        return u, "", ""
    if stages.start is not None:
        # A window's hint (the previous plan shifted: inside the pairs' limits, at rest at its end):
        # the blend of it and the pairs' starts deepest inside every row, coupled ones included.
        candidates = [np.ascontiguousarray((1.0 - a) * u + a * stages.start) for a in _BLENDS]
        # Rows no input moves (the state now, at the window's first sample) do not count.
        probe = np.random.default_rng(0).standard_normal(u.shape)
        moved = rows.values(probe, np.zeros_like(rows.p0)) != 0.0
        best, a, depth = _deepest(rows, candidates, _BLENDS, moved)
        if best is not None and depth > _HINT_DEPTH and rows.merit(best, zeros, zeros)[1] > 0:
            return best, f"started from the pairs' starts blended with the given start ({a:g})", ""
    return None, "", "coupled"


def shifted_start(
    stages: Stages, rows: Rows, eps: float, plan: FloatArray, target: float | None = None
) -> tuple[FloatArray | None, float]:
    """A strictly feasible start from the previous window's plan shifted and its blend weight: O(n), no LP.

    ``plan`` (n, m) is the previous plan without its first inputs, extended by zeros (at rest).
    With the window's limits graded along it (:attr:`.structure.Stages.grade`, growing by ``g``
    per sample) every row of the shifted plan is inside its limit by ``g`` of it, except the
    terminal rows (the plan's own terminal state, with the same grade). The plan is taken when
    its smallest slack is above ``target`` (default :data:`WARM_MARGIN`) of its limit; else it is
    blended with the
    braking candidates of :func:`pair_start` (``(1 - w) plan + w brake`` for ``w`` in
    :data:`_BLEND`; the rows are convex, so a blend keeps ``1 - w`` of the plan's margin and
    gains ``w`` of the candidate's where the plan is thin): the first blend above
    :data:`WARM_MARGIN`, else the start with the largest margin above :data:`THIN` ``eps``.
    ``v_n = 0`` of a terminal window is met to the tolerance (the Newton steps keep it to rounding
    from there). Only 2-DOF windows (one pair, no coupled rows). Returns the start (``None``: none)
    and the blend's weight ``w`` (0: the plan itself).
    """
    if len(stages.pairs) != 1 or stages.n_coupled:
        return None, 0.0
    op = stages.pairs[0]
    u = np.array(plan, dtype=float, order="C")
    if u.shape != (stages.n, stages.m) or not np.all(np.isfinite(u)):
        return None, 0.0
    target = WARM_MARGIN if target is None else target
    best, best_w, best_margin = None, 0.0, THIN * eps
    if _warm_feasible(u, op, rows, eps):
        margin = _margin(u, rows)
        if margin > best_margin:
            best, best_margin = u, margin
            if margin >= target:
                return best, 0.0
    for brake in _brake_candidates(op):
        for w in _BLEND:
            trial = np.ascontiguousarray((1.0 - w) * u + w * brake)
            if not _warm_feasible(trial, op, rows, eps):
                continue
            margin = _margin(trial, rows)
            if margin > best_margin:
                best, best_w, best_margin = trial, w, margin
                if margin >= target:
                    return best, best_w
    return best, best_w


def _warm_feasible(u: FloatArray, op: Any, rows: Rows, eps: float) -> bool:
    """Strictly inside every row (inputs snapped in place), ``|v_n| <= eps v_max`` with a terminal row."""
    rows.snap_inputs(u)
    zeros = rows.zeros()
    _, s_min = rows.merit(u, zeros, zeros)
    if not s_min > 0:
        return False
    if not op.terminal:
        return True
    v_max = float(op.lim[3])
    scale = v_max if math.isfinite(v_max) else 1.0
    return abs(float(rows.end_state(u)[0, 1])) <= eps * scale


def _theta_decay(op: Any) -> FloatArray:
    """``theta_dot`` (n,): ``theta`` decays towards 0 (:data:`_THETA_TAU`, at most half its limit)."""
    n, dt = op.n_samples, float(op.dt)
    theta0 = float(op.start[0])
    lim = op.lim
    td = np.zeros(n)
    if math.isfinite(lim[2]) and theta0 != 0.0:
        cap = 0.5 * lim[0] if math.isfinite(lim[0]) else math.inf
        theta = theta0
        for k in range(n):
            td[k] = -min(max(theta / (_THETA_TAU * dt), -cap), cap)
            theta += dt * td[k]
    return td


def _brake_candidates(op: Any) -> list[FloatArray]:
    """The braking inputs (n, 2) of :func:`pair_start`, gentlest first (each an O(n) construction)."""
    n, dt = op.n_samples, float(op.dt)
    _, v0, d0 = (float(x) for x in op.start)
    lim = op.lim
    td = _theta_decay(op)
    a_max = lim[1] if math.isfinite(lim[1]) else 1.0
    out = []
    for beta in _BRAKE:
        a = _brake_and_centre(n, dt, v0, d0, beta * a_max, lim[3])
        if a is not None:
            out.append(np.column_stack([td, a]))
    return out


def pair_start(op: Any, rows: Rows, eps: float, phase_one: bool = True) -> tuple[FloatArray | None, str]:
    """A strictly feasible input (n, 2) of one pair's window and ``""``, or ``None`` and why not.

    ``rows`` are the pair's own rows. Candidates, in this order: for each braking level in
    :data:`_BRAKE`, ``a_x`` brakes ``v`` to 0 at that fraction of the acceleration limit
    (uniform deceleration over the fewest samples), then a symmetric pulse (accelerate, then
    decelerate as long) moves ``d`` half-way back to 0 over the remaining samples and ends at
    rest; ``theta_dot`` makes ``theta`` decay towards 0 with a time constant of
    :data:`_THETA_TAU` samples (at most half its limit); finally ``u = 0``. A candidate is
    strictly feasible when every recomputed slack, terminal rows included, is positive and
    ``|v_n|`` is at rounding level; the first with every slack above :data:`_GOOD_MARGIN` of its
    limit is taken, else the phase-one LP's input (with the same ``theta_dot``) if its margin
    is larger, else the best candidate, if its margin is above :data:`THIN` ``eps``
    (``phase_one=False``: no LP).
    """
    n = op.n_samples
    min_margin = THIN * eps
    td = _theta_decay(op)
    candidates = [*_brake_candidates(op), np.zeros((n, 2))]
    best, best_margin = None, 0.0
    for u in candidates:
        margin = _margin(u, rows)
        if margin > best_margin and _strictly_feasible(u, op, rows):
            best, best_margin = u, margin
            if margin >= _GOOD_MARGIN:
                return u, ""
    grade = rows.stages.grade
    margin, a = _phase_one(op, bool(op.terminal), grade) if phase_one else (0.0, None)
    if a is not None and margin > max(best_margin, min_margin):
        u = np.column_stack([td, _centre(op, bool(op.terminal), a, grade)])
        if _strictly_feasible(u, op, rows):
            return u, ""
    if best is not None and best_margin > min_margin:
        return best, ""
    return None, "infeasible" if margin < -1e-9 else "no interior"


def _margin(u: FloatArray, rows: Rows) -> float:
    """The smallest slack of ``u`` relative to its limit over every row of one pair (terminal rows too)."""
    s_l, s_h = rows.slacks(np.ascontiguousarray(u))
    act = rows.active
    rel = np.minimum(s_l, s_h) / rows.lim
    return float(np.min(rel[act], initial=math.inf))


def _strictly_feasible(u: FloatArray, op: Any, rows: Rows) -> bool:
    """Whether ``u`` (snapped inside its box in place) is strictly inside every row and meets ``v_n = 0``."""
    rows.snap_inputs(u)
    zeros = rows.zeros()
    _, s_min = rows.merit(np.ascontiguousarray(u), zeros, zeros)
    if not op.terminal:
        return bool(s_min > 0)
    v_max = float(op.lim[3])
    scale = v_max if math.isfinite(v_max) else 1.0
    return bool(s_min > 0 and abs(float(rows.end_state(np.ascontiguousarray(u))[0, 1])) <= 1e-12 * scale)


def _scaled(rows: Rows, hint: FloatArray) -> tuple[FloatArray | None, float]:
    """The scaled hint ``a u_start`` (``a`` in :data:`_START_SCALES`) deepest inside every row, and ``a``.

    Every per-pair limit is symmetric about rest, so scaling a feasible input by ``a < 1``
    leaves it strictly inside them; the coupled rows (legs about the current pose, a trust
    region around it) decide ``a``. ``None`` when no scale is strictly inside.
    """
    candidates = [np.ascontiguousarray(scale * hint) for scale in _START_SCALES]
    best, scale, _ = _deepest(rows, candidates, _START_SCALES)
    return best, scale


def _deepest(
    rows: Rows, candidates: list[FloatArray], labels: Any, among: NDArray[np.bool_] | None = None
) -> tuple[FloatArray | None, float, float]:
    """The candidate deepest inside every row, its label and its depth (relative to each row's width).

    ``among`` (the rows' shape) restricts the depth to those entries. ``None`` when none is
    strictly inside.
    """
    act = rows.active if among is None else rows.active & among
    lo, hi = rows._bounds()
    width = np.where(act, hi - lo, 1.0)
    best, best_label, best_depth = None, math.nan, 0.0
    for u, label in zip(candidates, labels, strict=True):
        y = rows.values(u)
        depth = float(np.min(np.where(act, np.minimum(y - lo, hi - y) / width, np.inf)))
        if depth > best_depth:
            best, best_label, best_depth = u, float(label), depth
    return best, best_label, best_depth


def _lp_rows(
    op: Any, terminal: bool, grade: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None, float]:
    """The window's rows on ``a_x``: ``G a <= h``, the limit ``lim`` of each row, ``v_n = 0`` as ``e a = b``.

    The rows are ``+-v_k``, ``+-d_k`` for ``k = 1 .. n-1`` (with a terminal condition also
    ``+-d_n``) and ``+-a_k``, from the platform state ``p0`` (dense: O(n^2), windows are short).
    ``grade`` (n + terminal,): row sample ``k``'s limits are ``lim (1 - grade[k])``, as the
    interior point solves them (:attr:`.structure.Stages.grade`); ``None``: the limits themselves.
    Returns ``(G, h, lim, e, b)``; ``e`` is ``None`` without a terminal condition.
    """
    n, dt = op.n_samples, float(op.dt)
    _, v0, d0 = (float(x) for x in op.start)
    a_max, v_max, d_max = (float(op.lim[i]) for i in (1, 3, 4))
    k = np.arange(n + 1)[:, None]
    j = np.arange(n)[None, :]
    Mv = np.where(j < k, dt, 0.0)  # v_k - v0, k = 0..n
    Md = np.where(j < k, 0.5 * dt * dt * (2 * (k - j) - 1), 0.0)  # d_k - d0 - k dt v0
    last = n + 1 if terminal else n
    keep = np.ones(n + 1) if grade is None else np.append(1.0 - grade, 1.0)[: n + 1]
    blocks, rhs, lims = [], [], []
    for M, off, lim, rows in (
        (Mv, v0 + 0.0 * k[:, 0], v_max, slice(1, n)),
        (Md, d0 + dt * v0 * k[:, 0], d_max, slice(1, last)),
        (np.eye(n), np.zeros(n), a_max, slice(0, n)),
    ):
        if not math.isfinite(lim):
            continue
        for sign in (1.0, -1.0):
            blocks.append(sign * M[rows])
            rhs.append(lim * keep[rows] - sign * off[rows])
            lims.append(lim * keep[rows])
    e = np.ascontiguousarray(Mv[n]) if terminal else None
    return np.vstack(blocks), np.concatenate(rhs), np.concatenate(lims), e, -v0


def _phase_one(op: Any, terminal: bool, grade: FloatArray | None = None) -> tuple[float, FloatArray | None]:
    """``max t`` over ``a_x`` such that every ``v``, ``d`` and ``a_x`` row keeps ``t`` times its limit free.

    Returns ``(t, a)`` (``t`` capped at 1/2; ``-inf`` and ``None`` if the LP fails). The rows are
    those of :func:`_lp_rows` (``grade``: graded as the interior point's: the LP on the limits
    themselves found a margin of 1.6e-6 on a random-attitude window whose graded rows leave
    5.2e-6 less, and its start was outside them). The LP's answer is a vertex: besides the rows
    that fix ``t`` it may leave many others exactly ``t`` from their limits (:func:`_centre`
    moves it inside).
    """
    import scipy.sparse as sp
    from scipy.optimize import linprog

    n = op.n_samples
    G, h, lim, e, b = _lp_rows(op, terminal, grade)
    A_eq = b_eq = None
    if e is not None:
        A_eq = sp.csr_matrix(np.append(e, 0.0)[None, :])
        b_eq = np.array([b])
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    bounds = [(None, None)] * n + [(None, 0.5)]
    try:
        res = linprog(
            cost,
            A_ub=sp.csr_matrix(np.column_stack([G, lim])),
            b_ub=h,
            A_eq=A_eq,
            b_eq=b_eq,
            bounds=bounds,
            method="highs",
        )
    except ValueError:
        return -math.inf, None
    if res.status != 0 or res.x is None:
        return -math.inf, None
    return float(res.x[-1]), np.ascontiguousarray(res.x[:n])


def _centre(op: Any, terminal: bool, a: FloatArray, grade: FloatArray | None = None) -> FloatArray:
    """The analytic centre of the window's rows on ``a_x`` (:func:`_lp_rows`), from a strictly feasible ``a``.

    Damped Newton steps on ``-sum log s`` (slacks relative to their limits) with ``v_n = 0``
    kept (the step lies in the null space of ``e``), at most :data:`_CENTRE_STEPS`, each to at
    most ``0.9`` of the way to the boundary. On the windows reached by braking at exactly the
    limit the phase-one vertex left 58 of the 100 ``d`` rows 1e-14 from the travel limit (a
    platform parked there after it stops) besides the braking rows that fix the margin; the
    interior-point method from there stalled with a dual residual of 30. The centre keeps
    only the rows the geometry pins near their limits. ``a`` is returned if no step helps.
    """
    G, h, lim, e, b = _lp_rows(op, terminal, grade)
    x = np.array(a, dtype=float)
    s = (h - G @ x) / lim
    if not np.all(s > 0):
        return x
    Gs = G / lim[:, None]
    for _ in range(_CENTRE_STEPS):
        w = 1.0 / s
        grad = Gs.T @ w  # gradient of -sum log s
        hess = (Gs * (w * w)[:, None]).T @ Gs
        if e is not None:
            kkt = np.block([[hess, e[:, None]], [e[None, :], np.zeros((1, 1))]])
            rhs = np.append(-grad, b - e @ x)
        else:
            kkt, rhs = hess, -grad
        try:
            dx = np.linalg.solve(kkt, rhs)[: x.size]
        except np.linalg.LinAlgError:
            break
        decrement = float(-grad @ dx)
        ds = -(Gs @ dx)
        with np.errstate(divide="ignore"):
            limit = float(np.min(np.where(ds < 0, -s / ds, math.inf)))
        t = min(1.0, 0.9 * limit) if decrement > 0.25 else 1.0
        if not (math.isfinite(t) and t > 0):
            break
        trial = x + t * dx
        s_new = (h - G @ trial) / lim
        if not np.all(s_new > 0):
            break
        x, s = trial, s_new
        if decrement < _CENTRE_TOL:
            break
    return x


def _brake_and_centre(n: int, dt: float, v0: float, d0: float, a_b: float, v_max: float) -> FloatArray | None:
    """``a_x`` (n,): brake ``v0`` to 0 at most at ``a_b``, then a pulse that halves ``d``.

    ``None`` if the window is too short to stop.
    """
    a = np.zeros(n)
    m = math.ceil(abs(v0) / (a_b * dt)) if v0 != 0.0 else 0
    if m > n:
        return None
    if m:
        a[:m] = -v0 / (m * dt)
    d_stop = d0 + 0.5 * v0 * m * dt  # exact for the uniform deceleration
    p = (n - m) // 2
    if p and d_stop != 0.0:
        a_p = -0.5 * d_stop / (dt * dt * p * p)  # displacement of the pulse: a_p dt^2 p^2
        if abs(a_p) < a_b and abs(a_p) * p * dt < 0.5 * v_max:
            a[m : m + p] = a_p
            a[m + p : m + 2 * p] = -a_p
    return a
