"""The QP forms of a six-DOF problem: the pairs' forms side by side (block diagonal).

A :class:`~qpwash.sixdof.SixDofProblem` is a sum of independent 2-DOF
problems, so each of its QP forms is the block-diagonal union of the pairs'
forms of the same kind: variables, rows and multipliers concatenated pair by
pair (pair-major), ``P`` / ``H``, ``G`` and ``A`` block diagonal. A backend
solves the whole QP in one call; nothing in it knows about pairs. The
operator form keeps the pairs' operators apart (:attr:`StackedQP.parts`);
structure-exploiting backends (``fftcg``) solve them one by one, which is the
same QP, unless coupled rows tie pairs together (then ``fftcg`` solves the
pairs they read as one stage structure of its interior point, :mod:`qpwash.solvers.ipm`).

``to_inputs`` maps a solution to the six-DOF input (N+1, 6) and
``limit_multipliers`` to one (N+1, 5) array per pair, on that pair's 2-DOF
limit rows, which is what :func:`qpwash.sixdof.certify6` takes.

Coupled workspace rows (:mod:`qpwash.workspace`: hexapod legs, the cylinder)
are appended to ``G`` of the condensed and the lifted form, after the pairs'
rows: ``[C; -C]`` with ``h = [hi; -lo]``, row ``i`` of sample ``k`` at
``i r + k`` (``r = N+1``, or ``N+2`` for a window with a terminal condition: its
rows hold at the stage after the last input too), where ``C`` maps the variables onto ``F_k q(k)`` (the
pose from the pairs' ``theta`` and ``d``: the kinematic rows ``M``, ``L`` in
the condensed form, the state columns in the lifted form). The operator form
takes them as :class:`~qpwash.forms.coupled_rows.CouplingOperator` (attribute
``coupling_operator``): the pose from the pairs' kinematic recursions, ``C``
and ``C^T`` in O(N), no N x N matrix; its standard view
(:func:`qpwash.forms.standard.standard_form`) appends ``[C; -C]`` with the
same ``h = [hi; -lo]`` and the same row order, so ``limit_multipliers`` and
``coupling_multipliers`` read every form's ``z`` alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from ..errors import FormError
from ..pose_weight import PoseWeight
from ..sixdof import SixDofProblem
from ..workspace import POSE_SOURCE
from .condensed import kinematic_L, kinematic_M
from .coupled_rows import CouplingOperator
from .lifted import STAGE_SIZE
from .pair import pair_form
from .standard import standard_form

__all__ = [
    "POSE_WEIGHT_FORMS",
    "StackedQP",
    "coupling_matrix",
    "pose_matrix",
    "pose_weight_terms",
    "stacked_form",
]

POSE_WEIGHT_FORMS = frozenset({"condensed", "lifted", "operator"})
"""The six-DOF forms that take a pose weight (:attr:`qpwash.sixdof.SixDofProblem.pose_weight`).

