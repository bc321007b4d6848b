r"""``paper-cg``: the CG algorithm of Cho et al., Sec. 3.1, steps 1-8, on the FFT operators of Sec. 3.2.

The problem is the operator form (Eq. 17 with the products of Sec. 3.2):

.. math::
    \min_u q(u) = \tfrac12 u^T H u + c^T u \quad\text{s.t.}\quad F u \le \tilde g,

with ``H = 2 (K^T Q_e K + R_s)`` applied by FFT products and ``F`` by running
sums (:mod:`qpwash.forms.operator`). The steps are run as written:

1. ``i = 0``, ``u(0) = 0``; ``zeta`` and ``tau`` (below).
2. ``g(0) = grad q(u(0)) = H u(0) + c``; stop if ``||g(0)|| <= zeta`` (``u = 0``
   meets every limit, so the limit test of step 5 holds there too);
   ``d(0) = -g(0)``.
3. ``alpha = -g(i)^T d(i) / d(i)^T H d(i)``.
4. ``u(i+1) = u(i) + alpha d(i)``.
5. ``g(i+1) = grad q(u(i+1))``, recomputed as ``H u(i+1) + c`` (the paper's
   wording, not the CG recurrence ``g + alpha H d``); stop if
   ``||g(i+1)|| <= zeta`` and ``||F u(i+1) - g~|| <= tau``.
6. ``beta = g(i+1)^T H d(i) / d(i)^T H d(i)`` (``H d(i)`` of step 3, reused).
7. ``d(i+1) = -g(i+1) + beta d(i)``.
8. ``i = i + 1``, go to step 3.

Each iteration costs two products with ``H`` (``H d`` in step 3, ``H u`` in
step 5) and one with ``F``; with the one of step 2 a run of ``k`` iterations
makes ``1 + 2k`` products with ``H`` (one more if it stops at a breakdown in
step 3). This is plain conjugate gradients on ``H u = -c``: nothing in
steps 3-7 looks at ``F``, so the limits enter only through the stopping test.

Reading of the stopping rule
----------------------------
The paper gives neither ``zeta`` nor ``tau`` nor the norms. The literal
``||F u - g~||`` is the norm of the slack, which is large at any point that
keeps away from most limits (at ``u = 0`` it is ``||g~||``) and so essentially
never becomes small; it is read here as the norm of the limit excess
``max(F u - g~, 0)``, the only reading under which the test can hold. The
tolerances come from the accuracy profile's ``eps``:

* gradient test ``||g||_inf <= zeta = eps max(1, ||c||_inf)`` (relative, as in
  :mod:`.fftcg`: an FFT product with ``H`` carries a rounding error of about
  ``1e-16 ||H|| ||u||``);
* limit test ``max_j max(F u - g~, 0)_j / g~_j <= tau = eps`` (the largest
  excess relative to its limit; rows with an infinite limit never exceed).

The gradient test bounds the cost only loosely: at a point with gradient
``g`` the unconstrained cost exceeds its minimum by
``1/2 g^T H^{-1} g <= ||g||_2^2 / (4 min R_s)``, and ``R_s`` is small (1e-4 in
the paper's weights). Measured on unlimited random rides (N = 401 and 1001),
the cost gap to PIQP at ``high`` was 2e-6 to 7e-3 at ``eps = 1e-6`` and below
3e-11 at ``eps = 1e-9``.

Outcomes (native status)
------------------------
``optimal``
    Both tests hold (the backend's own claim; qpwash's judge re-checks it).
``converged, limits violated``
    The gradient test holds but the limit test does not: CG has reached the
    unconstrained minimiser of ``q``, where the gradient is at rounding
    level and further steps cannot reduce the excess (steps 3-7 do not look
    at ``F``), so the run stops instead of idling to ``max_iter``. This is
    the expected outcome wherever a limit binds.
``breakdown``
    ``d^T H d <= 0`` in step 3 before the gradient test holds (rounding; no
    NaN is produced, the last iterate is returned).
``max_iter``, ``time_limit``
    At those limits, with the last iterate.

No multipliers are produced (the method has none), so a judge finds no dual
residual or duality gap to check.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["NATIVE_STATUSES", "PaperCGResult", "PaperCGSettings", "limit_excess", "paper_cg"]

FloatArray = NDArray[np.float64]

NATIVE_STATUSES = ("optimal", "converged, limits violated", "breakdown", "max_iter", "time_limit")
"""Every native status :func:`paper_cg` returns."""

MAX_ITER_FACTOR = 20
"""Default ``max_iter`` is this many times the number of variables (exact CG needs at most one times)."""


@dataclass(frozen=True)
class PaperCGSettings:
    """Settings of :func:`paper_cg` (keyword-only in use).

    Parameters
    ----------
    eps
        Accuracy: ``zeta = eps max(1, ||c||_inf)`` for the gradient test and
        ``tau = eps`` for the largest limit excess relative to its limit.
    max_iter
        Maximum number of CG iterations (steps 3-8); ``None`` means
        :data:`MAX_ITER_FACTOR` times the number of variables, generous on
        purpose: the time limit is the real cap.
    time_limit_s
        Wall-clock limit [s], checked once an iteration.
    """

    eps: float = 1e-6
    max_iter: int | None = None
    time_limit_s: float = math.inf

    def __post_init__(self) -> None:
        if not (0 < self.eps < 1):
            raise ValueError(f"eps must be in (0, 1), got {self.eps}")
        if self.max_iter is not None and self.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1 or None, got {self.max_iter}")
        if not self.time_limit_s > 0:
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s}")

    def iteration_limit(self, n_var: int) -> int:
        """The iteration limit of a run on ``n_var`` variables: ``max_iter``, or its default."""
        return self.max_iter if self.max_iter is not None else MAX_ITER_FACTOR * n_var


@dataclass
class PaperCGResult:
    """What :func:`paper_cg` returns.

    Attributes
    ----------
    x
        Last iterate ``u(i)``.
    status
        One of :data:`NATIVE_STATUSES`.
    iterations
        CG iterations run (steps 3-8; 0 if step 2 stops).
    h_products, f_products
        Products with ``H`` and with ``F`` made.
    grad_norm, zeta
        ``||H u + c||_inf`` at ``x`` and the gradient tolerance.
    excess_rel, tau
        Largest limit excess relative to its limit at ``x`` and its tolerance.
    setup_time_s, solve_time_s
        Time to set up (tolerances, ``g~``) and to iterate [s].
    """

    x: FloatArray
    status: str
    iterations: int
    h_products: int
    f_products: int
    grad_norm: float
    zeta: float
    excess_rel: float
    tau: float
    setup_time_s: float
    solve_time_s: float
    history: list[tuple[int, float, float]] = field(default_factory=list)

    @property
    def message(self) -> str:
        """One line with the counts and the final tests (kept in the results table)."""
        return (
            f"{self.iterations} iterations, {self.h_products} H products, {self.f_products} F products; "
            f"||g||_inf = {self.grad_norm:.3e} (zeta {self.zeta:.1e}), "
            f"largest relative limit excess {self.excess_rel:.3e} (tau {self.tau:.1e})"
        )


def _excess_scales(g: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(g0, w)`` with ``(Fu - g0) w`` the excess over ``g~`` relative to it (0 where infinite)."""
    finite = np.isfinite(g)
    w = np.where(finite & (g > 0), 1.0 / np.where(finite & (g > 0), g, 1.0), 1.0)
    w[~finite] = 0.0
    return np.where(finite, g, 0.0), w


