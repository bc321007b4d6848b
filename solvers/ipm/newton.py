r"""One predictor-corrector step of the interior point (:mod:`.loop`), in place, and its breakdowns.

:func:`step` takes one Mehrotra predictor-corrector step: the Newton matrix
factorised by the Riccati recursion (:mod:`.riccati`), the slack and multiplier
steps by the rows' compiled sweeps (:mod:`.rows`), the centring kept above each
row's rounding level (:meth:`.rows.Rows.set_floor`), and the step cut until
every recomputed slack is positive. Anything that breaks a step raises
:class:`Breakdown` with the iterate untouched.

With a terminal condition each pair's equality ``v_n = a_p^T u + v_{0,p} = 0``
borders the Newton system (:class:`Equality`),

.. math::
    \begin{bmatrix} S & A \\ A^T & 0 \end{bmatrix}
    \begin{bmatrix} \Delta u \\ \Delta y \end{bmatrix}
    = \begin{bmatrix} r - A y \\ -v_n(u) \end{bmatrix},

solved by one more Riccati solve ``W = S^{-1} A`` per pair and the Schur
complement ``A^T W``: with ``x = S^{-1} (r - A y)``,
``Delta y = (A^T W)^{-1} (A^T x + v_n(u))`` and ``Delta u = x - W Delta y``.
The current ``y`` is in the right-hand side so that ``x`` is of the size of the
step: solving for ``y + Delta y`` instead leaves ``Delta u`` as the difference
of two vectors of the size of ``W y`` (measured: 1e-15 of 0.5), and the
rounding of that difference grows the dual residual once slacks are small.

**Inertia correction** (IPOPT's, Wächter and Biegler 2006, Sec. 3.1), for a
nonconvex pose weight (the exact legs' curvature of a sequential QP): when the
Riccati recursion finds the Newton matrix not positive definite
(:class:`.riccati.Indefinite`), the step is computed with ``delta M`` added to
every stage's pose weight in the Newton matrix only (:meth:`.pose_cost.PoseCost.weighted`;
the gradient, the right-hand sides and the residuals keep the QP's own
weight, so a KKT point of the QP is still the only fixed point) and
refactorised (:class:`Inertia`): each step tries ``delta = 0`` first, then
``DELTA_0`` times the weight's scale (or a third of the last ``delta`` that
worked), growing by ``GROW`` until the recursion succeeds. It does by the
``delta`` that makes every ``W_k + delta M`` positive semidefinite
(:attr:`.pose_cost.PoseCost.spectrum`), where the rest of the Newton matrix
(``H + C' Sigma C`` with ``2 R > 0``) is positive definite; beyond it the step
breaks down. A convex weight never meets it (its first try succeeds), and a
structure without a pose weight never runs it.

**Barrier merit** (IPOPT's monotone mode, :class:`Barrier`), for a whole-ride QP whose pose
weight is not convex: no predictor; the step is the barrier problem's Newton step at a fixed
``mu`` (the corrector with ``ds dz = 0`` and ``sigma mu = mu``), backtracked from the fraction to
the boundary until Armijo's condition on ``phi_mu`` holds, so that the KKT point reached is a
local minimum downhill of the start (Mehrotra's path reaches *a* KKT point, or stalls).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator, cg

from . import gen_gradient, gen_step
from .gen_riccati import kernels as riccati_kernels
from .gen_riccati import n_gmats
from .gen_rows import MODE_MAX_STEP, MODE_MU, MODE_UPDATE
from .pose_cost import PoseCost
from .riccati import Indefinite, RiccatiFactor, StageModel, Weights
from .rows import Rows
from .structure import Stages

__all__ = [
    "DELTA_0",
    "DELTA_MIN",
    "GROW",
    "SHRINK",
    "Barrier",
    "Border",
    "Breakdown",
    "Equality",
    "Inertia",
    "Newton",
    "compiled_arguments",
    "compiled_parts",
    "loop_arguments",
    "prepare_compiled",
    "step",
    "step_failure",
]

FloatArray = NDArray[np.float64]

_BACKTRACK = 8
"""Halvings of a step whose recomputed slacks are not all positive before giving up."""

DELTA_0 = 1e-4
"""The inertia correction's first ``delta``, relative to the pose weight's scale (IPOPT's ``delta_w^0``)."""
DELTA_MIN = 1e-20
"""The smallest ``delta`` tried, relative to the pose weight's scale (IPOPT's ``delta_w^min``)."""
GROW = 8.0
"""Factor by which ``delta`` grows until the Newton matrix is positive definite (IPOPT's ``kappa_w^+``)."""
SHRINK = 1.0 / 3.0
"""Fraction of the last ``delta`` that worked tried first at the next step (IPOPT's ``kappa_w^-``)."""


class Breakdown(ArithmeticError):
    """A Newton step that cannot be taken (non-finite numbers, a slack lost to rounding)."""


class Equality:
    """Each pair's terminal equality ``v_n = 0`` (a receding-horizon window's), and its multiplier ``y``.

    Attributes
    ----------
    y
        The multipliers (pairs,).
    scale
        Each pair's velocity limit (1 where it is infinite): ``|v_n| <= eps scale`` is met.
    """

    def __init__(self, stages: Stages, rows: Rows) -> None:
        n, m, dt = stages.n, stages.m, stages.dt
        self.rows, self.dt = rows, dt
        self.P = len(stages.pairs)
        self.a = np.zeros((self.P, n, m))
        for p in range(self.P):
            self.a[p, :, 2 * p + 1] = dt  # v_n = v_0 + dt sum_k a_k
        self.y = np.zeros(self.P)
        self.scale = np.array([op.lim[3] if math.isfinite(op.lim[3]) else 1.0 for op in stages.pairs])

    def residual(self, u: FloatArray) -> FloatArray:
        """``v_n(u)`` of each pair."""
        return self.rows.end_state(u)[:, 1]

    def dual_add(self, out: FloatArray) -> None:
        """Add ``A y`` to ``out`` (n, m)."""
        for p in range(self.P):
            if self.y[p]:
                out[:, 2 * p + 1] += self.dt * self.y[p]

    def rhs_start(self, r: FloatArray) -> None:
        """Subtract ``A y`` from a Newton right-hand side ``r`` (n, m)."""
        for p in range(self.P):
            if self.y[p]:
                r[:, 2 * p + 1] -= self.dt * self.y[p]

    def border(self, factor: RiccatiFactor, u: FloatArray) -> Border:
        """``W = S^{-1} A`` (one solve per pair), the Schur complement ``A^T W`` and ``v_n(u)``."""
        W = np.stack([factor.solve(self.a[p]) for p in range(self.P)])
        # A^T W: dt times each W's sum over the samples in each pair's acceleration column.
        schur = _column_sums(W[:, :, 1::2].transpose(2, 0, 1)) * self.dt
        return Border(W, schur, self.residual(u))

    def bordered(self, x: FloatArray, border: Border) -> tuple[FloatArray, FloatArray]:
        """``(du, dy)`` of the bordered system from ``x = S^{-1} (r - A y)``; ``x`` is overwritten."""
        rhs = _column_sums(x[:, 1::2].T) * self.dt + border.v_n
        dy = rhs / border.schur[0, 0] if self.P == 1 else np.linalg.solve(border.schur, rhs)
        for p in range(self.P):
            x -= dy[p] * border.W[p]
        return x, np.atleast_1d(dy)


class Border(NamedTuple):
    """A factor's border (:meth:`Equality.border`): ``W = S^{-1} A`` (pairs, n, m), ``A^T W``, ``v_n(u)``."""

    W: FloatArray
    schur: FloatArray
    v_n: FloatArray


def _column_sums(x: FloatArray) -> FloatArray:
    """Sums over the last axis, each as ``numpy.sum`` of that 1-D run (pairwise, the same rounding)."""
    return np.ascontiguousarray(x).sum(axis=-1)


class Inertia:
    """IPOPT's inertia correction: the ``delta`` a step tries in turn, and the one that worked last.

    ``delta`` is in units of the pose weight's scale (``top`` of :attr:`.pose_cost.PoseCost.spectrum`)
    and is added as ``delta M`` to every stage's pose weight in the Newton matrix (module docstring).

    Attributes
    ----------
    last
        The last ``delta > 0`` that gave a positive definite Newton matrix (0: none yet).
    delta
        The ``delta`` of the last step (0: its Newton matrix was positive definite as it is).
    failed
        Factorisations that found the Newton matrix not positive definite, over the solve.
    """

    def __init__(self) -> None:
        self.last = 0.0
        self.delta = 0.0
        self.failed = 0

    def trials(self, pose: PoseCost) -> Iterator[float]:
        """The ``delta`` to try for one step: 0, then from ``DELTA_0`` (or ``SHRINK * last``) up by ``GROW``.

        The ladder ends at the first ``delta`` at or above the one that makes every stage's
        weight positive semidefinite (none when every weight is).
        """
        yield 0.0
        top, need = pose.spectrum
        if need <= 0.0:
            return
        delta = DELTA_0 * top if self.last == 0.0 else max(DELTA_MIN * top, SHRINK * self.last)
        while True:
            yield delta
            if delta >= need:
                return
            delta *= GROW

    def factor(
        self, newton: Newton, n: int, weights: Weights, rhs: FloatArray, terminal: FloatArray | None
    ) -> RiccatiFactor:
        """The Riccati factor of the Newton matrix, corrected until positive definite (a pose weight)."""
        pose = newton.pose
        if pose is None:  # no pose weight: S = H + C' Sigma C is positive definite
            return RiccatiFactor.from_weights(
                newton.model, n, weights, segment=newton.segment, rhs=rhs, terminal=terminal
            )
        stage = -1
        for delta in self.trials(pose):
            try:
                factor = RiccatiFactor.from_weights(
                    newton.model,
                    n,
                    pose.weighted(weights, delta),
                    segment=newton.segment,
                    rhs=rhs,
                    terminal=terminal,
                )
            except Indefinite as exc:
                self.failed += 1
                stage = exc.stage
                continue
            self.delta = delta
            if delta > 0.0:
                self.last = delta
            return factor
        raise Breakdown(
            f"the Newton matrix is not positive definite at any inertia correction (stage {stage})"
        )


class Barrier:
    r"""The barrier problem's merit and parameter, for a QP whose pose weight is not convex.

    Mehrotra's predictor-corrector finds *a* KKT point; on a nonconvex QP (the exact legs'
    curvature of a sequential QP) that can be one far from where it starts, with a higher cost.
    IPOPT's monotone mode (Wächter and Biegler 2006, Sec. 2.1-2.3) keeps ``mu`` fixed per
    barrier subproblem, takes the Newton step of

    .. math:: \varphi_\mu(u) = J(u) - \mu \sum_i (\log s_{l,i}(u) + \log s_{h,i}(u))

    (the inertia correction makes the Newton matrix positive definite, so the step descends
    ``phi_mu``) and backtracks it from the fraction to the boundary until Armijo's condition
    ``phi_mu(u + a du) <= phi_mu(u) + ETA a phi_mu'(u) du`` holds (:func:`step`). ``mu`` falls to
    ``max(mu_min, min(KAPPA_MU mu, mu^THETA_MU))`` once the subproblem's error is at most
    ``KAPPA_EPS mu`` (:meth:`update`). Every iterate is strictly inside every row (the slacks are
    recomputed from ``u``), so ``phi_mu`` is defined at each.

    Parameters
    ----------
    objective
        ``J(u)`` with the pose weight's term (the QP's own cost).
    rows
        The structure's rows (their slacks at ``u``).
    mu
        The first barrier parameter (the start's ``s'z`` over the rows).
    mu_min
        The last: ``rows mu_min`` is below the solve's complementarity tolerance.
    """

    ETA = 1e-4
    """Armijo's constant (IPOPT's ``eta_phi``)."""
    KAPPA_EPS = 10.0
    """A subproblem is solved once its error is at most this times ``mu`` (IPOPT's ``kappa_epsilon``)."""
    KAPPA_MU = 0.2
    """Linear decrease of ``mu`` (IPOPT's ``kappa_mu``)."""
    THETA_MU = 1.5
    """Superlinear decrease of ``mu`` (IPOPT's ``theta_mu``)."""
    BACKTRACK = 20
    """Halvings of a step before it is taken without Armijo's condition (and counted in ``unmet``)."""

    def __init__(self, objective: Any, rows: Rows, mu: float, mu_min: float) -> None:
        self.objective, self.rows = objective, rows
        self.mu, self.mu_min = mu, mu_min
        self.unmet = 0
        """Steps taken after ``BACKTRACK`` halvings without meeting Armijo's condition."""
        self.backtracks = 0
        """Halvings of steps for Armijo's condition, over the solve."""
        self.last = math.nan
        """``phi_mu`` at the last step's start (at the ``mu`` of that step)."""
        self._at: tuple[float, float] | None = None
        """``(mu, phi_mu)`` at the current iterate, from the step that reached it (the line search's
        last trial): the next step's start needs no new evaluation while ``mu`` is unchanged."""

    def at_iterate(self, u: FloatArray) -> float:
        """``phi_mu`` at the iterate ``u``: kept from the step that reached it while ``mu`` is the same."""
        if self._at is not None and self._at[0] == self.mu:
            return self._at[1]
        return self.merit(u)

    def reached(self, phi: float) -> None:
        """Record ``phi_mu`` (at the current ``mu``) of the point the step moves to."""
        self._at = (self.mu, phi)

    def merit(self, u: FloatArray) -> float:
        """``phi_mu(u)``; ``inf`` where a slack is not positive."""
        s_l, s_h = self.rows.slacks(u)
        act = self.rows.active
        low, high = s_l[act], s_h[act]
        if not (np.all(low > 0.0) and np.all(high > 0.0)):
            return math.inf
        return float(self.objective(u)) - self.mu * float(np.sum(np.log(low)) + np.sum(np.log(high)))

    def update(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray, dual: float, dual_scale: float) -> None:
        """Lower ``mu`` once the subproblem at ``mu`` is solved to ``KAPPA_EPS mu``.

        The error is the larger of the dual residual over ``dual_scale`` (the solve's dual
        tolerance over its complementarity tolerance: the two measures in one unit) and the
        largest ``|s z - mu|`` over the rows.
        """
        if self.mu <= self.mu_min:
            return
        s_l, s_h = self.rows.slacks(u)
        act = self.rows.active
        products = np.concatenate((s_l[act] * z_l[act], s_h[act] * z_h[act]))
        while self.mu > self.mu_min:
            centring = float(np.max(np.abs(products - self.mu), initial=0.0))
            if max(dual / dual_scale, centring) > self.KAPPA_EPS * self.mu:
                return
            self.mu = max(self.mu_min, min(self.KAPPA_MU * self.mu, self.mu**self.THETA_MU))


@dataclass
class Newton:
    """What a step needs besides the iterate: the structure, its rows and model, the settings."""

    stages: Stages
    rows: Rows
    model: StageModel
    two_r: FloatArray
    segment: int | None
    step_fraction: float
    sigma_min: float
    equality: Equality | None
    cg_max_iter: int = 0
    cg_rtol: float = 1e-14
    pose: PoseCost | None = None
    """The pose weight (a stage cost on the pose, :mod:`.pose_cost`), or ``None``."""
    second_order: bool = True
    """Whether the corrector carries Mehrotra's second-order term (``False``: a plain centring step)."""
    inertia: Inertia = field(default_factory=Inertia)
    """The inertia correction's state over the solve (:class:`Inertia`)."""
    barrier: Barrier | None = None
    """A nonconvex QP's globalisation (:class:`Barrier`): Newton steps on the barrier problem at a fixed
    ``mu``, backtracked on its merit function; ``None``: Mehrotra's predictor-corrector."""
    compiled_step: bool = False
    """Whether a step without a pose weight, a PCG refinement or the barrier method is the compiled one
    (:mod:`.gen_step`: the same operations in one call); else each operation is called from Python."""
    compiled: tuple[Any, tuple[Any, ...]] | None = None
    """The structure's compiled step and its fixed arguments (:func:`compiled_arguments`), once built."""

    @property
    def compiles(self) -> bool:
        """Whether the steps (and the stopping tests' measures) are compiled calls (:attr:`compiled_step`)."""
        return self.compiled_step and self.barrier is None and self.pose is None and self.cg_max_iter == 0


def step(
    newton: Newton,
    cg_counts: list[int],
    g: FloatArray,
    compl: float,
    iterate: tuple[FloatArray, FloatArray, FloatArray],
) -> tuple[float, bool]:
    """One Mehrotra predictor-corrector step, applied to ``iterate = (u, z_l, z_h)`` in place.

    Returns the step length and whether it had to be cut because rounding left a recomputed
    slack at or below 0. ``g`` holds ``H u + c`` and is overwritten (the right-hand sides, then
    the trial point). Raises :class:`Breakdown` (the iterate untouched) when a direction is not
    finite or the step would leave a slack at or below the rounding of its limit.
    """
    u, z_l, z_h = iterate
    rows, eq = newton.rows, newton.equality
    n_rows = max(rows.n_rows, 1)
    mu = compl / n_rows
    barrier = newton.barrier
    rows.set_floor(u)
    if newton.compiles:
        cg_counts.extend((0, 0))  # the predictor's and the corrector's solves, unrefined
        return _compiled_step(newton, g, compl, iterate)
    state = (u, z_l, z_h)
    try:
        # Newton matrix S = H + C' Sigma C (+ S_q' (W + delta M) S_q, a pose weight, corrected until
        # positive definite), factorised exactly by the Riccati recursion; the predictor's right-hand
        # side -(H u + c) rides along with the factor pass.
        np.negative(g, out=g)
        if eq is not None:
            eq.rhs_start(g)  # - A y: the bordered system is solved for the step dy
        weights = rows.barrier_weights(u, z_l, z_h, newton.two_r, newton.segment)
        terminal = rows.terminal_weights(u, z_l, z_h)
        factor = newton.inertia.factor(newton, u.shape[0], weights, g, terminal)
        border = eq.border(factor, u) if eq is not None else None

        if barrier is None:
            # Predictor (affine) direction: S du = -(H u + c).
            du_aff = _solve(newton, factor, g, cg_counts, state, x=factor.first_solution())
            if eq is not None and border is not None:
                du_aff, _ = eq.bordered(du_aff, border)
            _finite(du_aff, "predictor")
            a_p, a_d = rows.sweep(MODE_MAX_STEP, du_aff, None, 0.0, 0.0, *state)
            mu_aff, _ = rows.sweep(MODE_MU, du_aff, None, 0.0, min(1.0, a_p, a_d), *state)
            smu = (mu_aff / n_rows / mu) ** 3 * mu if mu > 0 else 0.0
            smu = max(smu, newton.sigma_min * mu)  # Mehrotra's rule cycled on tight windows
            if not newton.second_order:
                du_aff[:] = 0.0
        else:  # the barrier problem's Newton step at its fixed mu: no predictor
            du_aff, smu = np.zeros_like(u), barrier.mu

        # Corrector: rhs = -(H u + c) + C'[(ds_h dz_h - sigma mu)/s_h - (ds_l dz_l - sigma mu)/s_l]
        # (with ds dz = 0 and sigma mu = mu, the barrier problem's step: rhs = -grad phi_mu).
        rows.corrector_rhs(du_aff, smu, u, z_l, z_h, g)
        dy = None
        du = _solve(newton, factor, g, cg_counts, state)
        if eq is not None and border is not None:
            du, dy = eq.bordered(du, border)
        _finite(du, "corrector")
        del factor
        a_p, a_d = rows.sweep(MODE_MAX_STEP, du, du_aff, smu, 0.0, *state)
    except (ZeroDivisionError, FloatingPointError, OverflowError) as exc:
        raise Breakdown(f"Newton step failed ({type(exc).__name__}: {exc})") from None
    alpha = min(1.0, newton.step_fraction * min(a_p, a_d))
    if not (math.isfinite(alpha) and alpha > 0):
        raise Breakdown(f"no step possible (primal {a_p:.3g}, dual {a_d:.3g})")
    # The step to the boundary is computed from C du; the new slacks are recomputed from the
    # rounded u + alpha du (rounded so that the running sums keep their accuracy: Rows.step_to).
    # Near the end a slack within rounding of its bound could still come out zero or negative:
    # shorten the step until every recomputed slack is positive.
    trial = g  # the right-hand sides are solved: their memory holds the trial point
    rounded = False
    if barrier is not None:
        alpha = _armijo(barrier, rows, u, du, alpha, -float(np.vdot(g, du)), trial)
    else:
        for _ in range(_BACKTRACK):
            rows.step_to(u, du, alpha, trial)
            _, s_min = rows.merit(trial, z_l, z_h)
            if s_min > 0:
                break
            alpha *= 0.5
            rounded = True
        else:
            raise Breakdown(f"a slack is lost to rounding at every step length down to {alpha:.3g}")
    rows.sweep(MODE_UPDATE, du, du_aff, smu, alpha, *state)
    if eq is not None and dy is not None:
        eq.y += alpha * dy
    u[:] = trial
    return alpha, rounded


def _compiled_step(
    newton: Newton, g: FloatArray, compl: float, iterate: tuple[FloatArray, FloatArray, FloatArray]
) -> tuple[float, bool]:
    """The step of :func:`step` in one compiled call (:mod:`.gen_step`): the same operations, no Python."""
    u, z_l, z_h = iterate
    driver, static = compiled_parts(newton)
    rows, eq = newton.rows, newton.equality
    y = eq.y if eq is not None else _NO_Y
    info = np.zeros(5)
    try:
        code = driver.step(
            u,
            z_l,
            z_h,
            g,
            y,
            compl,
            max(rows.n_rows, 1),
            newton.second_order,
            newton.sigma_min,
            newton.step_fraction,
            _BACKTRACK,
            *static,
            info,
        )
    except (ZeroDivisionError, FloatingPointError, OverflowError) as exc:
        raise Breakdown(f"Newton step failed ({type(exc).__name__}: {exc})") from None
    if code == gen_step.OK:
        return float(info[0]), bool(info[1])
    raise step_failure(code, info)


def step_failure(code: int, info: FloatArray) -> ArithmeticError:
    """The exception of a compiled step's breakdown ``code`` (:mod:`.gen_step`), its numbers in ``info``.

    :class:`.riccati.Indefinite` for a pivot that is not positive definite, else :class:`Breakdown`.
    """
    if code == gen_step.INDEFINITE:
        return Indefinite(int(info[4]))
    if code == gen_step.NO_STEP:
        return Breakdown(f"no step possible (primal {info[2]:.3g}, dual {info[3]:.3g})")
    if code == gen_step.ROUNDED_AWAY:
        return Breakdown(f"a slack is lost to rounding at every step length down to {info[0]:.3g}")
    return Breakdown(
        f"the {'predictor' if code == gen_step.BROKEN_PREDICTOR else 'corrector'} direction is not finite"
    )


_NO_Y = np.zeros(0)


def compiled_parts(newton: Newton) -> tuple[Any, tuple[Any, ...]]:
    """``newton``'s compiled module and the step's fixed arguments (:func:`compiled_arguments`), kept."""
    if newton.compiled is None:
        P_eq = 0 if newton.equality is None else newton.equality.P
        newton.compiled = compiled_arguments(
            newton.stages, newton.rows, newton.model, newton.two_r, newton.segment, P_eq
        )
    return newton.compiled


def compiled_arguments(
    stages: Stages, rows: Rows, model: StageModel, two_r: FloatArray, segment: int | None, P_eq: int
) -> tuple[Any, tuple[Any, ...]]:
    """The compiled step of a structure (:mod:`.gen_step`) and its arguments that stay the same over a solve.

    ``P_eq``: the pairs with a terminal equality ``v_n = 0`` (0: none).
    """
    gradients = tuple(gen_gradient.module(op) for op in stages.pairs)
    driver = gen_step.kernels(riccati_kernels(model.pattern).module, rows.k, gradients)
    rw = (rows.dt, rows.p0, rows.span, rows.cols, rows.bounds, rows.F, rows.lo, rows.hi, two_r)
    w_i, w_j = model.w_index
    rmodel = (model.a, model.b, model.Qy, model.Sy, model.Ry, w_i, w_j)
    sizes = (
        0 if segment is None else int(segment),
        model.n_z,
        n_gmats(model.pattern),
        len(stages.weight_columns),
        rows.n_other,
        bool(stages.terminal),
        P_eq,
        len(stages.pairs),
    )
    n = stages.n
    graded = rows.bounds.shape[0] > 1  # a window's graded limits: each sample's input inside its own
    inputs = rows.input_columns if graded else []
    snap_cols = np.array([col for col, _ in inputs], dtype=np.int64)
    snap_inner = np.empty((len(inputs), n))
    for i, (_, c) in enumerate(inputs):
        snap_inner[i] = np.nextafter(rows.bounds[:n, c], 0.0)
    return driver, (rw, (rows.floor, rows.inner_columns), rmodel, sizes, snap_cols, snap_inner)


def loop_arguments(
    stages: Stages,
    rows: Rows,
    static: tuple[Any, ...],
    scale: FloatArray,
    settings_f: tuple[float, ...],
    settings_i: tuple[int, ...],
) -> tuple[Any, ...]:
    """The compiled loop's arguments after the iterate and ``y`` (:func:`.gen_step` ``solve``).

    ``static``: the step's fixed arguments (:func:`compiled_arguments`); ``scale``: the terminal
    equality's scale per pair (empty: none); ``settings_f``: as ``solve`` takes them;
    ``settings_i``: ``(max_iter, n_rows, stall, window, plain_after, n_pairs)`` (the step's
    backtracking count goes in between, as ``solve`` takes them).
    """
    pairs = tuple(gen_gradient.arguments(op) for op in stages.pairs)
    floats = tuple(float(x) for x in settings_f)
    ints = tuple(int(x) for x in (*settings_i[:3], _BACKTRACK, *settings_i[3:]))
    guard = (*rows.loop_data(), np.ascontiguousarray(scale, dtype=float))
    return pairs, static, floats, ints, guard, np.empty((ints[0], 5)), np.zeros(8)


def prepare_compiled(stages: Stages, rows: Rows, model: StageModel, segment: int | None) -> None:
    """Compile (or load from numba's disk cache) the compiled step and loop of ``stages``; run neither."""
    P_eq = len(stages.pairs) if stages.terminal else 0
    two_r = np.zeros(stages.m)
    driver, static = compiled_arguments(stages, rows, model, two_r, segment, P_eq)
    u = np.zeros((stages.n, stages.m))
    z = rows.zeros()
    args = (u, z, z, u, np.zeros(P_eq), 1.0, 1, True, 0.0, 0.5, _BACKTRACK, *static, np.zeros(5))
    driver.step.compile(tuple(numba.typeof(a) for a in args))
    loop = loop_arguments(stages, rows, static, np.ones(P_eq), (1.0,) * 5, (1,) * 6)
    driver.solve.compile(tuple(numba.typeof(a) for a in (u, z, z, np.zeros(P_eq), *loop)))


def _armijo(
    barrier: Barrier, rows: Rows, u: FloatArray, du: FloatArray, alpha: float, slope: float, out: FloatArray
) -> float:
    """The step length from ``alpha`` halved until Armijo's condition on ``phi_mu`` holds; ``out`` the point.

    ``slope`` is ``phi_mu'(u) du`` (``-rhs' du``: the right-hand side is ``-grad phi_mu``).
    """
    phi0 = barrier.last = barrier.at_iterate(u)
    noise = 1e-13 * max(1.0, abs(phi0))  # the rounding of phi itself (IPOPT relaxes the test likewise)
    for _ in range(barrier.BACKTRACK):
        rows.step_to(u, du, alpha, out)
        phi = barrier.merit(out)
        if phi <= phi0 + barrier.ETA * alpha * min(slope, 0.0) + noise:
            barrier.reached(phi)
            return alpha
        alpha *= 0.5
        barrier.backtracks += 1
    rows.step_to(u, du, alpha, out)
    phi = barrier.merit(out)
    if not math.isfinite(phi):
        raise Breakdown(f"a slack is lost at every step length down to {alpha:.3g}")
    barrier.reached(phi)
    barrier.unmet += 1
    return alpha


def _finite(x: FloatArray, what: str) -> None:
    if not np.isfinite(x).all():
        raise Breakdown(f"the {what} direction is not finite")


def _solve(
    newton: Newton,
    factor: RiccatiFactor,
    rhs: FloatArray,
    cg_counts: list[int],
    iterate: tuple[FloatArray, FloatArray, FloatArray],
    x: FloatArray | None = None,
) -> FloatArray:
    """``S^{-1} rhs`` by the Riccati solve (or ``x``, already solved), refined by PCG on the true ``S``."""
    if x is None:
        x = factor.solve(rhs)
    if newton.cg_max_iter == 0:
        cg_counts.append(0)
        return x
    stages, rows = newton.stages, newton.rows
    n, m = x.shape
    u, z_l, z_h = iterate
    s_l, s_h = rows.slacks(u)
    with np.errstate(divide="ignore", invalid="ignore"):
        sig = np.where(rows.active, z_l / s_l + z_h / s_h, 0.0)
    zero = np.zeros_like(stages.p0)

    def S(v: FloatArray) -> FloatArray:
        v = v.reshape(n, m)
        out = np.empty((n, m))
        for p, op in enumerate(stages.pairs):
            out[:, 2 * p : 2 * p + 2] = np.asarray(
                op.H.matvec(np.ascontiguousarray(v[:, 2 * p : 2 * p + 2]).reshape(-1))
            ).reshape(n, 2)
        rows.adjoint_add(sig * rows.values(v, zero), None, out)
        if newton.pose is not None:  # the matrix the factor is of: with the inertia correction
            newton.pose.add_hessian(v, out, newton.inertia.delta)
        return out.reshape(-1)

    def precondition(r: FloatArray) -> FloatArray:
        return factor.solve(r.reshape(n, m)).reshape(-1)

    count = [0]

    def callback(_: Any) -> None:
        count[0] += 1

    size = n * m
    S_op = LinearOperator((size, size), matvec=S, dtype=np.float64)
    P_op = LinearOperator((size, size), matvec=precondition, dtype=np.float64)
    refined, _info = cg(
        S_op,
        rhs.reshape(-1),
        x0=x.reshape(-1),
        rtol=newton.cg_rtol,
        maxiter=newton.cg_max_iter,
        M=P_op,
        callback=callback,
    )
    cg_counts.append(count[0])
    return np.asarray(refined).reshape(n, m)
