"""Solution quality recomputed from the problem data, never from a backend's word.

For ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b, lb <= x <= ub`` and
multipliers ``(y, z, z_box)`` (qpsolvers' sign convention), as in qpbenchmark:

.. math::
    r_p &= \\max(\\|Ax - b\\|_\\infty, [Gx - h]^+, [lb - x]^+, [x - ub]^+) \\\\
    r_d &= \\|Px + q + A^T y + G^T z + z_{box}\\|_\\infty \\\\
    r_g &= |x^T P x + q^T x + b^T y + h^T z + lb^T z_{box}^- + ub^T z_{box}^+|

Infinite bounds are ignored, with their multipliers, as qpsolvers does (a
backend may leave a multiplier of 1e-18 on a bound that does not exist).
Without multipliers the dual residual and the gap are ``inf``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .coupled_rows import RowsWithCoupling

__all__ = ["Residuals", "StandardQP", "residuals", "standard_form"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class StandardQP:
    """A QP in qpsolvers' standard form; ``P``, ``G``, ``A`` support ``@`` and ``.T @``.

    ``h``, ``lb`` and ``ub`` are arrays or functions that build them (the
    operator form's, built only when :func:`residuals` reads them).
    """

    P: Any
    q: FloatArray
    G: Any = None
    h: FloatArray | Callable[[], FloatArray] | None = None
    A: Any = None
    b: FloatArray | None = None
    lb: FloatArray | Callable[[], FloatArray] | None = None
    ub: FloatArray | Callable[[], FloatArray] | None = None

    def array(self, name: str) -> FloatArray | None:
        """``h``, ``lb`` or ``ub`` as an array (built now if it was given lazily)."""
        value = getattr(self, name)
        return value() if callable(value) else value


@dataclass(frozen=True)
class Residuals:
    """Primal residual, dual residual and duality gap (absolute, QP units)."""

    primal: float
    dual: float
    gap: float

    def as_dict(self) -> dict[str, float]:
        """Return ``{primal_residual, dual_residual, duality_gap}``."""
        return {"primal_residual": self.primal, "dual_residual": self.dual, "duality_gap": self.gap}


_CHUNK = 1 << 16


def _dot_bound(bound: FloatArray, mult: FloatArray) -> float:
    """``bound @ mult`` over the finite bounds (infinite ones ignored, as qpsolvers does), in chunks."""
    total = 0.0
    for start in range(0, mult.size, _CHUNK):
        m = mult[start : start + _CHUNK]
        b = bound[start : start + _CHUNK]
        finite = np.isfinite(b)
        total += float(b[finite] @ m[finite])
    return total


def residuals(
    qp: StandardQP,
    x: FloatArray,
    y: FloatArray | None = None,
    z: FloatArray | None = None,
    z_box: FloatArray | None = None,
) -> Residuals:
    """Compute :class:`Residuals` of ``(x, y, z, z_box)`` on ``qp``.

    The dual residual is formed first and freed before the limit rows ``h``
    are read (``h`` may be given lazily, see :class:`StandardQP`): at
    N = 1e6 every temporary is megabytes.
    """
    x = np.asarray(x, dtype=float)
    needs_y = qp.A is not None
    needs_z = qp.G is not None
    needs_box = qp.lb is not None or qp.ub is not None
    missing = (needs_y and y is None) or (needs_z and z is None) or (needs_box and z_box is None)
    dual = gap = math.inf
    if not missing:
        stationarity = np.asarray(qp.P @ x, dtype=float)
        gap = float(x @ stationarity + qp.q @ x)
        stationarity += qp.q
        if needs_y:
            assert y is not None and qp.b is not None
            stationarity += qp.A.T @ y
            gap += float(qp.b @ y)
        if needs_z:
            assert z is not None
            stationarity += qp.G.T @ z
        if needs_box:
            assert z_box is not None
            stationarity += z_box
        dual = float(np.max(np.abs(stationarity), initial=0.0))
        del stationarity
        if needs_box:
            assert z_box is not None
            gap += _box_gap(qp, z_box)

    primal = 0.0
    if qp.A is not None and qp.b is not None:
        primal = max(primal, float(np.max(np.abs(qp.A @ x - qp.b), initial=0.0)))
    if qp.G is not None and qp.h is not None:
        # Block by block where G offers it (the operator form: 6n rows, 96 bytes per sample at once).
        blocks = qp.G.blocks(x) if hasattr(qp.G, "blocks") else [(0, qp.G @ x, qp.h)]
        for start, gx, h in blocks:
            gx = np.asarray(gx, dtype=float)
            h = _value(h)
            primal = max(primal, float(np.max(np.subtract(gx, h), initial=0.0)))
            if not missing:
                assert z is not None
                gap += _dot_bound(h, z[start : start + gx.size])
            del gx, h
    if qp.lb is not None:
        primal = max(primal, float(np.max(_value(qp.lb) - x, initial=0.0)))
    if qp.ub is not None:
        primal = max(primal, float(np.max(x - _value(qp.ub), initial=0.0)))
    return Residuals(primal, dual, abs(gap))


def _value(v: FloatArray | Callable[[], FloatArray]) -> FloatArray:
    return v() if callable(v) else v


def _box_gap(qp: StandardQP, z_box: FloatArray) -> float:
    """``lb' z_box^- + ub' z_box^+`` over the finite bounds (a missing bound contributes nothing)."""
    gap = 0.0
    if qp.lb is not None:
        gap += _dot_bound(_value(qp.lb), np.minimum(z_box, 0.0))
    if qp.ub is not None:
        gap += _dot_bound(_value(qp.ub), np.maximum(z_box, 0.0))
    return gap


def standard_form(form: Any) -> StandardQP:
    """The standard-form view of a qpwash QP form (condensed, lifted or operator).

    A six-DOF operator form (:class:`qpwash.forms.stacked.StackedQP`) is the
    block-diagonal union of its pairs' views.
    """
    kind = form.form
    if kind == "operator" and getattr(form, "parts", None) is not None:
        view = _stacked(form.parts)
        rows = getattr(form, "coupling_operator", None)  # coupled workspace rows: [G; C; -C]
        if rows is None:
            return view
        pair_h = view.h
        assert callable(pair_h)
        shift = rows.offset()  # a window's start: the rows' part the variables do not move
        lo = np.ascontiguousarray((rows.lo - shift).T).reshape(-1)
        hi = np.ascontiguousarray((rows.hi - shift).T).reshape(-1)
        view = replace(view, G=RowsWithCoupling(view.G, rows), h=lambda: np.concatenate([pair_h(), hi, -lo]))
        weight = form.problem.pose_weight
        if weight is None:
            return view
        hess, linear = rows.pose_weight_terms(weight)  # the QP's pose weight (a sequential QP's)
        return replace(view, P=_Sum(view.P, hess), q=view.q + linear)
    if kind == "condensed":
        return StandardQP(
            P=form.H,
            q=form.c,
            G=form.G,
            h=form.h,
            A=getattr(form, "A_eq", None),  # a window's terminal condition v_n = 0
            b=getattr(form, "b_eq", None),
            lb=form.lb,
            ub=form.ub,
        )
    if kind == "lifted":
        G = getattr(form, "G", None)  # a window's terminal rows (and a six-DOF form's coupled rows)
        return StandardQP(
            P=form.P, q=form.q, G=G, h=getattr(form, "h", None), A=form.A, b=form.b, lb=form.lb, ub=form.ub
        )
    if kind == "operator":
        return StandardQP(
            P=form.H,
            q=form.c,
            G=_OperatorRows(form),
            h=partial(_operator_h, form),
            A=getattr(form, "A_eq", None),
            b=getattr(form, "b_eq", None),
            lb=lambda: form.lb,
            ub=lambda: form.ub,
        )
    raise ValueError(f"unknown form {kind!r}")


class _Sum:
    """``P_1 + P_2`` of two symmetric operators that support ``@``."""

    def __init__(self, first: Any, second: Any) -> None:
        self.first, self.second = first, second
        self.shape = first.shape

    def __matmul__(self, x: FloatArray) -> FloatArray:
        return np.asarray(self.first @ x, dtype=float) + np.asarray(self.second @ x, dtype=float)

    @property
    def T(self) -> _Sum:
        """Itself (symmetric)."""
        return self


class _BlockDiagonal:
    """A block-diagonal operator of blocks that support ``@`` and ``.T @`` (the pairs of a six-DOF QP)."""

    def __init__(self, blocks: list[Any]) -> None:
        self.parts = blocks
        self.shape = (sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks))

    def _apply(self, x: FloatArray, transpose: bool) -> FloatArray:
        x = np.asarray(x, dtype=float)
        out, start = [], 0
        for block in self.parts:
            width = block.shape[0] if transpose else block.shape[1]
            piece = x[start : start + width]
            out.append(np.asarray(block.T @ piece if transpose else block @ piece, dtype=float))
            start += width
        return np.concatenate(out)

    def __matmul__(self, x: FloatArray) -> FloatArray:
        return self._apply(x, False)

    @property
    def T(self) -> Any:
        outer = self

        class _Transpose:
            shape = (outer.shape[1], outer.shape[0])

            def __matmul__(self, y: FloatArray) -> FloatArray:
                return outer._apply(y, True)

        return _Transpose()


def _stacked(parts: tuple[Any, ...]) -> StandardQP:
    views = [standard_form(p) for p in parts]

    def joined(name: str) -> Callable[[], FloatArray]:
        return lambda: np.concatenate([np.asarray(v.array(name), dtype=float) for v in views])

    equalities = [v for v in views if v.A is not None]  # windows with a terminal condition: v = 0
    return StandardQP(
        P=_BlockDiagonal([v.P for v in views]),
        q=np.concatenate([v.q for v in views]),
        G=_BlockDiagonal([v.G for v in views]),
        h=joined("h"),
        A=_BlockDiagonal([v.A for v in views]) if len(equalities) == len(views) else None,
        b=np.concatenate([np.asarray(v.b, dtype=float) for v in views])
        if len(equalities) == len(views)
        else None,
        lb=joined("lb"),
        ub=joined("ub"),
    )


def _operator_h(form: Any) -> FloatArray:
    """The limits of the rows ``G = [M; -M; L N; -L N]``: ``g[4n:]`` of Eq. 15.

    A window's (a platform state ``p0`` or a terminal condition) are the
    form's own :meth:`~qpwash.forms.operator.OperatorQP.h_rows`.
    """
    if not getattr(form, "at_rest", True):
        return np.asarray(form.h_rows())
    n, lim = form.n_samples, form.lim
    h = np.empty(6 * n)
    h[: 4 * n].reshape(2 * n, 2)[:] = lim[[2, 3]]
    h[4 * n :] = lim[4]
    return h


class _OperatorRows:
    """``G = [M; -M; L N; -L N]``, the rows ``4n:`` of the operator form's ``F`` (Eq. 15).

    Applied directly from ``M`` and ``L`` (not through ``F``, whose products
    carry the 4n box rows too): the same numbers with less memory. A window
    with a terminal condition has 4 more rows: ``theta`` and ``d`` after the
    last input (upper, lower, upper, lower).
    """

    def __init__(self, form: Any) -> None:
        self.form = form
        n = form.n_samples
        self.terminal = bool(getattr(form, "terminal", False))
        self.shape = (6 * n + (4 if self.terminal else 0), 2 * n)

    def __matmul__(self, x: FloatArray) -> FloatArray:
        form, n = self.form, self.form.n_samples
        out = np.empty(self.shape[0])
        if self.terminal:
            rows = form.terminal_rows()
            end = rows[[0, 2]] @ np.asarray(x, dtype=float)
            out[6 * n :] = [end[0], -end[0], end[1], -end[1]]
        mx = np.asarray(form.M.matvec(x))
        out[: 2 * n] = mx
        np.negative(mx, out=out[2 * n : 4 * n])
        del mx
        out[4 * n : 5 * n] = form.L.matvec(np.ascontiguousarray(np.asarray(x)[1::2]))
        np.negative(out[4 * n : 5 * n], out=out[5 * n : 6 * n])
        return out

    def blocks(self, x: FloatArray) -> Iterator[tuple[int, FloatArray, FloatArray]]:
        """``(start, (G x)[start:stop], h[start:stop])`` block by block (``M``, ``-M``, ``L``, ``-L`` rows).

        The same numbers as ``G @ x`` and ``h``, with one block of each alive at a time.
        """
        form, n = self.form, self.form.n_samples
        if not getattr(form, "at_rest", True):  # a window: its shifted limits and terminal rows, whole
            yield 0, self @ x, np.asarray(form.h_rows())
            return
        lim = form.lim
        mx = np.asarray(form.M.matvec(x), dtype=float)
        h = np.empty(2 * n)
        h.reshape(n, 2)[:] = lim[[2, 3]]
        yield 0, mx, h
        np.negative(mx, out=mx)
        yield 2 * n, mx, h
        del mx, h
        lx = np.asarray(form.L.matvec(np.ascontiguousarray(np.asarray(x)[1::2])), dtype=float)
        h = np.full(n, lim[4])
        yield 4 * n, lx, h
        np.negative(lx, out=lx)
        yield 5 * n, lx, h

    @property
    def T(self) -> _OperatorRowsTranspose:
        return _OperatorRowsTranspose(self)


class _OperatorRowsTranspose:
    def __init__(self, rows: _OperatorRows) -> None:
        self.rows = rows

    def __matmul__(self, z: FloatArray) -> FloatArray:
        """``G^T z`` as ``M^T`` and ``L^T`` give it, the reversed sums in place (one temporary at a time)."""
        n, dt = self.rows.form.n_samples, float(self.rows.form.dt)
        z = np.asarray(z, dtype=float)
        out = z[: 2 * n] - z[2 * n : 4 * n]
        _rcumsum_strict_inplace(out.reshape(n, 2))
        out *= dt  # M^T y = dt rcumsum(y)
        w = z[4 * n : 5 * n] - z[5 * n : 6 * n]
        _rcumsum_strict_inplace(w)  # L^T y = dt rcumsum(dt w) + dt^2/2 w, w = rcumsum(y)
        t = dt * w
        _rcumsum_strict_inplace(t)
        t *= dt
        w *= 0.5 * dt**2
        t += w
        del w
        out[1::2] += t
        if self.rows.terminal:
            rows = self.rows.form.terminal_rows()
            out += (z[6 * n] - z[6 * n + 1]) * rows[0] + (z[6 * n + 2] - z[6 * n + 3]) * rows[2]
        return out


def _rcumsum_strict_inplace(y: FloatArray) -> None:
    """``y(j) <- sum_{k>j} y(k)`` along axis 0, in place (the operator form's reversed strict sums)."""
    if y.shape[0] < 2:
        y[:] = 0.0
        return
    tail = y[:0:-1]
    np.cumsum(tail, axis=0, out=tail)
    y[:-1] = y[1:]
    y[-1] = 0.0