The operator form takes it with coupled rows (a hexapod's sequential QP): the term is then its
``coupling_operator``'s (:meth:`~qpwash.forms.coupled_rows.CouplingOperator.pose_weight_terms`),
and ``fftcg`` a stage cost on the pose (:mod:`qpwash.solvers.ipm.pose_cost`).
"""

FloatArray = NDArray[np.float64]


def _rows(M: Any) -> int:
    return 0 if M is None else int(M.shape[0])


def _block_diag(mats: list[Any], dense: bool) -> Any:
    if any(m is None for m in mats):
        if all(m is None for m in mats):
            return None
        raise ValueError("every pair's form must have the same kinds of rows")
    if dense:
        return sla.block_diag(*[np.asarray(m) for m in mats])
    return sp.block_diag(mats, format="csc")


def _concat(vectors: list[Any]) -> FloatArray | None:
    if all(v is None for v in vectors):
        return None
    return np.concatenate([np.asarray(v, dtype=float) for v in vectors])


def _split(vector: FloatArray | None, sizes: list[int]) -> list[FloatArray | None]:
    if vector is None:
        return [None] * len(sizes)
    vector = np.asarray(vector, dtype=float)
    if vector.size != sum(sizes):
        raise ValueError(f"expected {sum(sizes)} entries, got {vector.size}")
    return list(np.split(vector, np.cumsum(sizes)[:-1]))


@dataclass(frozen=True, eq=False)
class StackedQP:
    """One QP form of a six-DOF problem: the pairs' forms of kind :attr:`form`, block diagonal.

    Attributes
    ----------
    form
        ``condensed``, ``lifted`` or ``operator``.
    parts
        The pairs' forms, in the problem's pair order.
    problem
        The six-DOF problem.
    dense
        Whether the condensed blocks are ndarrays.
    arrays
        For ``condensed`` and ``lifted``: the assembled data under the 2-DOF
        forms' names (``H, c, G, h, lb, ub, A_eq, b_eq`` or ``P, q, A, b, G,
        h, lb, ub``) and ``constant``; read as attributes.
    """

    form: str
    parts: tuple[Any, ...]
    problem: SixDofProblem
    dense: bool = False
    arrays: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"{type(self).__name__} ({self.__dict__.get('form')}) has no attribute {name!r}")

    @property
    def n_var(self) -> int:
        """Number of decision variables."""
        return int(sum(p.n_var for p in self.parts))

    @property
    def n_samples(self) -> int:
        """Number of samples, N + 1."""
        return self.problem.n

    @property
    def var_sizes(self) -> list[int]:
        """Variables per pair."""
        return [int(p.n_var) for p in self.parts]

    def _row_sizes(self, kind: str) -> list[int]:
        if self.form == "operator":  # counted from the structure: the pairs may be O(n) window forms
            return [p.g_rows.size if kind == "G" else int(p.terminal) for p in self.parts]
        return [_rows(getattr(standard_form(p), kind)) for p in self.parts]

    def split_solution(self, x: FloatArray) -> list[FloatArray | None]:
        """The pairs' solution vectors."""
        return _split(x, self.var_sizes)

    def to_inputs(self, x: FloatArray) -> FloatArray:
        """Six-DOF simulator input (N+1, 6) from the solution vector."""
        parts = self.split_solution(x)
        return self.problem.join([p.to_inputs(xp) for p, xp in zip(self.parts, parts, strict=True)])

    def from_inputs(self, u: FloatArray) -> FloatArray:
        """Solution vector of a six-DOF input (N+1, 6)."""
        return np.concatenate(
            [p.from_inputs(up) for p, up in zip(self.parts, self.problem.split(u), strict=True)]
        )

    def limit_multipliers(
        self, y: FloatArray | None, z: FloatArray | None, z_box: FloatArray | None
    ) -> list[FloatArray | None] | None:
        """Per pair, the signed multipliers (N+1, 5) on its limit rows (``None`` without multipliers).

        With coupling rows, :meth:`coupling_multipliers` gives theirs.
        """
        ys = _split(y, self._row_sizes("A"))
        pair_rows = self._row_sizes("G")
        if z is not None and self.problem.coupling is not None:
            z = np.asarray(z, dtype=float)[: sum(pair_rows)]
        zs = _split(z, pair_rows)
        boxes = _split(z_box, self.var_sizes)
        lams = [
            p.limit_multipliers(yp, zp, bp) for p, yp, zp, bp in zip(self.parts, ys, zs, boxes, strict=True)
        ]
        return None if any(lam is None for lam in lams) else lams

    def coupling_multipliers(self, z: FloatArray | None) -> FloatArray | None:
        """Signed multipliers (rows, m) of the coupling rows from ``z`` (``None`` if there are none).

        ``rows`` is N+1, or N+2 for a window with a terminal condition (the stage after the last input).
        """
        coupling = self.problem.coupling
        if coupling is None or z is None:
            return None
        n, m = self.problem.rows, coupling.m
        tail = np.asarray(z, dtype=float)[sum(self._row_sizes("G")) :]
        if tail.size != 2 * m * n:
            raise ValueError(f"expected {2 * m * n} coupling multipliers, got {tail.size}")
        return np.ascontiguousarray((tail[: m * n] - tail[m * n :]).reshape(m, n).T)

    def form_multipliers(self, lams: list[FloatArray]) -> dict[str, FloatArray | None]:
        """The form's ``y, z, z_box`` for per-pair signed limit multipliers (the inverse map)."""
        maps = [p.form_multipliers(lam) for p, lam in zip(self.parts, lams, strict=True)]
        return {key: _concat([m[key] for m in maps]) for key in ("y", "z", "z_box")}


