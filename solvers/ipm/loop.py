r"""One interior point for every stage structure: a matrix-free predictor-corrector method.

The problem is the operator form (Cho et al., Sec. 3.2) of a stage structure
(:class:`~.structure.Stages`: one 2-DOF pair, or coupled pairs; a whole ride
or a receding-horizon window),

.. math::
    \min_u \sum_p \tfrac12 u_p^T H_p u_p + c_p^T u_p \quad\text{s.t.}\quad
    |u_p| \le u_{\max,p},\; |\theta_p|, |v_p|, |d_p| \le \text{limits},\;
    lo_k \le F_k\, q(k) \le hi_k,

(and, in a window, the terminal rows and ``v_n = 0``), with
``H_p = 2 (K_p^T Q_{e,p} K_p + R_{s,p})``. Every product is matrix-free: the
gradient ``H u + c`` by the compensated state-space recursion of each pair's
vestibular model from the sensation error itself (:mod:`.gen_gradient`: no FFT
buffer, and no cancellation between ``H u`` and ``c``), the rows by running
sums; only O(N) numbers are stored.

Method
------
A primal-dual interior-point method (Mehrotra predictor-corrector) from a
strictly feasible start (:mod:`.start`: ``u = 0`` at rest). The slacks are
never stored: each compiled sweep (:mod:`.rows`) recomputes the rows from ``u``
and takes ``s = hi - y``, ``y - lo``, so every iterate stays strictly inside all
rows (no projection, no tightening). Each Newton step (:mod:`.newton`) solves

.. math:: S\,\Delta u = r, \qquad S = H + C^T \Sigma C,

exactly by a Riccati recursion (:mod:`.riccati`): ``S x = r`` is the
optimality condition of a linear-quadratic control problem whose state is the
pairs' vestibular states plus the platform states the rows need, solved by a
backward pass, a backward affine pass and a forward sweep in O(N) time. With
``segment`` set the factor keeps the Riccati matrix every ``segment`` stages and
recomputes gains per segment (and the barrier weights from the iterate), so it
stores no per-stage number: ``fftcg`` and ``fftcg_stored`` are the two memory
variants of this one loop.

Stopping rule
-------------
``optimal`` when the complementarity ``s^T z`` (which bounds the duality gap
of the strictly feasible iterate) is at most ``eps`` and the dual residual
``||H u + c + C^T (z_h - z_l)||_inf`` at most ``eps max(1, ||c||_inf)`` (see
:class:`Settings`; a window's ``|v_n| <= eps v_max`` too); ``max_iter`` or
``time_limit`` at those limits. ``inaccurate`` when neither measure (each over
its tolerance) has fallen by 10 % for ``_STALL`` iterations (:class:`_Progress`;
judged apart, because far from the central path ``s^T z`` grows while the dual
residual falls by decades), or when a step breaks down (a direction that is not
finite, a division by zero, no step length that keeps every recomputed slack
positive): the iterate before it is returned with the reason in ``message``,
never an exception. ``infeasible`` (a window proved so) and ``error`` (no
strictly feasible start, or a residual that is not finite) return ``u = 0``.

Rounding floor: a slack is recomputed as ``hi - y`` from exact running sums
(:mod:`.gen_rows`), so it is known to the spacing of the doubles at the bound;
the step ``u + alpha du`` is exact in double-double and rounded to doubles with
a second-order error feedback (:meth:`.rows.Rows.step_to`), which moves
``theta`` and ``v`` by ``dt`` and ``d`` by ``2 dt^2`` spacings of ``u`` at any
``N`` (plain rounding: ``dt sqrt(N)`` and ``dt^2 N^1.5 / sqrt 3``, the floor
that kept N = 1e8 from mid). The corrector never aims a slack below that
level (:meth:`.rows.Rows.set_floor`), a step whose recomputed slacks are not all
positive is halved, and inputs are kept strictly inside their limits. Where
``s^T z`` is within ``eps`` of ``sum z floor`` (all the rounding leaves to gain),
or steps had to be cut, or the run stalls or breaks down, with the dual test
met and ``s^T z <= eps max(1, |J|)``, the answer is ``optimal`` with ``message``
saying so (before the exact step ``sum z floor`` exceeded ``eps = 1e-9`` at N = 1e5).

Windows
-------
A window's initial vestibular state is in each pair's ``c``; its platform state
``p0`` starts the rows' sums, its terminal rows are the Riccati matrix after the
last input (exact), and ``v_n = 0`` borders the Newton system (:mod:`.newton`).
A window's corrector keeps a centring floor ``sigma >= 0.02`` (:data:`SIGMA_MIN`)
and, after each step, every ``s z >= mu / 100`` (:meth:`.rows.Rows.safeguard`).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import gen_gradient, gen_rows, gen_step
from .gen_gradient import cost_term
from .newton import (
    Barrier,
    Breakdown,
    Equality,
    Newton,
    compiled_parts,
    loop_arguments,
    prepare_compiled,
    step,
    step_failure,
)
from .pose_cost import PoseCost
from .riccati import StageModel, stage_model
from .riccati import prepare as prepare_riccati
from .rows import Rows
from .rows import prepare as rows_prepare
from .start import THIN, WARM, start
from .structure import Stages

__all__ = ["SIGMA_MIN", "Result", "Settings", "prepare", "solve"]

FloatArray = NDArray[np.float64]

_STALL = 5
"""Iterations without progress (see :class:`_Progress`) before giving up (rounding)."""
_STALL_WINDOW = 10
"""The same for a window (a start state or a terminal condition: short, its iterations cheap).

