r"""The compiled sweeps over the rows of a stage structure, generated for its row pattern (numba).

The rows act on the limited quantities of each pair ``p`` at each sample ``k``,
``y_k = (theta_dot, a, theta, v, d)`` with

.. math::
    \theta_{k+1} = \theta_k + \Delta t\,\dot\theta_k, \quad
    v_{k+1} = v_k + \Delta t\, a_k, \quad
    d_{k+1} = d_k + \Delta t\, v_k + \tfrac12 \Delta t^2 a_k

from the pair's start ``p0 = (theta, v, d)`` (the operator form's ``M`` and
``L``), and on the pose ``q(k)`` that coupled rows read (``F_k q(k)``, each pose
coordinate a signed ``theta`` or ``d`` of one pair). Columns: each pair's
limited quantities (a quantity with a finite limit), pair by pair, then the
coupled rows. Rows of ``theta, v, d`` and the coupled rows at ``k = 0`` are
constant (the start) and left out; with a terminal condition the stage after
the last input has rows too (``theta``, ``d`` and the coupled rows there).

Every sweep runs the sums on the fly (forward) or their adjoint (backward), so
no limited quantity of a direction is ever stored. The sums are kept in the
units ``theta / dt``, ``v / dt``, ``d / dt^2``, where they need no product,

.. math::
    T_{k+1} = T_k + \dot\theta_k, \quad V_{k+1} = V_k + a_k, \quad
    D_{k+1} = D_k + V_k + a_k / 2,

and a value is one product away (``theta = dt T``, ``d = dt^2 D``). The
iterate's own sums are compensated (Neumaier, ``D`` taking ``V``'s compensation
too), so each is exact up to the compensation's own rounding and a recomputed
slack to the spacing at its bound, at any N: a product ``dt a`` inside a sum
rounds at every sample and ``d`` integrates that twice (``eps dt^2 N^1.5 |a|``,
the size of the old rounding floor). A direction's sums (``j``, ``k``: plain)
keep the arithmetic of the Riccati recursion's kinematic states, in SI units
(``d += dt v + dt^2 a / 2``), so that a multiplier step sees the ``C du`` the
Newton system solved with (product-free sums there left a dual residual some
five decades larger after the first full step of an N = 3e5 ride). For an iterate ``u`` (slacks
``s_l = y - lo``, ``s_h = hi - y``, recomputed in every sweep) and a Newton
direction ``du``,

.. math::
    \Delta s_l = C \Delta u, \quad \Delta s_h = -C \Delta u, \quad
    \Delta z = -(r_c + z \Delta s) / s,

with ``r_c = s z`` for the predictor and ``r_c = s z + \Delta s^a \Delta z^a
- \sigma\mu`` for the corrector (``^a``: the predictor's steps, recomputed from
``du_aff``); the centring target of a row is ``max(sigma mu, z floor[c])``.

What is generated (:class:`RowPattern`): the number of pairs (each pair's sums
are scalars of its own), the pose coordinates the coupled rows read, whether
the coupled rows change from sample to sample, and whether there is a terminal
stage. Each pair's columns are a loop over a table (``cols``: quantity, first
constrained sample, column in the state weights, column among the rows that are
not input rows), as one kernel serves every set of finite limits.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from types import ModuleType
from typing import NamedTuple

from .codegen import compiled, indent

__all__ = ["MODE_MAX_STEP", "MODE_MU", "MODE_RHS", "MODE_UPDATE", "RowPattern", "kernels", "source"]

MODE_MAX_STEP = 0
"""``sweep`` returns the largest primal and dual steps to the boundary."""
MODE_MU = 1
"""``sweep`` returns ``sum (s + a ds)(z + a dz)`` for the step ``a``."""
MODE_UPDATE = 2
"""``sweep`` adds ``a dz`` to the multipliers."""
MODE_RHS = 3
"""``sweep`` writes the corrector weights ``(ds_h dz_h - sigma mu)/s_h - (ds_l dz_l - sigma mu)/s_l``."""

_STATE = {2: "t", 4: "d"}
_LS = "ls = 1 if lim.shape[0] > 1 else 0"
"""The stride of ``lim`` over the row samples: one row of limits for all, or a row per row sample."""


class RowPattern(NamedTuple):
    """What the row kernels are generated for (the columns and every value are arguments)."""

    n_pairs: int
    """Number of pairs."""
    pose: tuple[tuple[int, int, int, float], ...] = ()
    """Per pose coordinate the coupled rows read: ``(coordinate, pair, quantity 2 or 4, sign)``."""
    per_sample: bool = False
    """Whether ``F``, ``lo``, ``hi`` have a row per row sample (else one row for all)."""
    terminal: bool = False
    """Whether the stage after the last input has rows (``theta``, ``d``, the coupled rows)."""


@functools.lru_cache(maxsize=64)
def kernels(pattern: RowPattern) -> ModuleType:
    """The compiled kernels of ``pattern``: generated, written and imported once per process."""
    return compiled(source(pattern), "rows")


def source(pattern: RowPattern) -> str:
    """Python source of the kernels for ``pattern``.

    Common arguments: ``u`` (n, m) the iterate (``m = 2 x pairs``), ``dt``, ``p0`` (pairs, 3),
    ``span`` (pairs, 2) each pair's first and last + 1 column, ``cols`` (pair rows, 4) each pair
    row's quantity, first constrained sample, state-weight column and column among the rows
    that are not input rows, ``zl``, ``zh`` (n + terminal, rows) the multipliers, ``lim`` (1 or
    n + terminal, pair rows) the limits (one row for every sample, or a row per row sample: a
    window's limits graded along it), ``F`` (1 or rows, m_c, 6), ``lo``, ``hi`` (1 or rows, m_c) the
    coupled rows.

    * ``values(u, dt, p0, span, cols, F, out)``: every row's value at every row sample;
    * ``merit(u, dt, p0, span, cols, zl, zh, lim, F, lo, hi) -> (s'z, min s)`` over the rows;
    * ``centre(u, dt, p0, span, cols, zl, zh, lim, F, lo, hi)``: ``z = 1 / s`` on every row (others
      untouched);
    * ``sweep(mode, du, dua, corr, smu, alpha, u, dt, p0, span, cols, zl, zh, lim, F, lo, hi,
      floor, g, out)`` (``MODE_*``; :data:`MODE_RHS` adds the input rows' corrector weights to
      ``g`` and writes the other rows' into ``out``, (n + terminal, other rows));
    * ``sigma(u, dt, span, cols, zl, zh, lim, F, lo, hi, k0, kin0, d_in, w_state)`` adds the
      barrier weights ``z_l/s_l + z_h/s_h`` of the stages ``k0 ..`` (the terminal stage included
      when reached) to ``d_in`` (inputs) and ``w_state`` (each state row's column, then the
      coupled rows' pose block ``(a, b)``, ``a <= b`` in ``pose`` order), from the sums' state
      ``kin0`` at ``k0`` (:func:`kinematics_at`);
    * ``kinematics_at(u, dt, step, p0, out)``: each pair's sums and compensations at ``j step``;
    * ``end_state(u, dt, p0, out)``: each pair's sums and compensations after the last input;
    * ``adjoint_add(w, w_minus, minus, dt, span, cols, F, out)``: ``out += C^T w`` (or
      ``C^T (w - w_minus)``);
    * ``adjoint_other(w, dt, span, cols, F, out)``: ``out += C^T w`` of the rows that are not
      input rows (``w`` in the layout of ``sweep``'s ``out``).
    """
    return _Source(pattern).text()


_Body = Callable[[str, str, str, str, str, str, bool], list[str]]
"""``body(k, col, y, dy, dya, bounds, pair_row)``: one row's code (``bounds``: ``lim`` or coupled)."""


class _Source:
    """The generated module's text for one pattern."""

    def __init__(self, pattern: RowPattern) -> None:
        self.p = pattern
        self.P = pattern.n_pairs

    # ------------------------------------------------------------------ one sample
    def pose_lines(self, prefixes: tuple[str, ...]) -> list[str]:
        """The pose coordinates the coupled rows read, from the sums (``i``: the iterate's; ``j``, ``k``)."""
        lines = []
        for j, p, q, sign in self.p.pose:
            s = _STATE[q]
            for prefix in prefixes:
                if prefix == "i":  # the iterate's sums: theta / dt, d / dt^2
                    value = f"({'dt' if q == 2 else 'dt2'} * (i{s}{p} + c{s}{p}))"
                else:  # a direction's: in SI units
                    value = f"{prefix}{s}{p}"
                lines.append(f"q{prefix}{j} = {sign!r} * {value}")
        return lines

    def coupled_value(self, prefix: str, kf: str) -> str:
        return "(" + " + ".join(f"F[{kf}, i, {j}] * q{prefix}{j}" for j, _, _, _ in self.p.pose) + ")"

    def sample(
        self, body: _Body, prefixes: tuple[str, ...], k: str = "k", terminal: bool = False
    ) -> list[str]:
        """One sample's rows: each pair's columns (a loop over its table), then the coupled rows."""
        kf = ("n" if self.p.per_sample else "0") if terminal else ("k" if self.p.per_sample else "0")
        lines: list[str] = []
        for p in range(self.P):
            if not terminal:
                lines += [f"x{p}0 = u[{k}, {2 * p}]", f"x{p}1 = u[{k}, {2 * p + 1}]"]
            y = f"_pick(q, x{p}0, x{p}1, dt * (it{p} + ct{p}), dt * (iv{p} + cv{p}), dt2 * (id{p} + cd{p}))"
            dy = f"_pick(q, a{p}0, a{p}1, jt{p}, jv{p}, jd{p})"
            dya = f"_pick(q, b{p}0, b{p}1, kt{p}, kv{p}, kd{p})"
            skip = "q != 2 and q != 4" if terminal else f"{k} < cols[c, 1]"
            loop = [f"pp = {p}", f"for c in range(span[{p}, 0], span[{p}, 1]):", "    q = cols[c, 0]"]
            loop += [f"    if {skip}:", "        continue"]
            lines += loop + indent(body(k, "c", y, dy, dya, "lim", True), 1)
        if self.p.pose:
            col = "nc + i"
            block = [*self.pose_lines(prefixes), "for i in range(mc):"]
            rows = body(
                k,
                col,
                self.coupled_value("i", kf),
                self.coupled_value("j", kf),
                self.coupled_value("k", kf),
                kf,
                False,
            )
            block += indent(rows, 1)
            lines += block if terminal else [f"if {k} > 0:", *indent(block, 1)]
        return lines

    @staticmethod
    def slacks(k: str, bounds: str, pair_row: bool, col: str) -> list[str]:
        if pair_row:
            return [f"sl = y + lim[{k} * ls, {col}]", f"sh = lim[{k} * ls, {col}] - y"]
        return [f"sl = y - lo[{bounds}, i]", f"sh = hi[{bounds}, i] - y"]

    # ------------------------------------------------------------------ the running sums
    def start_sums(self, prefixes: tuple[str, ...]) -> list[str]:
        lines = []
        for p in range(self.P):
            if "i" in prefixes:
                lines += [f"it{p} = p0[{p}, 0] / dt", f"iv{p} = p0[{p}, 1] / dt", f"id{p} = p0[{p}, 2] / dt2"]
                lines += [f"ct{p} = 0.0", f"cv{p} = 0.0", f"cd{p} = 0.0"]
            for prefix in prefixes:
                if prefix != "i":
                    lines += [f"{prefix}t{p} = 0.0", f"{prefix}v{p} = 0.0", f"{prefix}d{p} = 0.0"]
        return lines

    def advance(self, prefix: str) -> list[str]:
        """One sample of the sums ``prefix`` (``i``: the iterate's, compensated) of every pair."""
        src = {"i": "x", "j": "a", "k": "b"}[prefix]
        lines = []
        for p in range(self.P):
            a0, a1 = f"{src}{p}0", f"{src}{p}1"
            if prefix == "i":  # no product: each add is exact up to the compensation's own rounding
                lines += [
                    f"id{p}, cd{p} = _add(id{p}, cd{p}, iv{p})",
                    f"cd{p} += cv{p}",
                    f"id{p}, cd{p} = _add(id{p}, cd{p}, 0.5 * {a1})",
                    f"it{p}, ct{p} = _add(it{p}, ct{p}, {a0})",
                    f"iv{p}, cv{p} = _add(iv{p}, cv{p}, {a1})",
                ]
            else:
                lines += [  # a direction's: as the Riccati recursion's kinematic states, in SI units
                    f"{prefix}d{p} += dt * {prefix}v{p} + h * {a1}",
                    f"{prefix}t{p} += dt * {a0}",
                    f"{prefix}v{p} += dt * {a1}",
                ]
        return lines

    def loop(self, body: _Body, prefixes: tuple[str, ...]) -> list[str]:
        """The forward loop over the samples (sums ``prefixes``), then the terminal stage's rows."""
        inner: list[str] = []
        if "j" in prefixes:
            inner += [f"a{p}{q} = du[k, {2 * p + q}]" for p in range(self.P) for q in range(2)]
            inner += [f"b{p}{q} = dua[k, {2 * p + q}]" for p in range(self.P) for q in range(2)]
        inner += self.sample(body, prefixes)
        inner += self.advance("i")
        if "j" in prefixes:
            inner += [*self.advance("j"), "if corr:", *indent(self.advance("k"), 1)]
        lines = ["for k in range(n):", *indent(inner, 1)]
        if self.p.terminal:
            lines += self.sample(body, prefixes, "n", terminal=True)
        return lines

    def head(self, name: str, args: str, prefixes: tuple[str, ...], extra: list[str]) -> list[str]:
        pre = [
            "n = u.shape[0]",
            "nc = cols.shape[0]",
            "mc = F.shape[1]",
            "dt2 = dt * dt",
            "h = 0.5 * dt * dt",
        ]
        pre += extra
        return ["@njit(cache=True)", f"def {name}({args}):", *indent(pre + self.start_sums(prefixes), 1)]

    # ------------------------------------------------------------------ kernels
    def values(self) -> list[str]:
        def body(k: str, col: str, y: str, dy: str, dya: str, bounds: str, pair_row: bool) -> list[str]:
            return [f"out[{k}, {col}] = {y}"]

        head = self.head("values", "u, dt, p0, span, cols, F, out", ("i",), ["out[:, :] = 0.0"])
        return head + indent(self.loop(body, ("i",)), 1)

    def merit(self) -> list[str]:
        def body(k: str, col: str, y: str, dy: str, dya: str, bounds: str, pair_row: bool) -> list[str]:
            return [
                f"y = {y}",
                *self.slacks(k, bounds, pair_row, col),
                f"comp += sl * zl[{k}, {col}] + sh * zh[{k}, {col}]",
                "smin = min(smin, sl, sh)",
            ]

        args = "u, dt, p0, span, cols, zl, zh, lim, F, lo, hi"
        head = self.head("merit", args, ("i",), ["comp = 0.0", "smin = np.inf", _LS])
        return head + indent([*self.loop(body, ("i",)), "return comp, smin"], 1)

    def centre(self) -> list[str]:
        def body(k: str, col: str, y: str, dy: str, dya: str, bounds: str, pair_row: bool) -> list[str]:
            return [
                f"y = {y}",
                *self.slacks(k, bounds, pair_row, col),
                f"zl[{k}, {col}] = 1.0 / max(sl, tiny)",
                f"zh[{k}, {col}] = 1.0 / max(sh, tiny)",
            ]

        args = "u, dt, p0, span, cols, zl, zh, lim, F, lo, hi"
        head = self.head("centre", args, ("i",), ["tiny = np.finfo(np.float64).tiny", _LS])
        return head + indent(self.loop(body, ("i",)), 1)

    def sweep(self) -> list[str]:
        def body(k: str, col: str, y: str, dy: str, dya: str, bounds: str, pair_row: bool) -> list[str]:
            rhs = ["    w_ = (-cdu * dzh - th_) / sh - (cdu * dzl - tl) / sl"]
            if pair_row:
                p_col = "2 * pp + q"
                rhs += [
                    "    if q < 2:",
                    f"        g[{k}, {p_col}] += w_",
                    "    else:",
                    f"        out[{k}, cols[c, 3]] = w_",
                ]
            else:
                rhs += [f"    out[{k}, n_other + i] = w_"]
            return [
                f"y = {y}",
                *self.slacks(k, bounds, pair_row, col),
                f"z_l = zl[{k}, {col}]",
                f"z_h = zh[{k}, {col}]",
                f"cdu = {dy}",
                "rl = sl * z_l",
                "rh = sh * z_h",
                f"tl = max(smu, z_l * floor[{col}])",
                f"th_ = max(smu, z_h * floor[{col}])",
                "if corr:",
                f"    cda = {dya}",
                "    rl += cda * (-z_l - z_l * cda / sl) - tl",
                "    rh += -cda * (-z_h + z_h * cda / sh) - th_",
                "dzl = (-rl - z_l * cdu) / sl",
                "dzh = (-rh + z_h * cdu) / sh",
                "if mode == 0:",
                "    # Selects, not branches, on the signs (random along k: unpredictable); same numbers.",
                "    if cdu != 0.0:",
                "        r0 = min(r0, (-sl if cdu < 0.0 else sh) / cdu)",
                "    r1 = min(r1, _ratio(z_l, dzl), _ratio(z_h, dzh))",
                "elif mode == 1:",
                "    r0 += (sl + alpha * cdu) * (z_l + alpha * dzl) + (sh - alpha * cdu) * "
                "(z_h + alpha * dzh)",
                "elif mode == 2:",
                f"    zl[{k}, {col}] = z_l + alpha * dzl",
                f"    zh[{k}, {col}] = z_h + alpha * dzh",
                "else:  # MODE_RHS, called with the predictor's du",
                *rhs,
            ]

        args = "mode, du, dua, corr, smu, alpha, u, dt, p0, span, cols, zl, zh, lim, F, lo, hi, floor, g, out"
        extra = [
            "r0 = np.inf",
            "r1 = np.inf",
            "if mode == 1:",
            "    r0 = 0.0",
            "    r1 = 0.0",
            "n_other = out.shape[1] - mc",
            _LS,
        ]
        head = self.head("sweep", args, ("i", "j", "k"), extra)
        return head + indent([*self.loop(body, ("i", "j", "k")), "return r0, r1"], 1)

    def sigma(self) -> list[str]:
        n_pose = len(self.p.pose)
        block = [(a, b) for a in range(n_pose) for b in range(a, n_pose)]

        def body(k: str, col: str, y: str, dy: str, dya: str, bounds: str, pair_row: bool) -> list[str]:
            lines = [f"y = {y}"]
            if pair_row:
                bound = f"lim[{k} * ls, {col}]"
                lines += [f"sg = zl[{k}, {col}] / (y + {bound}) + zh[{k}, {col}] / ({bound} - y)"]
                return [
                    *lines,
                    "if q < 2:",
                    "    d_in[r, 2 * pp + q] += sg",
                    "else:",
                    "    w_state[r, cols[c, 2]] += sg",
                ]
            lines += [*self.slacks(k, bounds, False, col), f"sg = zl[{k}, {col}] / sl + zh[{k}, {col}] / sh"]
            for idx, (a, b) in enumerate(block):
                (ja, _, _, sa), (jb, _, _, sb) = self.p.pose[a], self.p.pose[b]
                lines.append(
                    f"w_state[r, n_rows + {idx}] += {sa * sb!r} * F[{bounds}, i, {ja}] * sg"
                    f" * F[{bounds}, i, {jb}]"
                )
            return lines

        pre = []
        for p in range(self.P):
            pre += [
                f"{name}{p} = kin0[{6 * p + i}]"
                for i, name in enumerate(("it", "iv", "id", "ct", "cv", "cd"))
            ]
        pre.append(f"n_rows = w_state.shape[1] - {len(block)}")
        loop = ["for r in range(d_in.shape[0]):", "    k = k0 + r", "    if k < n:"]
        loop += indent(self.sample(body, ("i",)) + self.advance("i"), 2)
        if self.p.terminal:
            loop += ["    else:", *indent(self.sample(body, ("i",), "n", terminal=True), 2)]
        args = "u, dt, span, cols, zl, zh, lim, F, lo, hi, k0, kin0, d_in, w_state"
        head = ["@njit(cache=True)", f"def sigma({args}):"]
        body_lines = ["n = u.shape[0]", "nc = cols.shape[0]", "mc = F.shape[1]", "dt2 = dt * dt", _LS]
        body_lines += pre
        return head + indent(body_lines + loop, 1)

    def kinematics_at(self) -> list[str]:
        store = ["if k % step == 0:", "    j = k // step"]
        for p in range(self.P):
            for i, name in enumerate(("it", "iv", "id", "ct", "cv", "cd")):
                store.append(f"    out[j, {6 * p + i}] = {name}{p}")
        loop = ["for k in range(n):", *indent(store, 1)]
        loop += indent([f"x{p}{q} = u[k, {2 * p + q}]" for p in range(self.P) for q in range(2)], 1)
        loop += indent(self.advance("i"), 1)
        head = ["@njit(cache=True)", "def kinematics_at(u, dt, step, p0, out):"]
        return head + indent(["n = u.shape[0]", "dt2 = dt * dt", *self.start_sums(("i",)), *loop], 1)

    def end_state(self) -> list[str]:
        loop = ["for k in range(u.shape[0]):"]
        loop += indent([f"x{p}{q} = u[k, {2 * p + q}]" for p in range(self.P) for q in range(2)], 1)
        loop += indent(self.advance("i"), 1)
        for p in range(self.P):
            loop += [
                f"out[{6 * p + i}] = {name}{p}" for i, name in enumerate(("it", "iv", "id", "ct", "cv", "cd"))
            ]
        head = ["@njit(cache=True)", "def end_state(u, dt, p0, out):"]
        return head + indent(["dt2 = dt * dt", *self.start_sums(("i",)), *loop], 1)

    def adjoint(self, name: str, other: bool) -> list[str]:
        """``out += C^T w``: backward sums ``lt, lv, ld`` per pair (the adjoint of the forward sums).

        ``other``: ``w`` holds only the rows that are not input rows (``sweep``'s ``out``).
        """
        P = self.P

        def read(col: str, coupled: bool) -> str:
            if other:
                return f"w[k_, {'n_other + i' if coupled else 'cols[c, 3]'}]"
            return f"(w[k_, {col}] - w_minus[k_, {col}] if minus else w[k_, {col}])"

        def sample(terminal: bool) -> list[str]:
            kf = ("n" if self.p.per_sample else "0") if terminal else ("k_" if self.p.per_sample else "0")
            lines = [f"w{s}{p} = 0.0" for p in range(P) for s in "tvd"]
            for p in range(P):
                skip = "q != 2 and q != 4" if terminal else "k_ < cols[c, 1]"
                if other:
                    skip += " or q < 2"
                loop = [
                    f"for c in range(span[{p}, 0], span[{p}, 1]):",
                    "    q = cols[c, 0]",
                    f"    if {skip}:",
                    "        continue",
                ]
                loop += [f"    x = {read('c', False)}"]
                loop += ["    if q == 0:", f"        g{p}0 += x", "    elif q == 1:", f"        g{p}1 += x"]
                loop += [
                    "    elif q == 2:",
                    f"        wt{p} += x",
                    "    elif q == 3:",
                    f"        wv{p} += x",
                    "    else:",
                    f"        wd{p} += x",
                ]
                lines += loop
            if self.p.pose:
                block = [f"s{j} = 0.0" for j, _, _, _ in self.p.pose]
                inner = [f"x = {read('nc + i', True)}"] + [
                    f"s{j} += F[{kf}, i, {j}] * x" for j, _, _, _ in self.p.pose
                ]
                block += ["for i in range(mc):", *indent(inner, 1)]
                block += [f"w{'t' if q == 2 else 'd'}{p} += {sign!r} * s{j}" for j, p, q, sign in self.p.pose]
                lines += block if terminal else ["if k_ > 0:", *indent(block, 1)]
            return lines

        pre = ["n = out.shape[0]", "nc = cols.shape[0]", "mc = F.shape[1]", "h = 0.5 * dt * dt"]
        if other:
            pre.append("n_other = w.shape[1] - mc")
        pre += [f"l{s}{p} = 0.0" for p in range(P) for s in "tvd"]
        if self.p.terminal:
            pre += ["k_ = n"] + [f"g{p}{q} = 0.0" for p in range(P) for q in range(2)] + sample(True)
            pre += [f"lt{p} += wt{p}" for p in range(P)] + [f"ld{p} += wd{p}" for p in range(P)]
        inner: list[str] = []
        for p in range(P):
            inner += [f"g{p}0 = dt * lt{p}", f"g{p}1 = dt * lv{p} + h * ld{p}"]
        inner += sample(False)
        for p in range(P):
            inner += [f"out[k_, {2 * p}] += g{p}0", f"out[k_, {2 * p + 1}] += g{p}1"]
            inner += [f"lv{p} += dt * ld{p} + wv{p}", f"lt{p} += wt{p}", f"ld{p} += wd{p}"]
        args = "w, dt, span, cols, F, out" if other else "w, w_minus, minus, dt, span, cols, F, out"
        body = [*pre, "for k_ in range(n - 1, -1, -1):", *indent(inner, 1)]
        return ["@njit(cache=True)", f"def {name}({args}):", *indent(body, 1)]

    def text(self) -> str:
        head = [
            f'"""Row sweeps generated by qpwash.solvers.ipm.gen_rows for {self.p!r}."""',
            "",
            "import numpy as np",
            "from numba import njit",
            "",
            "",
            "@njit(cache=True, inline='always')",
            "def _pick(q, a0, a1, th, v, d):",
            "    if q == 0:",
            "        return a0",
            "    if q == 1:",
            "        return a1",
            "    if q == 2:",
            "        return th",
            "    if q == 3:",
            "        return v",
            "    return d",
            "",
            "",
            "@njit(cache=True, inline='always')",
            "def _add(s, c, x):",
            '    """Neumaier\'s compensated ``s + x``: the new sum and compensation."""',
            "    t = s + x",
            "    if abs(s) >= abs(x):",
            "        c += (s - t) + x",
            "    else:",
            "        c += (x - t) + s",
            "    return t, c",
            "",
            "",
            "@njit(cache=True, inline='always')",
            "def _ratio(z, dz):",
            '    """``-z / dz`` where ``dz < 0`` (the step to ``z = 0``), else ``inf``; no branch."""',
            "    neg = dz < 0.0",
            "    return -z / (dz if neg else -1.0) if neg else np.inf",
        ]
        parts = [
            self.values(),
            self.merit(),
            self.centre(),
            self.sweep(),
            self.sigma(),
            self.kinematics_at(),
            self.end_state(),
            self.adjoint("adjoint_add", False),
            self.adjoint("adjoint_other", True),
        ]
        out = head
        for part in parts:
            out += ["", "", *part]
        return "\n".join(out) + "\n"
