r"""The Riccati passes of a stage pattern, generated as compiled code (numba).

One backward Riccati step per stage computes, with ``T = P A`` and ``W = P B``,

.. math::
    G = R_y + \mathrm{diag}(d) + B^T W, \quad H = S_y + W^T A, \quad K = G^{-1} H,
    \quad P \leftarrow Q_y + A^T T - H^T K + W_k,

where ``W_k`` is the stage's state weight (the barrier weights of the rows on
the states: a diagonal on the platform states with a limit, a dense block on
the pose states that coupled rows read). Three passes are generated for a
:class:`Pattern` (which entries of ``A``, ``B``, ``Q_y``, ``S_y``, ``R_y`` and
``W_k`` are nonzero; the values are arguments):

* ``factor``: the backward Riccati pass over stages ``k1 - 1 .. k0`` (storing
  the gains ``K`` and the factor of ``G``, optionally with the backward
  affine pass of one right-hand side fused in),
* ``backward``: the backward affine pass from stored gains,
* ``forward``: the forward simulation of the optimal input.

Two code shapes, chosen by the pattern's size (:func:`source`):

* **scalar** (two inputs, up to :data:`SCALAR_STATES` states: one 2-DOF pair):
  straight-line code on scalars, the upper triangle of the symmetric ``P``
  only, every product restricted to its structural nonzeros, ``G^{-1}`` of
  the 2 x 2 block written out; the compiler keeps the recursion in registers;
* **rows** (more inputs or states: coupled pairs, 33 states and 6 inputs):
  the products as loops over the rows of ``P`` on flat arrays (one output
  row a loop, so that the compiler vectorises them), ``U = P A`` by one
  transpose of ``A^T P``, ``G = L L^T`` by a Cholesky factor written out,
  ``K = L^{-T} L^{-1} H``. A pivot of that factor that is not positive and
  finite (``G`` not positive definite: the Newton matrix is not, e.g. with a
  nonconvex pose weight) ends the pass at once, and ``factor`` returns the
  stage (``-1`` when every ``G`` was positive definite; :mod:`.riccati` raises
  :class:`~.riccati.Indefinite`). Straight-line code for 33 states took five
  minutes to compile and ran slower (its code no longer fits the
  instruction cache).

``P`` stays exactly symmetric in both. Sign convention: ``K = G^{-1} H`` and
the optimal input is ``-K z - G^{-1} h`` (``h = -r + B^T p``). The factor
allows FMA contraction (``fastmath={'contract'}``, no other fast-math flag).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from types import ModuleType
from typing import NamedTuple

from .codegen import compiled, indent, terms_sum

__all__ = ["SCALAR_STATES", "Kernels", "Pattern", "kernels", "n_gmats", "source"]

Index = tuple[tuple[int, int], ...]

SCALAR_STATES = 16
"""Largest number of states of a two-input pattern generated as straight-line scalar code."""


class Pattern(NamedTuple):
    """The structure the kernels are generated for (every value is an argument)."""

    nz: int
    """Number of states."""
    m: int
    """Number of inputs per stage."""
    a: Index
    """``(row, col)`` of the nonzeros of ``A``, in the order of its value array."""
    b: Index
    """``(row, col)`` of the nonzeros of ``B``, in the order of its value array."""
    qy: Index
    """``(i, j)``, ``i <= j``, of the nonzeros of the symmetric ``Q_y``."""
    sy: Index
    """``(c, j)`` of the nonzeros of ``S_y`` (m x n_z)."""
    w: Index
    """``(i, j)``, ``i <= j``, of the stage state weight's entries, in the order of ``w_state``'s columns."""

    @property
    def scalar(self) -> bool:
        """Whether the kernels are straight-line scalar code (else loops over rows)."""
        return self.m == 2 and self.nz <= SCALAR_STATES


class Kernels(NamedTuple):
    """The compiled passes of one pattern (signatures in :func:`source`)."""

    factor: Callable[..., int]
    backward: Callable[..., None]
    forward: Callable[..., None]
    module: ModuleType
    """The generated module (the compiled step's module imports the passes from it, :mod:`.gen_step`)."""


def n_gmats(pattern: Pattern) -> int:
    """Numbers stored per stage for ``G``: its 3 entries (scalar shape) or its packed Cholesky factor."""
    return 3 if pattern.scalar else pattern.m * (pattern.m + 1) // 2


@functools.lru_cache(maxsize=64)
def kernels(pattern: Pattern) -> Kernels:
    """The compiled kernels of ``pattern``: generated, written and imported once per process."""
    module = compiled(source(pattern), "riccati")
    return Kernels(module.factor, module.backward, module.forward, module)


def source(pattern: Pattern) -> str:
    """Python source of the three kernels for ``pattern`` (see the module docstring).

    ``factor(av, bv, Qy, Sy, Ry, w_state, d_in, k0, k1, P, gains, gmats, store, affine, r, out, p)``:
    ``av``, ``bv`` the values of ``A``, ``B`` in the pattern's order; ``w_state``, ``d_in`` the
    stage weights of stages ``k0 .. k1 - 1``; ``P`` (n_z, n_z) holds ``P_{k1}`` on entry and
    ``P_{k0}`` on exit; with ``store`` the gains go to ``gains[k - k0]`` (m, n_z) and ``G``'s
    numbers to ``gmats[k - k0]``; with ``affine`` the backward affine pass of ``r`` runs alongside
    (``p`` carried, feed-forward terms to ``out``). ``backward(av, bv, gains, gmats, k0, k1, r,
    out, p)`` is that pass from stored gains; ``forward(av, bv, gains, k0, k1, out, z)`` turns
    the feed-forward terms in ``out`` into the solution, state ``z`` carried.

    The rows shape's ``factor`` returns ``-1``, or the stage ``k`` at which ``G`` was found not
    positive definite (a Cholesky pivot not positive or not finite: the pass stops there, ``P``
    and the stored numbers then partial). The scalar shape's returns ``-1`` always: a single
    pair's Newton matrix is positive definite (a convex QP, no pose weight), and its 2 x 2
    inverse is left as it was.
    """
    shape = _Scalar(pattern) if pattern.scalar else _Rows(pattern)
    head = [f'"""Riccati kernels generated by qpwash.solvers.ipm.gen_riccati for {pattern!r}."""', ""]
    head += ["import numpy as np", "from numba import njit", "", ""]
    return "\n".join(head + shape.factor() + ["", ""] + shape.backward() + ["", ""] + shape.forward()) + "\n"


def _sym(i: int, j: int) -> str:
    """The local holding ``P[i, j]`` (upper triangle)."""
    return f"P{min(i, j)}_{max(i, j)}"


_FACTOR = "av, bv, Qy, Sy, Ry, w_state, d_in, k0, k1, P, gains, gmats, store, affine, r, out, p"


class _Shape:
    """What both code shapes share: the pattern's nonzeros by column and row."""

    def __init__(self, pattern: Pattern) -> None:
        self.p = pattern
        nz, m = pattern.nz, pattern.m
        self.a_col: list[list[tuple[int, int]]] = [[] for _ in range(nz)]  # per column j: (entry, row)
        self.a_row: list[list[tuple[int, int]]] = [[] for _ in range(nz)]  # per row i: (entry, column)
        for e, (i, j) in enumerate(pattern.a):
            self.a_col[j].append((e, i))
            self.a_row[i].append((e, j))
        self.b_col: list[list[tuple[int, int]]] = [[] for _ in range(m)]
        self.b_row: list[list[tuple[int, int]]] = [[] for _ in range(nz)]
        for e, (i, c) in enumerate(pattern.b):
            self.b_col[c].append((e, i))
            self.b_row[i].append((e, c))
        self.w_at: dict[tuple[int, int], list[int]] = {}
        for idx, ij in enumerate(pattern.w):
            self.w_at.setdefault(ij, []).append(idx)
        self.load = [f"a{e} = av[{e}]" for e in range(len(pattern.a))]
        self.load += [f"b{e} = bv[{e}]" for e in range(len(pattern.b))]

    def forward_step(self, gain: Callable[[int, int], str]) -> list[str]:
        """One stage of the forward pass: ``u = -out[k] - K z``, ``z <- A z + B u``."""
        nz, m = self.p.nz, self.p.m
        step = []
        for c in range(m):
            terms = [f"{gain(c, j)} * z{j}" for j in range(nz)]
            step.append(f"u{c} = -out[k, {c}] - ({terms_sum(terms)})")
        step += [f"out[k, {c}] = u{c}" for c in range(m)]
        for i in range(nz):
            terms = [f"a{e} * z{j}" for e, j in self.a_row[i]] + [f"b{e} * u{c}" for e, c in self.b_row[i]]
            step.append(f"n{i} = {terms_sum(terms)}")
        step += [f"z{i} = n{i}" for i in range(nz)]
        return step

    def forward(self) -> list[str]:
        nz = self.p.nz
        lines = ["@njit(cache=True)", "def forward(av, bv, gains, k0, k1, out, z):"]
        body = (
            self.load + [f"z{j} = z[{j}]" for j in range(nz)] + ["for k in range(k0, k1):", "    s = k - k0"]
        )
        body += indent(self.forward_step(lambda c, j: f"gains[s, {c}, {j}]"), 1)
        body += [f"z[{j}] = z{j}" for j in range(nz)]
        return lines + indent(body, 1)

    def affine_step(self, gain: Callable[[int, int], str], solve: list[str]) -> list[str]:
        """One stage of the backward affine pass: ``h = -r + B^T p``, ``G^{-1} h``, ``p <- A^T p - K^T h``.

        ``gain(c, j)`` is the source of ``K[c, j]``; ``solve`` the lines of ``out[k] = G^{-1} h``.
        """
        nz, m = self.p.nz, self.p.m
        lines = ["# backward affine pass: feed-forward term to out[k], p updated"]
        for c in range(m):
            lines.append(f"h{c} = -r[k, {c}] + " + terms_sum([f"b{e} * p{i}" for e, i in self.b_col[c]]))
        lines += solve
        for j in range(nz):
            terms = [f"a{e} * p{i}" for e, i in self.a_col[j]]
            gains = " + ".join(f"{gain(c, j)} * h{c}" for c in range(m))
            lines.append(f"n{j} = {terms_sum(terms)} - ({gains})")
        lines += [f"p{j} = n{j}" for j in range(nz)]
        return lines

    def backward(self) -> list[str]:
        nz = self.p.nz
        lines = ["@njit(cache=True)", "def backward(av, bv, gains, gmats, k0, k1, r, out, p):"]
        body = self.load + [f"p{j} = p[{j}]" for j in range(nz)]
        body += ["for k in range(k1 - 1, k0 - 1, -1):", "    s = k - k0"]
        body += indent(
            self.load_g() + self.affine_step(lambda c, j: f"gains[s, {c}, {j}]", self.solve_g()), 1
        )
        body += [f"p[{j}] = p{j}" for j in range(nz)]
        return lines + indent(body, 1)

    def load_g(self) -> list[str]:
        raise NotImplementedError

    def solve_g(self) -> list[str]:
        raise NotImplementedError


class _Scalar(_Shape):
    """Straight-line code on scalars (two inputs, few states)."""

    def load_g(self) -> list[str]:
        return [
            "g00 = gmats[s, 0]",
            "g01 = gmats[s, 1]",
            "g11 = gmats[s, 2]",
            "idet = 1.0 / (g00 * g11 - g01 * g01)",
        ]

    def solve_g(self) -> list[str]:
        return ["out[k, 0] = (g11 * h0 - g01 * h1) * idet", "out[k, 1] = (g00 * h1 - g01 * h0) * idet"]

    def riccati_step(self) -> list[str]:
        nz = self.p.nz
        upper = [(i, j) for i in range(nz) for j in range(i, nz)]
        qy, sy = set(self.p.qy), set(self.p.sy)
        lines = ["# T = P A, W = P B"]
        for i in range(nz):
            for j in range(nz):
                lines.append(f"T{i}_{j} = " + terms_sum([f"{_sym(i, m)} * a{e}" for e, m in self.a_col[j]]))
            for c in range(2):
                lines.append(f"W{i}_{c} = " + terms_sum([f"{_sym(i, m)} * b{e}" for e, m in self.b_col[c]]))
        lines.append("# G = Ry + diag(d) + B' W, H = Sy + W' A, K = G^-1 H")
        b_col = self.b_col
        lines.append("g00 = ry00 + d_in[row, 0] + " + terms_sum([f"b{e} * W{m}_0" for e, m in b_col[0]]))
        lines.append("g01 = ry01 + " + terms_sum([f"b{e} * W{m}_1" for e, m in b_col[0]]))
        lines.append("g11 = ry11 + d_in[row, 1] + " + terms_sum([f"b{e} * W{m}_1" for e, m in b_col[1]]))
        lines.append("idet = 1.0 / (g00 * g11 - g01 * g01)")
        for c in range(2):
            for j in range(nz):
                terms = ([f"s{c}_{j}"] if (c, j) in sy else []) + [
                    f"W{m}_{c} * a{e}" for e, m in self.a_col[j]
                ]
                lines.append(f"H{c}_{j} = " + terms_sum(terms))
        for j in range(nz):
            lines.append(f"K0_{j} = (g11 * H0_{j} - g01 * H1_{j}) * idet")
            lines.append(f"K1_{j} = (g00 * H1_{j} - g01 * H0_{j}) * idet")
        lines.append("# P = Qy + A' T - H' K (+ the stage state weight)")
        for i, j in upper:
            terms = ([f"q{i}_{j}"] if (i, j) in qy else []) + [f"a{e} * T{m}_{j}" for e, m in self.a_col[i]]
            terms += [f"w_state[row, {idx}]" for idx in self.w_at.get((i, j), [])]
            lines.append(f"{_sym(i, j)} = {terms_sum(terms)} - (H0_{i} * K0_{j} + H1_{i} * K1_{j})")
        return lines

    def factor(self) -> list[str]:
        nz = self.p.nz
        upper = [(i, j) for i in range(nz) for j in range(i, nz)]
        state_in = [f"p{j} = p[{j}]" for j in range(nz)]
        body = self.load + [f"q{i}_{j} = Qy[{i}, {j}]" for i, j in sorted(set(self.p.qy))]
        body += [f"s{c}_{j} = Sy[{c}, {j}]" for c, j in sorted(set(self.p.sy))]
        body += ["ry00 = Ry[0, 0]", "ry01 = Ry[0, 1]", "ry11 = Ry[1, 1]"]
        body += [f"{_sym(i, j)} = P[{i}, {j}]" for i, j in upper]
        body += [f"p{j} = 0.0" for j in range(nz)] + ["if affine:", *indent(state_in, 1)]
        body += ["for k in range(k1 - 1, k0 - 1, -1):", "    row = k - k0"]
        body += indent(self.riccati_step(), 1)
        store = [f"gains[row, {c}, {j}] = K{c}_{j}" for c in range(2) for j in range(nz)]
        store += ["gmats[row, 0] = g00", "gmats[row, 1] = g01", "gmats[row, 2] = g11"]
        body += indent(["if store:"], 1) + indent(store, 2)
        affine = self.affine_step(lambda c, j: f"K{c}_{j}", self.solve_g())
        body += indent(["if affine:"], 1) + indent(affine, 2)
        body += [f"P[{i}, {j}] = {_sym(i, j)}" for i, j in upper]
        body += [f"P[{j}, {i}] = {_sym(i, j)}" for i, j in upper if i != j]
        body += ["if affine:", *indent([f"p[{j}] = p{j}" for j in range(nz)], 1)]
        body += ["return -1"]  # as the rows shape's (which checks its pivots): no stage failed
        return ["@njit(cache=True, fastmath={'contract'})", f"def factor({_FACTOR}):", *indent(body, 1)]


class _Rows(_Shape):
    """Loops over the rows of ``P`` on flat arrays (many inputs or states).

    Each loop runs over the entries ``j`` of rows: the products with ``A`` and ``B`` are one
    statement a row (their nonzeros written out), a loop stores one array and reads a few, so
    that the compiler vectorises it with few alias checks. ``p`` and ``z`` of the affine and
    forward passes are arrays too.
    """

    def load_g(self) -> list[str]:
        m = self.p.m
        lines = [f"L{i}_{j} = gmats[s, {i * (i + 1) // 2 + j}]" for i in range(m) for j in range(i + 1)]
        return lines + [f"iL{i} = 1.0 / L{i}_{i}" for i in range(m)]

    def solve_g(self) -> list[str]:
        """``out[k] = G^{-1} h = L^{-T} L^{-1} h``."""
        m = self.p.m
        lines = []
        for i in range(m):
            lines.append(f"e{i} = (h{i}" + "".join(f" - L{i}_{q} * e{q}" for q in range(i)) + f") * iL{i}")
        for i in range(m - 1, -1, -1):
            lines.append(
                f"f{i} = (e{i}" + "".join(f" - L{q}_{i} * f{q}" for q in range(i + 1, m)) + f") * iL{i}"
            )
        return lines + [f"out[k, {c}] = f{c}" for c in range(m)]

    def affine(self, gains: str, offset: str) -> list[str]:
        """One stage of the backward affine pass on the array ``p`` (the gains at ``gains[offset:]``)."""
        nz, m = self.p.nz, self.p.m
        lines = [
            f"h{c} = -r[k, {c}] + " + terms_sum([f"b{e} * p[{i}]" for e, i in self.b_col[c]])
            for c in range(m)
        ]
        lines += self.solve_g()
        lines += [
            "for j in range(nzr):",
            "    q_[j] = -(" + " + ".join(f"{gains}[{offset} + {c * nz} + j] * h{c}" for c in range(m)) + ")",
        ]
        for j in range(nz):
            if self.a_col[j]:
                lines.append(f"q_[{j}] += " + " + ".join(f"a{e} * p[{i}]" for e, i in self.a_col[j]))
        return [*lines, "for j in range(nzr):", "    p[j] = q_[j]"]

    def riccati_step(self) -> list[str]:
        nz, m = self.p.nz, self.p.m
        a_col, b_col = self.a_col, self.b_col
        L = ["# T = A' P, V = B' P (rows); U = T' = P A; H = Sy + B' U; P <- A' U"]
        L.append("for j in range(nzr):")
        L += [
            f"    T[{c * nz} + j] = " + terms_sum([f"a{e} * P_[{r * nz} + j]" for e, r in a_col[c]])
            for c in range(nz)
        ]
        L.append("for j in range(nzr):")
        L += [
            f"    V[{c * nz} + j] = " + terms_sum([f"b{e} * P_[{r * nz} + j]" for e, r in b_col[c]])
            for c in range(m)
        ]
        L += [
            "for i in range(nzr):",
            "    for j in range(nzr):",
            f"        U[i * {nz} + j] = T[j * {nz} + i]",
        ]
        L.append("for j in range(nzr):")
        L += [
            f"    H[{c * nz} + j] = " + terms_sum([f"b{e} * U[{r * nz} + j]" for e, r in b_col[c]])
            for c in range(m)
        ]
        L += [f"H[{c * nz + j}] += s{c}_{j}" for c, j in sorted(set(self.p.sy))]
        L.append("# G = Ry + diag(d) + B' V' = L L'")
        for c in range(m):
            for d in range(c, m):
                terms = [f"ry{c}_{d}"] + ([f"d_in[row, {c}]"] if c == d else [])
                terms += [f"b{e} * V[{d * nz + r}]" for e, r in b_col[c]]
                L.append(f"G{c}_{d} = " + terms_sum(terms))
        for i in range(m):
            for j in range(i + 1):
                t = f"G{j}_{i}" + "".join(f" - L{i}_{q} * L{j}_{q}" for q in range(j))
                if i == j:  # a pivot that is not positive (or not finite): G is not positive definite
                    L += [f"piv = {t}", "if not (piv > 0.0 and piv < np.inf):", "    return k"]
                    L += [f"L{i}_{i} = np.sqrt(piv)", f"iL{i} = 1.0 / L{i}_{i}"]
                else:
                    L.append(f"L{i}_{j} = ({t}) * iL{j}")
        L.append("# Y = L^-1 H, K = L^-T Y")
        L.append("for j in range(nzr):")
        for i in range(m):
            t = f"H[{i * nz} + j]" + "".join(f" - L{i}_{q} * y{q}" for q in range(i))
            L += [f"    y{i} = ({t}) * iL{i}", f"    Y[{i * nz} + j] = y{i}"]
        for i in range(m - 1, -1, -1):
            t = f"y{i}" + "".join(f" - L{q}_{i} * x{q}" for q in range(i + 1, m))
            L += [f"    x{i} = ({t}) * iL{i}", f"    Kb[ko + {i * nz} + j] = x{i}"]
        L.append("for j in range(nzr):")
        L += [
            f"    P_[{c * nz} + j] = " + terms_sum([f"a{e} * U[{r * nz} + j]" for e, r in a_col[c]])
            for c in range(nz)
        ]
        L.append(
            "# P -= Y' Y, its upper triangle mirrored (exactly symmetric), plus Qy and the stage state weight"
        )
        rank = " + ".join(f"yi[{c}] * Y[{c * nz} + j]" for c in range(m))
        L += ["for i in range(nzr):", f"    for c in range({m}):", f"        yi[c] = Y[c * {nz} + i]"]
        L += ["    for j in range(nzr):", f"        P_[i * {nz} + j] -= {rank}"]
        L += [
            "for i in range(nzr):",
            "    for j in range(i):",
            f"        P_[i * {nz} + j] = P_[j * {nz} + i]",
        ]
        entries: dict[tuple[int, int], list[str]] = {}
        for i, j in sorted(set(self.p.qy)):
            entries.setdefault((i, j), []).append(f"q{i}_{j}")
        for ij, cols in self.w_at.items():
            entries.setdefault(ij, []).extend(f"w_state[row, {idx}]" for idx in cols)
        for (i, j), terms in sorted(entries.items()):
            L.append(f"P_[{i * nz + j}] += " + " + ".join(terms))
            if i != j:
                L.append(f"P_[{j * nz + i}] = P_[{i * nz + j}]")
        return L

    def factor(self) -> list[str]:
        nz, m = self.p.nz, self.p.m
        body = self.load + [f"ry{c}_{d} = Ry[{c}, {d}]" for c in range(m) for d in range(c, m)]
        body += [f"q{i}_{j} = Qy[{i}, {j}]" for i, j in sorted(set(self.p.qy))]
        body += [f"s{c}_{j} = Sy[{c}, {j}]" for c, j in sorted(set(self.p.sy))]
        body += ["nzr = P.shape[0]", f"yi = np.empty({m})", f"q_ = np.empty({nz})"]
        body += [f"{x} = np.empty({nz * nz})" for x in ("P_", "T", "U")]
        body += [f"{x} = np.empty({m * nz})" for x in ("V", "H", "Y", "K")]
        body += ["for i in range(nzr):", "    for j in range(nzr):", f"        P_[i * {nz} + j] = P[i, j]"]
        body += ["Gf = gains.reshape(-1)", "Kb = Gf if store else K"]
        body += [
            "for k in range(k1 - 1, k0 - 1, -1):",
            "    row = k - k0",
            f"    ko = row * {m * nz} if store else 0",
        ]
        body += indent(self.riccati_step(), 1)
        store = [f"gmats[row, {i * (i + 1) // 2 + j}] = L{i}_{j}" for i in range(m) for j in range(i + 1)]
        body += indent(["if store:"], 1) + indent(store, 2)
        body += indent(["if affine:"], 1) + indent(self.affine("Kb", "ko"), 2)
        body += ["for i in range(nzr):", "    for j in range(nzr):", f"        P[i, j] = P_[i * {nz} + j]"]
        body += ["return -1"]
        return ["@njit(cache=True, fastmath={'contract'})", f"def factor({_FACTOR}):", *indent(body, 1)]

    def backward(self) -> list[str]:
        lines = ["@njit(cache=True)", "def backward(av, bv, gains, gmats, k0, k1, r, out, p):"]
        body = [*self.load, "nzr = p.shape[0]", f"q_ = np.empty({self.p.nz})", "Gf = gains.reshape(-1)"]
        body += [
            "for k in range(k1 - 1, k0 - 1, -1):",
            "    s = k - k0",
            f"    ko = s * {self.p.m * self.p.nz}",
        ]
        body += indent(self.load_g() + self.affine("Gf", "ko"), 1)
        return lines + indent(body, 1)

    def forward(self) -> list[str]:
        nz, m = self.p.nz, self.p.m
        lines = ["@njit(cache=True)", "def forward(av, bv, gains, k0, k1, out, z):"]
        body = [*self.load, "nzr = z.shape[0]", f"q_ = np.empty({nz})"]
        step = []
        for c in range(m):
            step += [f"u{c} = -out[k, {c}]", "for j in range(nzr):", f"    u{c} -= gains[s, {c}, j] * z[j]"]
        step += [f"out[k, {c}] = u{c}" for c in range(m)]
        for i in range(nz):
            terms = [f"a{e} * z[{j}]" for e, j in self.a_row[i]] + [f"b{e} * u{c}" for e, c in self.b_row[i]]
            step.append(f"q_[{i}] = {terms_sum(terms)}")
        step += ["for j in range(nzr):", "    z[j] = q_[j]"]
        body += ["for k in range(k0, k1):", "    s = k - k0", *indent(step, 1)]
        return lines + indent(body, 1)