A coupled window of the whole c1722 ride (SIMONA legs, cylinder, H = 1 s) that made no progress
for 5 iterations went on to converge: with 5, 17 of 19 901 windows fell back
(``results/mpc_hexapod``), 4 of them in the first 35 s; with 10, none in those 35 s and 3 on the ride.
"""
_STALL_NONCONVEX = 20
"""The same for a QP whose pose weight is not positive semidefinite (the exact legs' curvature).

Its first steps are short (the exact curvature of the random ride at N = 3e4, ``clipped = 1``:
steps of 5e-4 to 1e-2 for 9 iterations, the dual residual falling by 8 %, then by decades) and
its inertia correction slows it where it acts: with 5 that QP ended "no progress" and with 30 it
ended ``optimal`` in 44 iterations; a 50-sample QP with 30 times the exact curvature needed 20.
"""
_FLOOR = "s'z = {:.3g} ({:.3g} of max(1, |J|)): stopped at the rounding floor of the recomputed slacks"
_PROGRESS = 0.9
"""A scaled measure that falls below this fraction of its value at the last progress is progress."""
SIGMA_MIN = 0.02
"""Smallest centring fraction ``sigma`` of a window's corrector (Mehrotra's ``(mu_aff / mu)^3`` may be less).

Without it Mehrotra's rule cycled on the short, tight windows at the end of a ride (a platform
braking hard next to its travel limit, 2 to 4 samples): ``s'z`` alternating between two values
for ever while the dual residual fell (3 of 601 windows of the 6 s random ride at H = 1 s).
0.01 still cycled on one of them; 0.02 solved all, at a median of 9 iterations against 8
(0.05: 10, 0.1: 12). A whole ride keeps the plain rule.
"""
_PLAIN_AFTER = 5
"""Iterations without progress after which a window's corrector drops Mehrotra's second-order term.