def _max_excess(Fu: FloatArray, g0: FloatArray, w: FloatArray) -> float:
    r = Fu - g0
    r *= w
    return max(float(np.max(r, initial=0.0)), 0.0)


def limit_excess(Fu: FloatArray, g: FloatArray) -> float:
    r"""Largest limit excess relative to its limit, ``max_j max(Fu - g~, 0)_j / g~_j``.

    Rows with an infinite limit contribute 0; a zero limit (not produced by a
    validated simulator) is taken as absolute.
    """
    return _max_excess(np.asarray(Fu, dtype=float), *_excess_scales(np.asarray(g, dtype=float)))


def paper_cg(op: Any, settings: PaperCGSettings | None = None, *, record_every: int = 0) -> PaperCGResult:
    r"""Run steps 1-8 of Cho et al., Sec. 3.1, on the operator form ``op``.

    Parameters
    ----------
    op
        A :class:`~qpwash.forms.OperatorQP` (``op.H.matvec``, ``op.c``,
        ``op.F.matvec``, ``op.g``).
    settings
        Tolerance, iteration and time limits (:class:`PaperCGSettings`).
    record_every
        If > 0, ``(i, ||g||_inf, excess_rel)`` is appended to
        ``history`` every ``record_every`` iterations (diagnostics).

    Returns
    -------
    PaperCGResult
        The last iterate, the native status (see the module docstring) and
        the counts. Never raises on a breakdown and never returns NaN from one.
    """
    settings = settings or PaperCGSettings()
    t0 = time.perf_counter()
    c = np.asarray(op.c, dtype=float)
    g0, w = _excess_scales(np.asarray(op.g, dtype=float))
    n_var = int(c.size)
    max_iter = settings.iteration_limit(n_var)
    zeta = settings.eps * max(1.0, float(np.max(np.abs(c), initial=0.0)))
    tau = settings.eps
    counts = {"H": 0, "F": 0}

    def H(v: FloatArray) -> FloatArray:
        counts["H"] += 1
        return np.asarray(op.H.matvec(v), dtype=float)

    def excess(v: FloatArray) -> float:
        counts["F"] += 1
        return _max_excess(np.asarray(op.F.matvec(v), dtype=float), g0, w)

    # Step 1.
    u = np.zeros(n_var)
    t1 = time.perf_counter()
    deadline = t1 + settings.time_limit_s
    # Step 2 (u(0) = 0 meets every limit: the limit test holds there).
    g = H(u) + c
    grad_norm = float(np.max(np.abs(g), initial=0.0))
    exc = 0.0
    history: list[tuple[int, float, float]] = []
    i = 0
    status = "max_iter"
    if grad_norm <= zeta:
        status = "optimal"
    else:
        d = -g
        while True:
            # Step 3.
            Hd = H(d)
            dHd = float(d @ Hd)
            if not dHd > 0.0:
                status = "breakdown"
                break
            alpha = -float(g @ d) / dHd
            # Step 4.
            u += alpha * d
            # Step 5.
            g = H(u) + c
            i += 1
            grad_norm = float(np.max(np.abs(g), initial=0.0))
            exc = excess(u)
            if record_every > 0 and i % record_every == 0:
                history.append((i, grad_norm, exc))
            if grad_norm <= zeta:
                status = "optimal" if exc <= tau else "converged, limits violated"
                break
            if i >= max_iter:
                status = "max_iter"
                break
            if time.perf_counter() > deadline:
                status = "time_limit"
                break
            # Steps 6-7 (step 8 is the loop).
            beta = float(g @ Hd) / dHd
            d *= beta
            d -= g
    t2 = time.perf_counter()
    return PaperCGResult(
        x=u,
        status=status,
        iterations=i,
        h_products=counts["H"],
        f_products=counts["F"],
        grad_norm=grad_norm,
        zeta=zeta,
        excess_rel=exc,
        tau=tau,
        setup_time_s=t1 - t0,
        solve_time_s=t2 - t1,
        history=history,
    )
