r"""The rows of a stage structure at an iterate: slacks, multipliers, rounding floors, barrier weights.

:class:`Rows` binds the compiled sweeps of a structure's row pattern
(:mod:`.gen_rows`) to its data (limits, coupled rows, start). The multipliers
``z_l``, ``z_h`` of every row are arrays of shape ``(n + terminal, rows)``
(entries of rows that do not exist stay 0); slacks are never stored: every
sweep recomputes them from the iterate, so every iterate is strictly inside
every row and no projection or tightening is needed.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qpwash.exact import prepare as exact_prepare
from qpwash.exact import shaped_step

from . import gen_rows
from .gen_rows import MODE_RHS
from .riccati import Weights
from .structure import Stages

__all__ = ["Rows", "floor_at", "prepare"]

FloatArray = NDArray[np.float64]

_NO_G = np.zeros((1, 2))
_NO_OUT = np.zeros((1, 1))
_FLOOR_FACTOR = 16.0
"""Safety factor on a row's rounding level for the lowest slack the centring aims at."""
_KEEP_BOUNDS = 100_000
"""The most stages whose bounds :meth:`Rows._bounds` keeps (windows; not whole rides)."""
_KAPPA = 100.0
"""A window's multipliers are kept at ``s z >= mu / kappa`` after each step (:meth:`Rows.safeguard`)."""