Three coupled windows of the whole c1722 ride (SIMONA legs, cylinder, H = 1 s: steps 6710, 18458
and 19899) cycled with the dual residual at 1e-15 (or oscillating) and ``s'z`` alternating between
two or four values: one pair's input at a window's last sample, where the cost is nearly flat,
swung from one limit to the other every iteration (``s z`` of the far row 1000 times ``mu``), as
the rudder-kick windows did before the safeguard (:meth:`.rows.Rows.safeguard`). Plain centring
steps (the corrector without ``ds dz``) left the cycle in every case: ``optimal`` after 51, 45
and 28 iterations (more centring alone, ``sigma >= 0.1`` from the stall on, did not: the cycle
went on). Windows that make progress never reach it, so their path is unchanged.
"""


@dataclass(frozen=True)
class Settings:
    """Settings of :func:`solve` (keyword-only in use).

    Parameters
    ----------
    eps
        Tolerance: stop when the complementarity ``s^T z`` (which bounds the duality gap of
        the strictly feasible iterate) is at most ``eps`` and the dual residual at most
        ``eps max(1, ||c||_inf)``. The dual test is relative because an FFT product with ``H``
        carries a rounding error of about ``1e-16 ||H|| ||u||``, and ``||H||`` grows like ``N^2``
        (the tilt integrator).
    max_iter
        Maximum number of interior-point iterations.
    segment
        ``None`` stores the Riccati gains of the whole horizon (fastest); an integer ``B`` keeps
        the Riccati matrix every ``B`` stages and recomputes gains per segment (``O(B + N/B)``
        memory for the factor, about three times the factorisation work).
    cg_max_iter
        PCG refinement iterations on the true ``S`` after each Riccati solve; 0 (the default)
        trusts the Riccati solve, which was measured to be as accurate as the FFT products.
    cg_rtol
        Relative tolerance of the PCG refinement.
    step_fraction
        Fraction of the step to the boundary taken (``< 1`` keeps iterates interior).
    time_limit_s
        Wall-clock limit [s] (compilation not counted).
    nonconvex
        How a QP whose pose weight is not convex is solved: ``"barrier"`` (the default) by the
        barrier problem's Newton steps backtracked on its merit (:class:`.newton.Barrier`: a local
        minimum downhill of the start), ``"mehrotra"`` by the predictor-corrector of a convex QP
        (*a* KKT point; kept to compare).
    compiled_step
        Whether each Mehrotra step (no pose weight, no PCG refinement) is one compiled call
        (:mod:`.gen_step`, the same operations as from Python, to the last bit) or each of its
        operations a call from Python. ``None`` (the default): compiled for a window (a start
        state or a terminal condition: a receding horizon's, where the Python between the kernels
        was most of a step's time), from Python for a whole ride (where the kernels are: the
        compiled step would only add a compilation per structure).
    """

    eps: float = 1e-9
    max_iter: int = 200
    segment: int | None = None
    cg_max_iter: int = 0
    cg_rtol: float = 1e-14
    step_fraction: float = 0.995
    time_limit_s: float = math.inf
    nonconvex: str = "barrier"
    compiled_step: bool | None = None

    def __post_init__(self) -> None:
        if self.nonconvex not in ("barrier", "mehrotra"):
            raise ValueError(f"nonconvex must be 'barrier' or 'mehrotra', got {self.nonconvex!r}")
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
class Result:
    """Outcome of :func:`solve`, in the form's layout (:meth:`.structure.Stages.form_answer`).

    ``status`` is one of ``optimal``, ``inaccurate`` (no progress for ``_STALL`` iterations, or a
    step broke down), ``max_iter``, ``time_limit``, ``error`` (no strictly feasible start, or a
    residual at the iterate is not finite: bad data), ``infeasible`` (a window proved
    infeasible; ``x`` is then ``u = 0``); ``message`` gives the reason of any but a plain
    ``optimal``, ``max_iter`` or ``time_limit``. The last iterate is returned in every case
    (strictly feasible). ``y`` holds each pair's multiplier of ``v_n = 0`` (windows with a
    terminal condition).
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
    compile_time_s: float = 0.0
    history: list[dict[str, float]] = field(default_factory=list)
    message: str = ""
    y: FloatArray | None = None
    warm_start: bool = False
    """Whether the start was a window's shifted previous plan (:func:`.start.shifted_start`)."""
    inertia: dict[str, float] | None = None
    """With a pose weight: the inertia correction's ``steps`` (steps whose Newton matrix needed
    ``delta > 0``), ``indefinite`` (factorisations found not positive definite), ``last_delta``
    (:class:`.newton.Inertia`) and ``convex`` (1 when the weight is positive semidefinite); else ``None``."""


_MONOTONIC_IS_PERF_COUNTER = sys.platform == "linux"
"""Whether ``CLOCK_MONOTONIC`` is ``time.perf_counter``'s clock (what the compiled loop's limit reads)."""

_PREPARED: set[Any] = set()
"""The structures whose kernels this process has called (compiled or loaded) already."""


