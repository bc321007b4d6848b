r"""The stage structure an interior point solves: per-stage dimensions as data (HPIPM's model).

A washout QP in the operator form is an optimal-control problem over the
stages ``k = 0 .. n-1``: the stage input stacks the pairs' inputs
``(theta_dot, a)`` (``m = 2`` per pair), the stage state the pairs' vestibular
states and platform states ``(theta, v, d)``, and rows act on each stage:

* the input boxes and the platform limits of each pair (``|theta_dot|``,
  ``|a|``, ``|theta|``, ``|v|``, ``|d|`` with a finite limit),
* coupled rows on the pose the pairs' angles and displacements make
  (``lo_k <= F_k q(k) <= hi_k``: hexapod legs, the cylinder, trust rows),
* with a terminal condition, rows on the stage after the last input
  (``theta``, ``d`` and the coupled rows there) and the equality ``v = 0``.

The start is the platform state ``p0`` of each pair (rest, or a window's
start) and its vestibular error state (in the pair's ``c``). One
:class:`Stages` describes all of it; the at-rest 2-DOF problem, the six-DOF
pairs with coupled rows, a receding-horizon window and a window with coupled
rows are instances, not separate solvers. It also maps an answer back to the
form's layout (:meth:`Stages.form_answer`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwash.workspace import POSE_SOURCE

from .gen_rows import RowPattern

__all__ = ["KINEMATIC", "Stages", "split_coupled"]

FloatArray = NDArray[np.float64]

KINEMATIC = ("theta", "v", "d")
"""The platform states a pair may carry in the Riccati recursion (quantities 2, 3, 4)."""

_NO_ROWS = (np.zeros((1, 0, 6)), np.zeros((1, 0)), np.zeros((1, 0)))


@dataclass(frozen=True, eq=False)
class Stages:
    """One interior point's problem: the pairs, the rows on their stages, the start and the terminal stage.

    Attributes
    ----------
    pairs
        Each pair's operator form (:class:`qpwash.forms.OperatorQP`): its model, weights,
        ride, limits and start.
    channels
        Each pair's limited quantities (0 ``theta_dot``, 1 ``a``, 2 ``theta``, 3 ``v``, 4 ``d``: those
        with a finite limit), sorted.
    rows
        The row pattern the kernels are generated for (:class:`~.gen_rows.RowPattern`).
    lim
        The limit of each pair row, in column order.
    F, lo, hi
        The coupled rows on the pose (1 or ``n + terminal`` rows, ``m_c``, 6) and their bounds.
    p0
        Each pair's platform state at the first stage, (pairs, 3).
    kept
        Each pair's platform states in the Riccati recursion (names of :data:`KINEMATIC`).
    start
        A start the coupled rows may need (the at-rest input is outside a trust region), (n, m),
        or ``None``.
    pose_W, pose_centre
        A stage cost ``1/2 (q_k - c_k)^T W_k (q_k - c_k)`` on the pose coordinates the coupled
        rows read (a sequential QP's legs' curvature, :mod:`.pose_cost`): ``W`` (n, n_pose,
        n_pose) and ``c`` (n, n_pose) in :attr:`rows`' ``pose`` order, or ``None``.
    pose_metric
        The pose weight's step units (n_pose,) in that order
        (:attr:`qpwash.pose_weight.PoseWeight.metric`: what the interior point's inertia
        correction adds, :mod:`.pose_cost`), or ``None`` (ones).
    grade
        A window's relative tightening of each pair row at each row sample, (n + terminal,),
        growing along the window (:attr:`bounds`), or ``None`` (the limits as they are).
    """

    pairs: tuple[Any, ...]
    channels: tuple[tuple[int, ...], ...]
    rows: RowPattern
    lim: FloatArray
    F: FloatArray
    lo: FloatArray
    hi: FloatArray
    p0: FloatArray
    kept: tuple[tuple[str, ...], ...]
    start: FloatArray | None = None
    pose_W: FloatArray | None = None
    pose_centre: FloatArray | None = None
    grade: FloatArray | None = None
    pose_metric: FloatArray | None = None

    @functools.cached_property
    def bounds(self) -> FloatArray:
        """The pair rows' limits the kernels take: (1, pair rows), or graded (n + terminal, pair rows).

        With :attr:`grade` the limit of column ``c`` at row sample ``k`` is ``lim[c] (1 - grade[k])``:
        never wider than ``lim``.
        """
        if self.grade is None:
            return np.ascontiguousarray(self.lim[None, :])
        return np.ascontiguousarray(self.lim[None, :] * (1.0 - self.grade[:, None]))

    @property
    def n(self) -> int:
        """Number of stages with an input."""
        return int(self.pairs[0].n_samples)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return float(self.pairs[0].dt)

    @property
    def m(self) -> int:
        """Inputs per stage."""
        return 2 * len(self.pairs)

    @property
    def terminal(self) -> bool:
        """Whether the stage after the last input has rows and ``v = 0``."""
        return self.rows.terminal

    @property
    def window(self) -> bool:
        """Whether a pair starts away from rest or has a terminal condition (a receding-horizon window)."""
        return any(not op.at_rest for op in self.pairs)

    @property
    def n_coupled(self) -> int:
        """Coupled rows per stage."""
        return int(self.F.shape[1])

    @functools.cached_property
    def columns(self) -> tuple[tuple[int, int], ...]:
        """``(pair, quantity)`` of each pair row's column, in column order (the coupled rows follow)."""
        return tuple((p, q) for p, chan in enumerate(self.channels) for q in chan)

    @functools.cached_property
    def weight_columns(self) -> tuple[tuple[int, int], ...]:
        """The stage state weight's columns, as entries for :func:`.riccati.stage_model`.

        First ``(-1 - pair, quantity)`` of each state row (``quantity >= 2``), in column order;
        then the pose block of the coupled rows, ``(a, b)`` for the positions ``a <= b`` in
        ``rows.pose``.
        """
        states = tuple((-1 - p, q) for p, q in self.columns if q >= 2)
        n_pose = len(self.rows.pose)
        return states + tuple((a, b) for a in range(n_pose) for b in range(a, n_pose))

    def column_table(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """``span`` (pairs, 2) and ``cols`` (pair rows, 4) of the row kernels (:func:`.gen_rows.source`)."""
        span = np.zeros((len(self.pairs), 2), dtype=np.int64)
        cols = np.zeros((len(self.columns), 4), dtype=np.int64)
        state = 0
        for c, (p, q) in enumerate(self.columns):
            if span[p, 1] == 0:
                span[p] = c, c
            span[p, 1] = c + 1
            cols[c] = q, 0 if q < 2 else 1, state if q >= 2 else -1, state if q >= 2 else -1
            state += int(q >= 2)
        return span, cols

    @property
    def n_rows(self) -> int:
        """Number of constrained rows (two-sided: each counts once)."""
        n, count = self.n, 0
        for _, q in self.columns:
            count += n if q < 2 else n - 1 + (1 if self.terminal and q in (2, 4) else 0)
        return count + self.n_coupled * (n - 1 + int(self.terminal))

    @classmethod
    def of_pair(cls, op: Any, grade: FloatArray | None = None) -> Stages:
        """The structure of one 2-DOF operator form (a whole ride, or a window; ``grade``: :attr:`grade`)."""
        return cls.of_pairs((op,), grade=grade)

    @classmethod
    def of_pairs(
        cls,
        ops: tuple[Any, ...],
        coupling: Any = None,
        names: tuple[str, ...] = (),
        start: Any = None,
        pose_weight: Any = None,
        grade: FloatArray | None = None,
    ) -> Stages:
        """The structure of pairs side by side, coupled by ``coupling`` (a ``CouplingRows``).

        ``names`` are the pairs' names (for the pose the coupled rows read); ``start`` a six-DOF
        input hint split into pairs (:attr:`start`); ``pose_weight`` a
        :class:`qpwash.pose_weight.PoseWeight` on the pose (:attr:`pose_W`), which must weigh
        only coordinates the coupled rows read; ``grade`` the pair rows' graded tightening
        (:attr:`grade`), (n + terminal,) with entries in [0, 1).
        """
        channels = tuple(tuple(q for q in range(5) if math.isfinite(op.lim[q])) for op in ops)
        terminal = bool(ops[0].terminal)
        if any(bool(op.terminal) != terminal for op in ops):
            raise ValueError("the pairs of one interior point must all have a terminal condition, or none")
        pose: tuple[tuple[int, int, int, float], ...] = ()
        F, lo, hi = _NO_ROWS
        if coupling is not None:
            read = coupling.read
            pose = tuple(
                (j, names.index(pair), column, float(sign))
                for j, (pair, column, sign) in enumerate(POSE_SOURCE)
                if read[j] and pair in names
            )
            F, lo, hi = _coupled_arrays(coupling, ops[0].n_samples + int(terminal))
        per_sample = F.shape[0] > 1
        rows = RowPattern(n_pairs=len(ops), pose=pose, per_sample=per_sample, terminal=terminal)
        lim = np.array([ops[p].lim[q] for p, chan in enumerate(channels) for q in chan], dtype=float)
        p0 = np.ascontiguousarray(np.array([op.start for op in ops], dtype=float).reshape(len(ops), 3))
        kept = []
        for p, chan in enumerate(channels):
            need = {KINEMATIC[q - 2] for q in chan if q >= 2} | {
                KINEMATIC[q - 2] for _, pp, q, _ in pose if pp == p
            }
            if "d" in need:
                need.add("v")
            kept.append(tuple(name for name in KINEMATIC if name in need))
        hint = (
            None if start is None else np.ascontiguousarray(np.concatenate(list(start), axis=1), dtype=float)
        )
        W, centre, metric = _pose_weight(pose_weight, pose, ops[0].n_samples)
        if grade is not None:
            grade = np.ascontiguousarray(grade, dtype=float)
            if grade.shape != (ops[0].n_samples + int(terminal),) or not (
                np.all(grade >= 0.0) and np.all(grade < 1.0)
            ):
                raise ValueError("grade must have n + terminal entries in [0, 1)")
        return cls(
            tuple(ops), channels, rows, lim, F, lo, hi, p0, tuple(kept), hint, W, centre, grade, metric
        )

    def state_index(self, p: int, quantity: int, sizes: list[int]) -> int:
        """The Riccati state of pair ``p``'s platform quantity (2, 3, 4), given each pair's state count."""
        offset = int(sum(sizes[:p]))
        nx = sizes[p] - len(self.kept[p])
        return offset + nx + self.kept[p].index(KINEMATIC[quantity - 2])

    # ------------------------------------------------------------------ answers in the form's layout
    def form_answer(
        self, u: FloatArray, z_l: FloatArray, z_h: FloatArray, y: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]:
        """``(x, z, z_box, y)`` in the form's layout from the iterate and the row multipliers.

        Per pair (pair-major): its inputs interleaved, its rows ``[M; -M; L; -L]`` (6n, then with a
        terminal condition ``theta`` upper, lower, ``d`` upper, lower), its signed input
        multipliers; then the coupled rows ``[C; -C]`` (row ``i`` of sample ``k`` at
        ``i (n + terminal) + k``). ``y``: each pair's multiplier of ``v = 0``.
        """
        n, T = self.n, int(self.terminal)
        zs, boxes = [], []
        columns = self.columns
        for p in range(len(self.pairs)):
            z = np.zeros(6 * n + 4 * T)
            box = np.zeros((n, 2))
            m_hi = z[: 2 * n].reshape(n, 2)
            m_lo = z[2 * n : 4 * n].reshape(n, 2)
            for c, (pc, q) in enumerate(columns):
                if pc != p:
                    continue
                if q < 2:
                    np.subtract(z_h[:n, c], z_l[:n, c], out=box[:, q])
                elif q < 4:
                    m_hi[:, q - 2] = z_h[:n, c]
                    m_lo[:, q - 2] = z_l[:n, c]
                else:
                    z[4 * n : 5 * n] = z_h[:n, c]
                    z[5 * n : 6 * n] = z_l[:n, c]
                if T and q in (2, 4):
                    j = 6 * n + (0 if q == 2 else 2)
                    z[j], z[j + 1] = z_h[n, c], z_l[n, c]
            zs.append(z)
            boxes.append(box.reshape(-1))
        tail = len(columns)
        if self.n_coupled:
            zs.append(np.ascontiguousarray(z_h[:, tail:].T).reshape(-1))
            zs.append(np.ascontiguousarray(z_l[:, tail:].T).reshape(-1))
        x = (
            u.reshape(-1)
            if len(self.pairs) == 1
            else np.concatenate([u[:, 2 * p : 2 * p + 2].reshape(-1) for p in range(len(self.pairs))])
        )
        z_all = zs[0] if len(zs) == 1 else np.concatenate(zs)
        box_all = boxes[0] if len(boxes) == 1 else np.concatenate(boxes)
        return x, z_all, box_all, y


def _pose_weight(
    weight: Any, pose: tuple[tuple[int, int, int, float], ...], n: int
) -> tuple[FloatArray | None, FloatArray | None, FloatArray | None]:
    """``(W, centre, metric)`` of a pose weight on the coordinates ``pose`` reads (no copy when all six)."""
    if weight is None:
        return None, None, None
    if weight.n != n:
        raise ValueError(f"a pose weight must have {n} samples, got {weight.n}")
    idx = [j for j, _, _, _ in pose]
    other = [j for j in range(6) if j not in idx]
    if other and (np.any(weight.W[:, other, :] != 0.0) or np.any(weight.W[:, :, other] != 0.0)):
        raise ValueError("a pose weight on a coordinate no coupled row reads is no stage cost here")
    metric = getattr(weight, "metric", None)
    metric = None if metric is None else np.ascontiguousarray(np.asarray(metric, dtype=float)[idx])
    if idx == list(range(6)):
        return weight.W, weight.centre, metric
    return (
        np.ascontiguousarray(weight.W[:, idx][:, :, idx]),
        np.ascontiguousarray(weight.centre[:, idx]),
        metric,
    )


def _coupled_arrays(coupling: Any, rows: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``F`` (1 or ``rows``, m_c, 6), ``lo``, ``hi`` of the coupled rows, C-contiguous."""
    if np.asarray(coupling.F).ndim == 2:
        return (
            np.ascontiguousarray(coupling.F[None], dtype=float),
            np.ascontiguousarray(coupling.lo[None], dtype=float),
            np.ascontiguousarray(coupling.hi[None], dtype=float),
        )
    F, lo, hi = coupling.at(rows)
    return (
        np.ascontiguousarray(F, dtype=float),
        np.ascontiguousarray(lo, dtype=float),
        np.ascontiguousarray(hi, dtype=float),
    )


def split_coupled(form: Any) -> tuple[Any, list[int], list[int]]:
    """The sub-form of the pairs the coupled rows read, and the indices of the coupled and the other pairs.

    A pair no coupled row reads (the cylinder alone reads pitch-surge and
    roll-sway) is independent of the others and is solved apart; the returned
    form is ``form`` itself when every pair is coupled.
    """
    problem = form.problem
    read = set(problem.coupling.pairs)
    joint = [i for i, pair in enumerate(problem.pairs) if pair in read]
    apart = [i for i in range(len(problem.pairs)) if i not in joint]
    if not apart:
        return form, joint, apart
    sub = dataclasses.replace(
        problem,
        pairs=tuple(problem.pairs[i] for i in joint),
        problems=tuple(problem.problems[i] for i in joint),
    )
    return dataclasses.replace(form, parts=tuple(form.parts[i] for i in joint), problem=sub), joint, apart