def stacked_form(
    problem: SixDofProblem, form: str, *, dense: bool = False, parts: tuple[Any, ...] | None = None
) -> StackedQP:
    """Build the six-DOF QP of kind ``form`` from the pairs' 2-DOF forms.

    ``parts``: the pairs' forms when the caller built them (a receding horizon's O(n) window forms
    of the operator kind, :func:`qpwash.solvers.ipm.session.window_form`); else built here.
    """
    if parts is None:
        parts = tuple(pair_form(p, form, dense=dense) for p in problem.problems)
    elif len(parts) != len(problem.problems):
        raise ValueError(f"expected {len(problem.problems)} pair forms, got {len(parts)}")
    arrays: dict[str, Any] = {}
    if form == "condensed":
        for name in ("H", "G", "A_eq"):
            arrays[name] = _block_diag([getattr(p, name) for p in parts], dense)
        for name in ("c", "h", "lb", "ub", "b_eq"):
            arrays[name] = _concat([getattr(p, name) for p in parts])
    elif form == "lifted":
        for name in ("P", "A", "G"):
            arrays[name] = _block_diag([getattr(p, name) for p in parts], False)
        for name in ("q", "b", "h", "lb", "ub"):
            arrays[name] = _concat([getattr(p, name) for p in parts])
    if form == "operator" and problem.coupling is not None:
        starts = {pair: p.start for pair, p in zip(problem.pairs, problem.problems, strict=True)}
        arrays["coupling_operator"] = CouplingOperator(
            problem.coupling, problem.pairs, problem.n, problem.dt, terminal=problem.terminal, starts=starts
        )
    if problem.pose_weight is not None and form == "operator" and problem.coupling is None:
        raise FormError("the operator form takes a pose weight only with coupled rows (the pose they read)")
    if problem.pose_weight is not None and form not in POSE_WEIGHT_FORMS:
        raise FormError(
            f"the {form} form does not take a pose weight (the legs' curvature of a sequential QP); "
            f"forms that do: {', '.join(sorted(POSE_WEIGHT_FORMS))}"
        )
    if form in ("condensed", "lifted"):
        arrays["constant"] = float(sum(p.constant for p in parts))
        S = None
        if problem.pose_weight is not None:
            S = pose_matrix(problem, parts)
            hess, linear, constant = pose_weight_terms(problem.pose_weight, S)
            quad, lin = ("H", "c") if form == "condensed" else ("P", "q")
            arrays[lin] = arrays[lin] + linear
            arrays["constant"] += constant
            arrays[quad] = arrays[quad] + (hess.toarray() if dense else hess)
            if not dense:
                arrays[quad] = sp.csc_matrix(arrays[quad])
                arrays[quad].sort_indices()
        if problem.coupling is not None:
            C, lo, hi = coupling_matrix(problem, parts, S)
            rows = sp.vstack([C, -C], format="csc")
            G, h = arrays["G"], arrays["h"]
            if G is None:
                arrays["G"], arrays["h"] = rows, np.concatenate([hi, -lo])
            else:
                G = sp.csc_matrix(G) if not sp.issparse(G) else G
                arrays["G"] = sp.vstack([G, rows], format="csc")
                arrays["h"] = np.concatenate([h, hi, -lo])
            if dense:
                arrays["G"] = arrays["G"].toarray()
    return StackedQP(form=form, parts=parts, problem=problem, dense=dense, arrays=arrays)


def _quantity_rows(
    part: Any, pair: Any, column: int, rows: int, dt: float
) -> tuple[sp.csr_matrix, FloatArray]:
    """A pair's ``theta`` (column 2) or ``d`` (column 4) at the row samples: sparse (rows, n_var) and offset.

    ``rows`` is ``n`` or, with a terminal condition, ``n + 1`` (the state after the last input).
    The lifted form's stage states start at the pair's ``p0`` (offset 0); the condensed form's
    rows are the kinematic sums from rest, and ``p0``'s free motion (of the pair's problem
    ``pair``) is the offset.
    """
    n = part.n_samples
    if part.form == "lifted":
        offset = {2: 8, 4: 10}[column]
        cols = np.arange(n) * STAGE_SIZE + offset
        Q = sp.lil_matrix((rows, part.n_var))
        Q[np.arange(n), cols] = 1.0
        if rows > n:  # after the last input: the last stage's states and inputs
            last = (n - 1) * STAGE_SIZE
            if column == 2:
                Q[n, last + 8], Q[n, last + 11] = 1.0, dt
            else:
                Q[n, last + 10], Q[n, last + 9], Q[n, last + 12] = 1.0, dt, 0.5 * dt * dt
        return sp.csr_matrix(Q), np.zeros(rows)
    if column == 2:
        Q = sp.kron(kinematic_M(rows, dt)[:, :n], sp.csr_matrix([[1.0, 0.0]]), format="csr")
    else:
        Q = sp.kron(kinematic_L(rows, dt)[:, :n], sp.csr_matrix([[0.0, 1.0]]), format="csr")
    if pair.p0 is None:
        return Q, np.zeros(rows)
    return Q, np.ascontiguousarray(pair.platform_offsets()[:rows, 0 if column == 2 else 2])