def prepare(stages: Stages, model: StageModel | None = None, *, window: bool | None = None) -> float:
    """Compile (or load from numba's disk cache) every kernel a solve of ``stages`` runs; the seconds taken.

    A new structure compiles once per machine; a loaded one takes milliseconds, and one already
    prepared in this process nothing. ``window``: whether its solves are windows' (their steps
    compiled, :attr:`Settings.compiled_step`); ``None``: :attr:`.structure.Stages.window`, which
    reads the values (a receding horizon's first windows start at rest: the caller says so).
    """
    t0 = time.perf_counter()
    model = stage_model(stages) if model is None else model
    weighted = stages.pose_W is not None
    window = stages.window if window is None else window
    key = (
        stages.rows,
        model.pattern,
        weighted,
        window,
        *(gen_gradient.pattern(op) for op in stages.pairs),
    )
    if key in _PREPARED:
        return 0.0
    _touch_rows(stages)
    if weighted:
        PoseCost(stages).prepare()
    prepare_riccati(model)
    for op in stages.pairs:
        gen_gradient.prepare(op)
    rows_prepare()
    if window and not weighted:  # a window's steps are compiled (Settings.compiled_step)
        prepare_compiled(stages, Rows(stages), model, None)
    _PREPARED.add(key)
    return time.perf_counter() - t0


def _touch_rows(stages: Stages) -> None:
    """Call every row kernel of ``stages`` once on one stage of dummy data (compiles or loads it)."""
    k = gen_rows.kernels(stages.rows)
    span, cols = stages.column_table()
    P, m, nc = len(stages.pairs), stages.m, len(stages.columns) + stages.n_coupled
    u, g = np.zeros((1, m)), np.zeros((1, m))
    z = np.zeros((1 + int(stages.terminal), nc))
    other = np.zeros((z.shape[0], sum(1 for _, q in stages.columns if q >= 2) + stages.n_coupled))
    data = (stages.bounds, stages.F, stages.lo, stages.hi)
    p0, floor = np.zeros((P, 3)), np.zeros(nc)
    k.values(u, 1.0, p0, span, cols, stages.F, np.empty(z.shape))
    k.merit(u, 1.0, p0, span, cols, z, z, *data)
    k.centre(u, 1.0, p0, span, cols, z.copy(), z.copy(), *data)
    for mode in range(4):
        k.sweep(mode, u, u, mode == 3, 0.0, 0.0, u, 1.0, p0, span, cols, z, z, *data, floor, g, other)
    kin = np.zeros((1, 6 * P))
    k.kinematics_at(u, 1.0, 1, p0, kin)
    n_w = len(stages.weight_columns)
    k.sigma(u, 1.0, span, cols, z, z, *data, 0, kin[0], np.ones((1, m)), np.zeros((1, n_w)))
    k.end_state(u, 1.0, p0, np.empty(6 * P))
    k.adjoint_add(z, z, True, 1.0, span, cols, stages.F, g)
    k.adjoint_other(other, 1.0, span, cols, stages.F, g)