class Rows:
    """The rows of ``stages`` (see the module docstring).

    Attributes
    ----------
    floor
        The rounding level of each column's slacks (:meth:`set_floor`).
    n_rows
        The number of constrained rows.
    """

    def __init__(self, stages: Stages) -> None:
        self.stages = stages
        self.k = gen_rows.kernels(stages.rows)
        self.dt, self.n = stages.dt, stages.n
        self.n_pair_rows = len(stages.columns)
        self.span, self.cols = stages.column_table()
        self.table = (self.span, self.cols)
        self.n_cols = self.n_pair_rows + stages.n_coupled
        self.n_rows = stages.n_rows
        self.n_other = sum(1 for _, q in stages.columns if q >= 2) + stages.n_coupled
        self.lim, self.F, self.lo, self.hi, self.p0 = stages.lim, stages.F, stages.lo, stages.hi, stages.p0
        self.bounds = stages.bounds  # what the kernels take: the limits, graded along a window
        self.floor = np.zeros(self.n_cols)
        # Rounding gains (how far rounding a step moves a row, in spacings of its input column:
        # :meth:`step_to`) and the input column each row's rounding comes from.
        dt = self.dt
        gains = (1.0, 1.0, dt, dt, 2.0 * dt * dt)  # the shaped rounding (step_to): independent of N
        self._gain = np.zeros((self.n_cols, stages.m))
        for c, (p, q) in enumerate(stages.columns):
            self._gain[c, 2 * p + (0 if q in (0, 2) else 1)] = gains[q]
        scale = np.zeros(self.n_cols)
        scale[: self.n_pair_rows] = self.lim
        if stages.n_coupled:
            F_max = np.max(np.abs(self.F), axis=0)  # (m_c, 6)
            for j, p, q, _ in stages.rows.pose:
                self._gain[self.n_pair_rows :, 2 * p + (0 if q == 2 else 1)] += F_max[:, j] * gains[q]
            scale[self.n_pair_rows :] = np.max(np.maximum(np.abs(self.lo), np.abs(self.hi)), axis=0)
        self._spacing = np.spacing(scale)
        self._inputs = [(2 * p + q, c) for c, (p, q) in enumerate(stages.columns) if q < 2]
        # The largest double strictly inside each limited input's widest limit (the step's clip).
        self._inner_cols = np.full(stages.m, np.inf)
        for col, c in self._inputs:
            self._inner_cols[col] = float(np.nextafter(np.max(self.bounds[:, c]), 0.0))
        self.shape = (self.n + int(stages.terminal), self.n_cols)
        """The shape of the multiplier arrays: ``(n + terminal, columns)``."""

    @functools.cached_property
    def active(self) -> NDArray[np.bool_]:
        """Which entries of the multiplier arrays are rows (built when first needed: windows, starts)."""
        n, T = self.n, int(self.stages.terminal)
        act = np.zeros((n + T, self.n_cols), dtype=bool)
        for c, (_, q) in enumerate(self.stages.columns):
            act[0 if q < 2 else 1 : n, c] = True
            if T and q in (2, 4):
                act[n, c] = True
        act[1:, self.n_pair_rows :] = True
        return act

    def zeros(self) -> FloatArray:
        """A multiplier array of the rows' shape, zeros."""
        return np.zeros(self.shape)

    # ------------------------------------------------------------------ at an iterate
    def merit(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray) -> tuple[float, float]:
        """``(s^T z, min s)`` over every row at ``u``."""
        return self.k.merit(u, self.dt, self.p0, *self.table, z_l, z_h, self.bounds, self.F, self.lo, self.hi)

    def values(self, u: FloatArray, p0: FloatArray | None = None) -> FloatArray:
        """Every row's value at ``u`` (n + terminal, columns); ``p0`` zeros for a direction."""
        out = np.empty(self.shape)
        self.k.values(
            np.ascontiguousarray(u), self.dt, self.p0 if p0 is None else p0, *self.table, self.F, out
        )
        return out

    def slacks(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Lower and upper slacks ``y - lo``, ``hi - y`` of every entry (rows or not) at ``u``."""
        y = self.values(u)
        lo, hi = self._bounds()
        return y - lo, hi - y

    def _bounds(self) -> tuple[FloatArray, FloatArray]:
        """Every entry's lower and upper bound (n + terminal, columns), read only.

        Kept for a structure of at most :data:`_KEEP_BOUNDS` stages (a window's safeguard reads
        them after every step); built afresh for a longer one (a whole ride: two arrays the size
        of the multipliers are not kept alive).
        """
        if self.shape[0] <= _KEEP_BOUNDS:
            return self._bound_arrays
        return self._build_bounds()

    @functools.cached_property
    def _bound_arrays(self) -> tuple[FloatArray, FloatArray]:
        return self._build_bounds()

    def _build_bounds(self) -> tuple[FloatArray, FloatArray]:
        rows = self.shape[0]
        lo = np.empty(self.shape)
        hi = np.empty(self.shape)
        lo[:, : self.n_pair_rows] = -self.bounds
        hi[:, : self.n_pair_rows] = self.bounds
        if self.stages.n_coupled:
            lo[:, self.n_pair_rows :] = (
                np.broadcast_to(self.lo, (rows, self.stages.n_coupled)) if self.lo.shape[0] == 1 else self.lo
            )
            hi[:, self.n_pair_rows :] = (
                np.broadcast_to(self.hi, (rows, self.stages.n_coupled)) if self.hi.shape[0] == 1 else self.hi
            )
        lo.flags.writeable = False
        hi.flags.writeable = False
        return lo, hi

    def end_state(self, u: FloatArray) -> FloatArray:
        """Each pair's ``(theta, v, d)`` after the last input of ``u``, (pairs, 3)."""
        sums = self._end_sums(u).reshape(-1, 6)
        return (sums[:, :3] + sums[:, 3:]) * np.array([self.dt, self.dt, self.dt * self.dt])

    def _end_sums(self, u: FloatArray) -> FloatArray:
        """Each pair's sums and compensations after the last input (6 a pair), as ``sigma`` takes them.

        In the kernels' units: ``theta / dt``, ``v / dt``, ``d / dt^2`` (:mod:`.gen_rows`).
        """
        out = np.empty(6 * len(self.stages.pairs))
        self.k.end_state(u, self.dt, self.p0, out)
        return out

    def set_floor(self, u: FloatArray) -> None:
        """Set the rounding level ``floor[c]`` of each column's slacks (the centring keeps slacks above it).

        ``floor[c]`` is ``_FLOOR_FACTOR`` times the spacing of the doubles at the bound (a
        recomputed slack is exact only to that: the running sums themselves are exact, no
        product enters them, :mod:`.gen_rows`) plus how far rounding a step to doubles moves the
        row (:meth:`step_to`: ``dt`` spacings of ``max |u|`` of the input column for ``theta``
        and ``v``, ``2 dt^2`` for ``d``, a coupled row's ``|F|`` times those of the pose; plain
        rounding moved ``d`` by ``dt^2 N^1.5 / sqrt 3`` spacings). Below it a slack and its step
        are rounding noise, and the multiplier step ``-(r_c + z ds) / s`` with it.
        """
        floor_at(u, self._spacing, self._gain, self.floor)

    def floor_gap(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray) -> float:
        """``sum_c floor_c sum_k (z_l + z_h)_kc``: the share of ``s'z`` the rounding floor explains."""
        self.set_floor(u)
        sums = np.empty(z_l.shape[1])
        _column_sums(z_l, z_h, sums)
        return float(np.sum(self.floor * sums))

    def step_to(self, u: FloatArray, du: FloatArray, alpha: float, out: FloatArray) -> None:
        """``out = u + alpha du`` rounded so that every running sum keeps its accuracy, inputs inside.

        The step is exact in double-double and rounded to doubles with a second-order error
        feedback (:func:`qpwash.exact.shaped_step`): the rounding moves ``theta`` and ``v`` by at
        most ``dt`` and ``d`` by ``2 dt^2`` spacings of ``u`` at any ``N`` (plain rounding: ``dt
        sqrt(N)`` and ``dt^2 N^1.5 / sqrt 3``). Limited inputs are clipped to the largest doubles
        strictly inside their limits (:meth:`snap_inputs`).
        """
        shaped_step(u, du, alpha, self._inner_cols, out)
        if self.bounds.shape[0] > 1:  # a window's graded limits: each sample inside its own
            self.snap_inputs(out)

    def snap_inputs(self, u: FloatArray) -> None:
        """Clip the limited inputs of ``u`` in place to the largest doubles strictly inside their limits.

        A step that lands within rounding of an input limit (predicted slack below the spacing
        of the doubles there) would otherwise leave a slack of exactly 0; the clip moves ``u`` by
        at most one spacing.
        """
        for col, inner in self._inner:
            np.clip(u[:, col], -inner, inner, out=u[:, col])

    @property
    def input_columns(self) -> list[tuple[int, int]]:
        """Each limited input: its column in ``u`` and its column among the rows."""
        return list(self._inputs)

    @property
    def inner_columns(self) -> FloatArray:
        """Per input column the largest double strictly inside its widest limit (``inf``: none)."""
        return self._inner_cols

    @functools.cached_property
    def _inner(self) -> list[tuple[int, Any]]:
        """Each limited input column and the largest double strictly inside its limit (per sample: graded)."""
        graded = self.bounds.shape[0] > 1
        out: list[tuple[int, Any]] = []
        for col, c in self._inputs:
            if graded:
                out.append((col, np.nextafter(self.bounds[: self.n, c], 0.0)))
            else:
                out.append((col, float(np.nextafter(self.bounds[0, c], 0.0))))
        return out

    # ------------------------------------------------------------------ the Newton system
    def barrier_weights(
        self, u: FloatArray, z_l: FloatArray, z_h: FloatArray, two_r: FloatArray, segment: int | None
    ) -> Weights:
        """``weights(k0, k1)`` of the Newton matrix: ``2R + Sigma`` on the inputs, the stage state weights.

        Computed per segment from the iterate (no per-stage array is kept): the sums' state at
        each segment start is stored instead.
        """
        n = u.shape[0]
        step = n if segment is None else min(segment, n)
        kin = np.empty((-(-n // step), 6 * len(self.stages.pairs)))
        self.k.kinematics_at(u, self.dt, step, self.p0, kin)
        n_w = len(self.stages.weight_columns)
        args = (*self.table, z_l, z_h, self.bounds, self.F, self.lo, self.hi)

        def weights(k0: int, k1: int) -> tuple[FloatArray, FloatArray]:
            d_in = np.empty((k1 - k0, two_r.size))
            d_in[:] = two_r
            w_state = np.zeros((k1 - k0, n_w))
            self.k.sigma(u, self.dt, *args, k0, kin[k0 // step], d_in, w_state)
            return d_in, w_state

        return weights

    def terminal_weights(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray) -> FloatArray | None:
        """The terminal rows' barrier weights on the states after the last input, or ``None``."""
        if not self.stages.terminal:
            return None
        w = np.zeros((1, len(self.stages.weight_columns)))
        d_in = np.zeros((1, 2 * len(self.stages.pairs)))
        args = (
            self.span,
            self.cols,
            z_l,
            z_h,
            self.bounds,
            self.F,
            self.lo,
            self.hi,
            self.n,
            self._end_sums(u),
            d_in,
            w,
        )
        self.k.sigma(u, self.dt, *args)
        return w[0]

    def sweep(
        self,
        mode: int,
        du: FloatArray,
        dua: FloatArray | None,
        smu: float,
        alpha: float,
        *state: Any,
        g: FloatArray = _NO_G,
        out: FloatArray = _NO_OUT,
    ) -> tuple[float, float]:
        """Run the rows' sweep (``dua``: the predictor's step, for the corrector) on ``(u, z_l, z_h)``."""
        u, z_l, z_h = state
        corr = dua is not None
        other = dua if dua is not None else du
        data = (self.bounds, self.F, self.lo, self.hi, self.floor)
        return self.k.sweep(
            mode, du, other, corr, smu, alpha, u, self.dt, self.p0, *self.table, z_l, z_h, *data, g, out
        )

    def corrector_rhs(
        self, du_aff: FloatArray, smu: float, u: FloatArray, z_l: FloatArray, z_h: FloatArray, g: FloatArray
    ) -> None:
        """``g += C^T w`` with ``w`` the corrector weights of :data:`~.gen_rows.MODE_RHS`.

        The input rows' weights are added to ``g`` in the sweep; the other rows' go through one
        work array of their own columns and the adjoint.
        """
        work = np.empty((self.shape[0], self.n_other))
        self.sweep(MODE_RHS, du_aff, None, smu, 0.0, u, z_l, z_h, g=g, out=work)
        if self.n_other:
            self.k.adjoint_other(work, self.dt, *self.table, self.F, g)

    def adjoint_add(self, w: FloatArray, w_minus: FloatArray | None, out: FloatArray) -> None:
        """``out += C^T w`` (``C^T (w - w_minus)`` when given) over every row."""
        minus = w_minus is not None
        self.k.adjoint_add(w, w_minus if minus else w, minus, self.dt, *self.table, self.F, out)

    # ------------------------------------------------------------------ starts and safeguards
    def start_multipliers(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray) -> None:
        """Centred starting multipliers at ``u``: ``z = 1 / s`` on every row (``s z = 1``), in place.

        At rest ``u = 0`` has ``s = limit``, so this is the offline start ``z = 1 / limit``; a
        window's start may lie close to a limit (a platform that must brake hard), and ``1 /
        limit`` there leaves the iterate far off the central path (steps of 1e-12, a stall).
        Entries that are not rows stay 0.
        """
        z_l[:] = 0.0
        z_h[:] = 0.0
        self.k.centre(u, self.dt, self.p0, *self.table, z_l, z_h, self.bounds, self.F, self.lo, self.hi)

    def loop_data(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
        """A compiled loop's data for :meth:`set_floor` and :meth:`safeguard`.

        ``(spacing, gain, lo, hi, active)``: the floor's spacings and gains, every entry's bounds,
        which entries are rows.
        """
        lo, hi = self._bounds()
        return self._spacing, self._gain, lo, hi, self.active

    def safeguard(self, u: FloatArray, z_l: FloatArray, z_h: FloatArray) -> None:
        """Keep every product ``s z`` at least ``mu / kappa`` (:data:`_KAPPA`), in place, after each step.

        ``mu = s'z / rows`` is that of the iterate; a multiplier below ``mu / (kappa s)`` is
        raised to it (the lower half of IPOPT's safeguard, Waechter and Biegler 2006, eq. 16,
        kept tight). The cause it treats: on the yaw-heave windows of the rudder-kick ride
        (``R = 1e-4``, an otolith that barely senses a three-sample pulse) the Hessian is nearly
        flat along a pulse of ``a_x``; a box row at one sample whose multiplier fell far below
        ``mu / s`` (``s z / mu = 0.003``) made the Newton matrix see a curvature ``z / s`` about
        300 times below the barrier's ``mu / s^2``, and the step swung ``a_x`` there from one
        limit to the other every two iterations, ``s'z`` cycling between two values for ever
        while the dual residual fell to 1e-12. Raising a multiplier changes the dual residual by
        ``C^T dz``, which the next Newton step corrects (the residual is recomputed from ``z``).
        The upper half (``s z <= kappa mu``) was tried and dropped: it cut the multipliers of
        rows converging to active late in the run, and the dual residual grew from 1e-13 to 0.5
        (a window of the 60 s random ride at H = 2 s).
        """
        s_l, s_h = self.slacks(u)
        _safeguard(s_l, s_h, self.active, z_l, z_h, max(self.n_rows, 1), _KAPPA)


def prepare() -> None:
    """Compile (or load) the column reductions of :meth:`Rows.set_floor`, :meth:`Rows.floor_gap`, the step."""
    exact_prepare()
    x = np.zeros((1, 2))
    _column_abs_max(x, 1.0, np.empty(2))
    floor_at(x, np.zeros(2), np.zeros((2, 2)), np.empty(2))
    _safeguard(np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 2), dtype=np.bool_), x, x.copy(), 1, _KAPPA)
    _column_sums(x, x, np.empty(2))


@njit(cache=True)
def _safeguard(s_l, s_h, act, z_l, z_h, n_rows, kappa):  # pragma: no cover - compiled
    """``z = max(z, mu / (kappa s))`` where active, ``mu = s'z / n_rows`` (:meth:`Rows.safeguard`)."""
    compl = 0.0
    for k in range(act.shape[0]):
        for c in range(act.shape[1]):
            if act[k, c]:
                compl += s_l[k, c] * z_l[k, c] + s_h[k, c] * z_h[k, c]
    mu = compl / n_rows
    if not (np.isfinite(mu) and mu > 0.0):
        return
    lo = mu / kappa
    for k in range(act.shape[0]):
        for c in range(act.shape[1]):
            if act[k, c]:
                z_l[k, c] = max(z_l[k, c], lo / s_l[k, c])
                z_h[k, c] = max(z_h[k, c], lo / s_h[k, c])


@njit(cache=True)
def floor_at(u, spacing, gain, out):  # pragma: no cover - compiled
    """``out[c] = 16 (spacing[c] + sum_j gain[c, j] spacing(max(1, max_k |u[k, j]|)))`` (``set_floor``).

    The sum over ``j`` in column order, the same in the Python loop and the compiled one.
    """
    m = u.shape[1]
    u_max = np.empty(m)
    _column_abs_max(u, 1.0, u_max)
    for j in range(m):
        u_max[j] = np.spacing(u_max[j])
    for c in range(out.shape[0]):
        total = 0.0
        for j in range(m):
            total += gain[c, j] * u_max[j]
        out[c] = (spacing[c] + total) * _FLOOR_FACTOR


@njit(cache=True)
def _column_abs_max(x, initial, out):  # pragma: no cover - compiled
    """``out[j] = max(initial, max_k |x[k, j]|)`` (``numpy.max(abs(x), axis=0, initial=initial)``)."""
    for j in range(x.shape[1]):
        out[j] = initial
    for k in range(x.shape[0]):
        for j in range(x.shape[1]):
            out[j] = max(out[j], abs(x[k, j]))


@njit(cache=True)
def _column_sums(x, y, out):  # pragma: no cover - compiled
    """``out[j] = sum_k (x[k, j] + y[k, j])`` (plain sums)."""
    out[:] = 0.0
    for k in range(x.shape[0]):
        for j in range(x.shape[1]):
            out[j] += x[k, j] + y[k, j]
