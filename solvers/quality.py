"""Solution quality recomputed from the problem data, never from a backend's word.

For ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b, lb <= x <= ub`` and
multipliers ``(y, z, z_box)`` (qpsolvers' sign convention), as in qpbenchmark:

.. math::
    r_p &= \\max(\\|Ax - b\\|_\\infty, [Gx - h]^+, [lb - x]^+, [x - ub]^+) \\\\
    r_d &= \\|Px + q + A^T y + G^T z + z_{box}\\|_\\infty \\\\
    r_g &= |x^T P x + q^T x + b^T y + h^T z + lb^T z_{box}^- + ub^T z_{box}^+|

Infinite bounds contribute nothing when their multiplier is zero; a nonzero
multiplier on an infinite bound makes the gap infinite. Without multipliers
the dual residual and the gap are ``inf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Residuals", "StandardQP", "residuals", "standard_form"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class StandardQP:
    """A QP in qpsolvers' standard form; ``P``, ``G``, ``A`` support ``@`` and ``.T @``."""

    P: Any
    q: FloatArray
    G: Any = None
    h: FloatArray | None = None
    A: Any = None
    b: FloatArray | None = None
    lb: FloatArray | None = None
    ub: FloatArray | None = None


@dataclass(frozen=True)
class Residuals:
    """Primal residual, dual residual and duality gap (absolute, QP units)."""

    primal: float
    dual: float
    gap: float

    def as_dict(self) -> dict[str, float]:
        """Return ``{primal_residual, dual_residual, duality_gap}``."""
        return {"primal_residual": self.primal, "dual_residual": self.dual, "duality_gap": self.gap}


def _dot_bound(bound: FloatArray, mult: FloatArray) -> float:
    active = mult != 0
    if np.any(~np.isfinite(bound[active])):
        return math.inf
    return float(bound[active] @ mult[active])


def residuals(
    qp: StandardQP,
    x: FloatArray,
    y: FloatArray | None = None,
    z: FloatArray | None = None,
    z_box: FloatArray | None = None,
) -> Residuals:
    """Compute :class:`Residuals` of ``(x, y, z, z_box)`` on ``qp``."""
    x = np.asarray(x, dtype=float)
    primal = 0.0
    if qp.A is not None and qp.b is not None:
        primal = max(primal, float(np.max(np.abs(qp.A @ x - qp.b), initial=0.0)))
    if qp.G is not None and qp.h is not None:
        primal = max(primal, float(np.max(qp.G @ x - qp.h, initial=0.0)))
    if qp.lb is not None:
        primal = max(primal, float(np.max(qp.lb - x, initial=0.0)))
    if qp.ub is not None:
        primal = max(primal, float(np.max(x - qp.ub, initial=0.0)))

    needs_y = qp.A is not None
    needs_z = qp.G is not None
    needs_box = qp.lb is not None or qp.ub is not None
    if (needs_y and y is None) or (needs_z and z is None) or (needs_box and z_box is None):
        return Residuals(primal, math.inf, math.inf)

    Px = qp.P @ x
    stationarity = Px + qp.q
    gap = float(x @ Px + qp.q @ x)
    if needs_y:
        assert y is not None and qp.b is not None
        stationarity = stationarity + qp.A.T @ y
        gap += float(qp.b @ y)
    if needs_z:
        assert z is not None and qp.h is not None
        stationarity = stationarity + qp.G.T @ z
        gap += _dot_bound(qp.h, z)
    if needs_box:
        assert z_box is not None
        stationarity = stationarity + z_box
        lower = np.minimum(z_box, 0.0)
        upper = np.maximum(z_box, 0.0)
        if qp.lb is not None:
            gap += _dot_bound(qp.lb, lower)
        elif np.any(lower):
            gap = math.inf
        if qp.ub is not None:
            gap += _dot_bound(qp.ub, upper)
        elif np.any(upper):
            gap = math.inf
    dual = float(np.max(np.abs(stationarity), initial=0.0))
    return Residuals(primal, dual, abs(gap))


def standard_form(form: Any) -> StandardQP:
    """The standard-form view of a qpwash QP form (condensed, lifted or operator)."""
    kind = form.form
    if kind == "condensed":
        return StandardQP(P=form.H, q=form.c, G=form.G, h=form.h, lb=form.lb, ub=form.ub)
    if kind == "lifted":
        return StandardQP(P=form.P, q=form.q, A=form.A, b=form.b, lb=form.lb, ub=form.ub)
    if kind == "operator":
        n2 = form.n_var
        return StandardQP(
            P=form.H,
            q=form.c,
            G=_RowsOperator(form.F, 2 * n2),
            h=form.g[2 * n2 :],
            lb=form.lb,
            ub=form.ub,
        )
    raise ValueError(f"unknown form {kind!r}")


class _RowsOperator:
    """The rows ``start:`` of a LinearOperator, with ``@`` and ``.T @``."""

    def __init__(self, op: Any, start: int) -> None:
        self.op = op
        self.start = start
        self.shape = (op.shape[0] - start, op.shape[1])

    def __matmul__(self, x: FloatArray) -> FloatArray:
        return np.asarray(self.op.matvec(x))[self.start :]

    @property
    def T(self) -> _RowsTranspose:
        return _RowsTranspose(self)


class _RowsTranspose:
    def __init__(self, rows: _RowsOperator) -> None:
        self.rows = rows

    def __matmul__(self, z: FloatArray) -> FloatArray:
        full = np.zeros(self.rows.op.shape[0])
        full[self.rows.start :] = z
        return np.asarray(self.rows.op.rmatvec(full))