def solve(
    stages: Stages,
    settings: Settings | None = None,
    *,
    initial: FloatArray | None = None,
    model: StageModel | None = None,
    phase_one: bool = True,
) -> Result:
    """Solve the stage structure's QP; see the module docstring for the method.

    Parameters
    ----------
    stages, settings
        The problem and the settings.
    initial
        A window's previous plan shifted (n, m): the start when it (or a blend of it with a
        braking input) is strictly inside every row (:func:`.start.shifted_start`).
    model
        The structure's :func:`.riccati.stage_model`, when the caller keeps it across solves.
    phase_one
        Whether a window without a shifted or braking start tries the phase-one LP (O(n^2)).

    Returns
    -------
    Result
        The solution in the form's layout, strictly inside every row, with multipliers and
        iteration counts.
    """
    settings = settings or Settings()
    t_start = time.perf_counter()
    m = stages.m
    rows = Rows(stages)
    model = stage_model(stages) if model is None else model
    # The kernels generated for this structure: compiled once per pattern and machine (numba
    # keeps them on disk), a one-time cost counted apart and not against the time limit.
    compile_time = prepare(stages, model)
    two_r = np.concatenate([2.0 * np.asarray(op.R, dtype=float) for op in stages.pairs])
    c_norm = max(float(np.max(np.abs(op.c))) for op in stages.pairs)
    tol_dual = settings.eps * max(1.0, c_norm)
    window = stages.window
    if window and settings.cg_max_iter:
        raise ValueError("the PCG refinement (cg_max_iter > 0) does not take a window")
    pose = None if stages.pose_W is None else PoseCost(stages)
    z_l, z_h = rows.zeros(), rows.zeros()
    u, note, why = start(stages, rows, settings.eps, z_l, initial, phase_one)
    # A start from the shifted plan keeps the centred multipliers z = 1 / s (s z = 1) of a cold
    # start: with s z = 1e-2 the first 4 s of the 60 s random ride at H = 2 s took a median of 9
    # iterations a window against 11, but a start away from the window's answer then cycled
    # (s'z alternating between two values, 30 iterations).
    warm = note == WARM
    if u is None:
        return _no_start(
            stages, why, settings.eps, time.perf_counter() - t_start - compile_time, compile_time
        )
    rows.start_multipliers(u, z_l, z_h)
    note = "" if warm else note
    eq = Equality(stages, rows) if stages.terminal else None
    newton = Newton(
        stages,
        rows,
        model,
        two_r,
        settings.segment,
        settings.step_fraction,
        SIGMA_MIN if window else 0.0,
        eq,
        settings.cg_max_iter,
        settings.cg_rtol,
        pose,
    )
    newton.compiled_step = window if settings.compiled_step is None else settings.compiled_step
    if pose is not None and not pose.convex and eq is None and settings.nonconvex == "barrier":
        # A nonconvex QP (the exact legs' curvature): the barrier problem's Newton steps, backtracked
        # on its merit (newton.Barrier), so that the KKT point reached is a local minimum downhill of
        # the start, not any KKT point (Mehrotra's predictor-corrector reached one 4.8e-2 m away, J
        # about 100 higher, on the hexapod random ride at N = 1e5: results/hexapod/sqp3).
        mu0 = rows.merit(u, z_l, z_h)[0] / max(rows.n_rows, 1)
        newton.barrier = Barrier(
            lambda x: _objective(stages, pose, x)[0], rows, mu0, settings.eps / (10.0 * max(rows.n_rows, 1))
        )
        newton.second_order = False
    setup_time = time.perf_counter() - t_start - compile_time

    history: list[dict[str, float]] = []
    cg_counts: list[int] = []
    status, message = "max_iter", ""
    iteration = 0
    dual_res = compl = math.inf
    stall = _STALL_WINDOW if window else _STALL
    if pose is not None and not pose.convex:
        stall = max(stall, _STALL_NONCONVEX)
    progress = _Progress(stall)
    rounded = False  # the last step was cut because rounding left a slack <= 0
    t_solve = time.perf_counter()
    limit = t_start + compile_time + settings.time_limit_s
    # The iterations below in one compiled call (gen_step.solve: the same numbers); it reads the
    # time limit on Linux's monotonic clock, perf_counter's there.
    if newton.compiles and (_MONOTONIC_IS_PERF_COUNTER or not math.isfinite(limit)):
        status, message, iteration, dual_res, compl = _compiled_loop(
            newton, settings, (u, z_l, z_h), tol_dual, stall, limit, history, cg_counts
        )
    else:
        for iteration in range(1, settings.max_iter + 1):
            # Residuals: g = H u + c (+ the pose weight's), r_d = g + C'(z_h - z_l) (+ A y); s'z.
            cost, g = _objective(stages, pose, u)
            r_d = g.copy()
            rows.adjoint_add(z_h, z_l, r_d)
            if eq is not None:
                eq.dual_add(r_d)
            dual_res = float(np.max(np.abs(r_d)))
            del r_d
            compl, s_min = rows.merit(u, z_l, z_h)
            history.append(
                {
                    "iteration": iteration,
                    "dual_residual": dual_res,
                    "complementarity": compl,
                    "cost": cost,
                    "min_slack": s_min,
                }
            )
            if not (math.isfinite(dual_res) and math.isfinite(compl) and math.isfinite(cost) and s_min > 0):
                status, message = "error", f"iterate {iteration} is not strictly feasible or not finite"
                break
            rel_dual, rel_compl = dual_res / tol_dual, compl / settings.eps
            if eq is not None:  # the equality v_n = 0 counts with the dual residual
                v_n = eq.residual(u)
                rel_dual = max(rel_dual, float(np.max(np.abs(v_n) / (settings.eps * eq.scale))))
            # At the rounding floor (s'z within eps of sum z floor, or a step was cut because
            # recomputed slacks came out <= 0) the complementarity is judged relative to the cost,
            # as the dual residual is to ||c||.
            floor_ok = rel_dual <= 1.0 and compl <= settings.eps * max(1.0, abs(cost))
            at_floor = rounded or compl <= settings.eps + rows.floor_gap(u, z_l, z_h)
            if max(rel_dual, rel_compl) <= 1.0 or (floor_ok and at_floor):
                status = "optimal"
                if rel_compl > 1.0:
                    message = _FLOOR.format(compl, compl / max(1.0, abs(cost)))
                break
            if newton.barrier is not None:  # the next subproblem once this one is solved
                newton.barrier.update(u, z_l, z_h, dual_res, tol_dual / settings.eps)
            if window and iteration - progress.iteration >= _PLAIN_AFTER:
                newton.second_order = False  # a stalled window: plain centring steps (_PLAIN_AFTER)
            if progress.stalled(iteration, rel_dual, rel_compl):
                status, message = _stalled(floor_ok, progress.stall, dual_res, compl, cost)
                break
            if time.perf_counter() - t_start - compile_time > settings.time_limit_s:
                status = "time_limit"
                break
            try:
                alpha, rounded = step(newton, cg_counts, g, compl, (u, z_l, z_h))
            except Breakdown as exc:
                status, message = _broke(iteration, exc, floor_ok, compl, cost)
                break
            history[-1]["alpha"] = alpha
            if pose is not None:  # the inertia correction of this step's Newton matrix (0: none needed)
                history[-1]["delta"] = newton.inertia.delta
            if newton.barrier is not None:  # the subproblem's mu and its merit where this step started
                history[-1]["mu"], history[-1]["merit"] = newton.barrier.mu, newton.barrier.last
            # Keep s z near the central path (Rows.safeguard): a window's, and the barrier method's (the
            # first exact QP of the N = 1e5 random ride ended "no progress in 20 iterations" without it,
            # the dual residual stuck at 0.57 with s'z 2e-7; optimal in 78 iterations with it).
            if window or newton.barrier is not None:
                rows.safeguard(u, z_l, z_h)
            del g
    solve_time = time.perf_counter() - t_solve
    g = np.empty((0, m))

    inertia = None
    if pose is not None:
        inertia = {
            "steps": float(sum(1 for h in history if h.get("delta", 0.0) > 0.0)),
            "indefinite": float(newton.inertia.failed),
            "last_delta": newton.inertia.last,
            "convex": float(pose.convex),
        }
        if newton.barrier is not None:
            inertia["backtracks"] = float(newton.barrier.backtracks)
            inertia["armijo_unmet"] = float(newton.barrier.unmet)
        if status == "optimal" and not pose.convex:  # no weak duality: a KKT point, not a certified optimum
            message = "; ".join(p for p in (message, "a KKT point of a nonconvex QP (pose weight)") if p)
    x, z, z_box, y = stages.form_answer(u, z_l, z_h, None if eq is None else eq.y.copy())
    return Result(
        x=x,
        status=status,
        iterations=iteration - 1,  # Newton steps taken to reach the returned iterate
        cg_iterations=cg_counts,
        dual_residual=dual_res,
        complementarity=compl,
        z=z,
        z_box=z_box,
        setup_time_s=setup_time,
        solve_time_s=solve_time,
        compile_time_s=compile_time,
        history=history,
        message="; ".join(part for part in (note, message) if part),
        y=y,
        warm_start=warm,
        inertia=inertia,
    )