def pose_matrix(problem: SixDofProblem, parts: tuple[Any, ...]) -> tuple[sp.csr_matrix, FloatArray]:
    """``(S, s_0)``: the pose at the row samples, ``q_j(k) = (S x + s_0)[j r + k]`` (inactive pairs: 0).

    ``r = n + terminal`` row samples; ``s_0`` is the part the variables do not move (a
    window's start in the condensed form; 0 in the lifted form, whose states start there).
    """
    rows = problem.rows
    offsets = np.concatenate([[0], np.cumsum([p.n_var for p in parts])])
    total = int(offsets[-1])
    blocks, shift = [], np.zeros((6, rows))
    for j, (pair, column, sign) in enumerate(POSE_SOURCE):
        if pair not in problem.pairs:
            blocks.append(sp.csr_matrix((rows, total)))
            continue
        p = problem.pairs.index(pair)
        Q, q0 = _quantity_rows(parts[p], problem.problems[p], column, rows, problem.dt)
        blocks.append(
            sp.hstack(
                [
                    sp.csr_matrix((rows, int(offsets[p]))),
                    sign * Q,
                    sp.csr_matrix((rows, total - int(offsets[p + 1]))),
                ],
                format="csr",
            )
        )
        shift[j] = sign * q0
    return sp.vstack(blocks, format="csr"), shift.reshape(-1)


def _per_sample(blocks: FloatArray) -> sp.csr_matrix:
    """The (a n, b n) matrix with entry ``(i n + k, j n + k) = blocks[k, i, j]`` of blocks (n, a, b)."""
    n, a, b = blocks.shape
    k, i, j = np.nonzero(blocks)
    return sp.csr_matrix((blocks[k, i, j], (i * n + k, j * n + k)), shape=(a * n, b * n))


def coupling_matrix(
    problem: SixDofProblem, parts: tuple[Any, ...], pose: tuple[sp.csr_matrix, FloatArray] | None = None
) -> tuple[sp.csr_matrix, FloatArray, FloatArray]:
    """``C`` (m r, n_var) with ``(C x + c_0)[i r + k] = (F_k q(k))_i``, and the bounds less ``c_0``.

    ``C = F S`` and ``c_0 = F s_0`` with ``(S, s_0)`` the :func:`pose_matrix` (given as
    ``pose``, or built here); ``r = n + terminal`` row samples.
    """
    coupling = problem.coupling
    assert coupling is not None
    F, lo, hi = coupling.at(problem.rows)
    S, s0 = pose_matrix(problem, parts) if pose is None else pose
    Fk = _per_sample(np.asarray(F))
    C = (Fk @ S).tocsr()
    C.sort_indices()  # a product's indices need not be sorted; backends read CSC/CSR as canonical
    c0 = np.asarray(Fk @ s0)
    return C, np.ascontiguousarray(lo.T).reshape(-1) - c0, np.ascontiguousarray(hi.T).reshape(-1) - c0


def pose_weight_terms(
    weight: PoseWeight, pose: tuple[sp.csr_matrix, FloatArray]
) -> tuple[sp.csr_matrix, FloatArray, float]:
    """``(S^T W S, S^T W (s_0 - c), 1/2 (s_0 - c)^T W (s_0 - c))``: Hessian, linear term, constant.

    ``W`` is the weight's per-sample blocks laid out as the pose's rows ``j n + k``
    and ``c`` its centre, so that the three terms sum to ``1/2 sum_k (q_k - c_k)^T W_k
    (q_k - c_k)`` with ``q = S x + s_0``. The weight covers the ``n`` input samples; a
    window's terminal row sample (``r = n + 1``) has no pose weight.
    """
    S, s0 = pose
    n = weight.W.shape[0]
    rows = S.shape[0] // 6
    if rows != n:  # drop the terminal row sample of each pose coordinate
        keep = (np.arange(6)[:, None] * rows + np.arange(n)[None, :]).reshape(-1)
        S, s0 = S[keep], s0[keep]
    W = _per_sample(weight.W)
    offset = s0 - np.ascontiguousarray(weight.centre.T).reshape(-1)
    Wo = W @ offset
    hess = (S.T @ W @ S).tocsc()
    hess.sort_indices()  # a product's indices need not be sorted (PIQP reads them as sorted)
    return hess, np.asarray(S.T @ Wo), 0.5 * float(offset @ Wo)