def _compiled_loop(
    newton: Newton,
    settings: Settings,
    iterate: tuple[FloatArray, FloatArray, FloatArray],
    tol_dual: float,
    stall: int,
    limit: float,
    history: list[dict[str, float]],
    cg_counts: list[int],
) -> tuple[str, str, int, float, float]:
    """The iterations of :func:`solve` in one compiled call (:mod:`.gen_step` ``solve``), in place.

    The same operations and tests as the Python loop, in its order: the same iterates, history and
    messages. ``limit``: the ``time.perf_counter`` reading past which the solve stops. Appends the
    history and the PCG counts (0, 0 a step); returns ``(status, message, iteration, dual residual,
    s'z)`` as the Python loop leaves them.
    """
    u, z_l, z_h = iterate
    rows, eq, stages = newton.rows, newton.equality, newton.stages
    driver, static = compiled_parts(newton)
    y = eq.y if eq is not None else _NO_Y
    floats = (settings.eps, tol_dual, newton.sigma_min, newton.step_fraction, limit)
    ints = (settings.max_iter, max(rows.n_rows, 1), stall, stages.window, _PLAIN_AFTER, len(stages.pairs))
    args = loop_arguments(stages, rows, static, _NO_Y if eq is None else eq.scale, floats, ints)
    hist, info = args[-2], args[-1]
    failure: Exception | None = None
    try:
        code, iteration, floor_ok, steps, step_code = driver.solve(u, z_l, z_h, y, *args)
    except (ZeroDivisionError, FloatingPointError, OverflowError) as exc:  # raised inside a step
        code, step_code = gen_step.LOOP_BREAKDOWN, -1
        iteration, floor_ok, steps = int(info[5]), bool(info[6]), int(info[7])  # where the step began
        failure = Breakdown(f"Newton step failed ({type(exc).__name__}: {exc})")
    for i in range(iteration):
        dual, compl, cost, s_min, alpha = (float(v) for v in hist[i])
        row = {
            "iteration": i + 1,
            "dual_residual": dual,
            "complementarity": compl,
            "cost": cost,
            "min_slack": s_min,
        }
        if not math.isnan(alpha):
            row["alpha"] = alpha
        history.append(row)
    cg_counts.extend((0, 0) * steps)
    if iteration == 0:
        return "max_iter", "", 0, math.inf, math.inf
    dual, compl, cost = (float(v) for v in hist[iteration - 1, :3])
    if code == gen_step.LOOP_OPTIMAL:
        floor = _FLOOR.format(compl, compl / max(1.0, abs(cost))) if compl / settings.eps > 1.0 else ""
        return "optimal", floor, iteration, dual, compl
    if code == gen_step.LOOP_ERROR:
        return "error", f"iterate {iteration} is not strictly feasible or not finite", iteration, dual, compl
    if code == gen_step.LOOP_STALLED:
        return (*_stalled(floor_ok, stall, dual, compl, cost), iteration, dual, compl)
    if code == gen_step.LOOP_TIME_LIMIT:
        return "time_limit", "", iteration, dual, compl
    if code == gen_step.LOOP_BREAKDOWN:
        broke = failure if failure is not None else step_failure(step_code, info)
        if not isinstance(broke, Breakdown):
            raise broke  # the Python loop lets a pivot that is not positive definite through too
        return (*_broke(iteration, broke, floor_ok, compl, cost), iteration, dual, compl)
    return "max_iter", "", iteration, dual, compl


def _stalled(floor_ok: bool, stall: int, dual: float, compl: float, cost: float) -> tuple[str, str]:
    """The status and message of a solve stopped by the stall rule (both loops)."""
    if floor_ok:
        return "optimal", _FLOOR.format(compl, compl / max(1.0, abs(cost)))
    return "inaccurate", f"no progress in {stall} iterations (dual residual {dual:.3g}, s'z {compl:.3g})"


def _broke(iteration: int, exc: Exception, floor_ok: bool, compl: float, cost: float) -> tuple[str, str]:
    """The status and message of a solve stopped by a step's breakdown ``exc`` (both loops)."""
    message = f"iteration {iteration}: {exc}; the last iterate is returned"
    if floor_ok:
        return "optimal", message + "; " + _FLOOR.format(compl, compl / max(1.0, abs(cost)))
    return "inaccurate", message


_NO_Y = np.zeros(0)


def _gradient(stages: Stages, u: FloatArray) -> FloatArray:
    """``H u + c`` (n, m): each pair's gradient in its columns."""
    g = np.empty(u.shape)
    for p, op in enumerate(stages.pairs):
        gen_gradient.gradient(op, u, g, 2 * p)
    return g


def _objective(stages: Stages, pose: PoseCost | None, u: FloatArray) -> tuple[float, FloatArray]:
    """The QP's cost at ``u`` and its gradient (n, m), the pose weight's term included in both."""
    g = _gradient(stages, u)
    cost = _cost(stages, u, g)
    return cost + (pose.add_gradient(u, g) if pose is not None else 0.0), g


def _cost(stages: Stages, u: FloatArray, g: FloatArray) -> float:
    """``J = sum_p 1/2 u_p^T (g_p + c_p) + constant_p`` from the gradient ``g``."""
    if len(stages.pairs) == 1:
        op = stages.pairs[0]
        return 0.5 * float(cost_term(u, g, _linear(op), 0)) + op.constant
    total = 0.0
    for p, op in enumerate(stages.pairs):
        total += 0.5 * float(cost_term(u, g, _linear(op), 2 * p)) + op.constant
    return total


def _linear(op: Any) -> FloatArray:
    """The pair's linear term ``c`` as one C-contiguous float array (2 n,)."""
    return np.ascontiguousarray(op.c, dtype=float).reshape(-1)


class _Progress:
    """The stall rule: progress is a 10 % fall of either scaled measure (above 1) below its own reference.

    The dual residual and the complementarity are judged apart: early on the
    complementarity often grows while the dual residual falls by decades (a
    start far from the central path), and one merit ``max(...)`` then reads
    as a stall although the method is converging. Each measure keeps its own
    reference, its value at its own last progress: with one pair of
    references, replaced by both values whenever either fell, a cycle in which
    the two measures rise and fall in turn read as progress at every iteration
    (the last window of the c1722 ride: 199 iterations, ``max_iter``).
    """

    def __init__(self, stall: int = _STALL) -> None:
        self.ref = [math.inf, math.inf]
        self.iteration = 0
        self.stall = stall

    def stalled(self, iteration: int, rel_dual: float, rel_compl: float) -> bool:
        """Record the scaled measures of ``iteration``; ``True`` once ``stall`` passed without progress."""
        now = (max(rel_dual, 1.0), max(rel_compl, 1.0))
        for i, (x, ref) in enumerate(zip(now, self.ref, strict=True)):
            if x < _PROGRESS * ref and ref > 1.0:
                self.ref[i], self.iteration = x, iteration
        return iteration - self.iteration >= self.stall


_WHY = {
    "infeasible": (
        "the window is infeasible: the platform cannot stop within its limits (phase-one margin < 0)"
    ),
    "no interior": (
        "no strictly feasible start: the window's interior is thinner than {thin:.3g} of its limits "
        "(e.g. a platform braking at exactly its limit); an interior-point method cannot start there "
        "and no limit is widened"
    ),
    "coupled": (
        "no strictly feasible start: no start is strictly inside every coupled row (at rest: lo < 0 < hi "
        "fails); the problem may be infeasible"
    ),
}


def _no_start(stages: Stages, why: str, eps: float, setup_time: float, compile_time: float) -> Result:
    """The result when there is no strictly feasible start (``x = 0``, zero multipliers)."""
    rows = Rows(stages)
    zeros = rows.zeros()
    x, z, z_box, y = stages.form_answer(
        np.zeros((stages.n, stages.m)), zeros, zeros, np.zeros(len(stages.pairs)) if stages.terminal else None
    )
    return Result(
        x=x,
        status="infeasible" if why == "infeasible" else "error",
        iterations=0,
        cg_iterations=[],
        dual_residual=math.inf,
        complementarity=math.inf,
        z=z,
        z_box=z_box,
        setup_time_s=setup_time,
        solve_time_s=0.0,
        compile_time_s=compile_time,
        message=_WHY[why].format(thin=THIN * eps),
        y=y,
    )


def stages_of(form: Any) -> Stages:
    """The stage structure of an operator form: a 2-DOF form, or a six-DOF form's coupled pairs."""
    if getattr(form, "parts", None) is None:
        return Stages.of_pair(form)
    problem = form.problem
    hint = None if problem.start is None else problem.split(problem.start)
    return Stages.of_pairs(tuple(form.parts), problem.coupling, problem.pairs, hint, problem.pose_weight)
