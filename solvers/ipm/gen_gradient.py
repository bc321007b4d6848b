r"""The gradient ``H u + c`` of one pair, generated for its vestibular model's nonzero pattern.

The same computation as :func:`qpwash.forms.operator.state_space_gradient`
(the compensated state-space recursion from the sensation error
``e = K (u - u_a) + f``: forward pass, then the adjoint pass in place in
the output), with the loops over the model's matrices written out as
straight-line code for its nonzeros. The terms are added in the same order
and the exact zeros that the generic recursion skips are left out, so the
result is the same bit for bit (a zero term leaves a compensated sum
unchanged). The pair's two inputs are the columns ``col, col + 1`` of a
stage-major iterate (several pairs side by side). The compensated add is a
plain compiled function (LLVM inlines it): numba's own inlining
(``inline="always"``) of its ~100 calls made the compile 4x slower.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .codegen import compiled, indent

__all__ = ["cost_term", "gradient", "module", "pattern", "prepare", "source"]

FloatArray = NDArray[np.float64]


def gradient(op: Any, u: FloatArray, out: FloatArray, col: int = 0) -> FloatArray:
    """Write ``H u_p + c`` of the pair's operator form ``op`` into the columns ``col, col + 1`` of ``out``.

    Parameters
    ----------
    op
        The pair's operator form (:class:`qpwash.forms.OperatorQP`).
    u
        The iterate, shape (n, m), C-contiguous; the pair's inputs are its columns ``col, col + 1``.
    out
        Where to write the gradient, shape (n, m) (only the pair's columns are written).
    col
        The pair's first input column.

    Returns
    -------
    numpy.ndarray
        ``out``; its columns ``col, col + 1`` equal ``state_space_gradient(op, u[:, col:col + 2])``
        bit for bit.
    """
    n = op.n_samples
    A, B, C, D, _, kernel, _ = _kernel(op.state_space)
    s0 = np.zeros(A.shape[0]) if op.x0 is None else np.ascontiguousarray(op.x0, dtype=float)
    ua = np.ascontiguousarray(np.asarray(op.u_a, dtype=float).reshape(n, 2))
    q = np.asarray(op.Q, dtype=float)
    r = np.asarray(op.R, dtype=float)
    kernel(A, B, C, D, q, r, u, ua, s0, out, col)
    return out


def prepare(op: Any) -> None:
    """Compile (or load) the gradient of ``op``'s model pattern now: its first sample.

    The arguments are those :func:`gradient` passes (the ride's array as the form holds it: a
    read-only ride is another compiled signature than a writable one).
    """
    A, B, C, D, _, kernel, _ = _kernel(op.state_space)
    ua = np.ascontiguousarray(np.asarray(op.u_a, dtype=float).reshape(op.n_samples, 2))[:1]
    s0 = np.zeros(A.shape[0]) if op.x0 is None else np.ascontiguousarray(op.x0, dtype=float)
    q, r = np.asarray(op.Q, dtype=float), np.asarray(op.R, dtype=float)
    kernel(A, B, C, D, q, r, np.zeros((1, 2)), ua, s0, np.empty((1, 2)), 0)


def module(op: Any) -> ModuleType:
    """The generated module of the gradient of ``op``'s model pattern (a compiled loop imports it)."""
    return _kernel(op.state_space).module


def arguments(op: Any) -> tuple[Any, ...]:
    """``(A, B, C, D, q, r, u_a, s0, c, constant)`` of the pair ``op``: its gradient's data and its cost's.

    Every array is a C-contiguous, writable float array (a copy where the form's is not), so that a
    compiled caller sees the same types whatever the form holds (numba compiles read-only arrays
    apart).
    """
    n = op.n_samples
    model = _kernel(op.state_space)
    s0 = np.zeros(model.A.shape[0]) if op.x0 is None else _writable(op.x0)
    ua = _writable(np.asarray(op.u_a, dtype=float).reshape(n, 2))
    c = _writable(np.asarray(op.c, dtype=float).reshape(-1))
    q, r = _writable(op.Q), _writable(op.R)
    return (model.A, model.B, model.C, model.D, q, r, ua, s0, c, float(op.constant))


def _writable(a: Any) -> FloatArray:
    x = np.asarray(a, dtype=float)
    if x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.array(x, dtype=float, order="C")


@njit(cache=True)
def cost_term(u, g, c, col):  # pragma: no cover - compiled
    """``u_p' (g_p + c_p)`` of the pair in the columns ``col, col + 1`` (``c``: its (2 n,) linear term).

    A plain sum in stage order, the same in the Python loop and the compiled one (:mod:`.gen_step`).
    """
    total = 0.0
    for k in range(u.shape[0]):
        total += u[k, col] * (g[k, col] + c[2 * k])
        total += u[k, col + 1] * (g[k, col + 1] + c[2 * k + 1])
    return total


Masks = tuple[tuple[tuple[bool, ...], ...], ...]
"""The nonzero masks of a model's ``(A, B, C, D)``, one tuple of rows per matrix."""


def pattern(op: Any) -> Masks:
    """The nonzero masks of ``op``'s model ``(A, B, C, D)``: what the gradient is generated for."""
    return _kernel(op.state_space).masks


class _Model(NamedTuple):
    """A model's ``(A, B, C, D)`` as C-contiguous arrays, their nonzero masks and its compiled gradient."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    masks: Masks
    kernel: Callable[..., None]
    module: ModuleType


def _kernel(state_space: tuple[FloatArray, ...]) -> _Model:
    """The :class:`_Model` of a form's ``state_space``, looked up by the identity of its arrays first.

    The masks (a tuple of tuples per matrix, hashed) and the contiguous copies of a model given as
    views cost more than a window's gradient itself when made at every call, and a model's arrays
    are the same objects from call to call.
    """
    key = tuple(id(M) for M in state_space)
    hit = _BY_ARRAYS.get(key)
    if hit is not None and all(x is y for x, y in zip(hit[0], state_space, strict=True)):
        return hit[1]
    A, B, C, D = (_writable(M) for M in state_space)
    masks = tuple(tuple(map(tuple, M != 0.0)) for M in (A, B, C, D))
    generated = _cached(*masks)
    model = _Model(A, B, C, D, masks, generated.gradient, generated)
    if len(_BY_ARRAYS) > 256:
        _BY_ARRAYS.clear()
    _BY_ARRAYS[key] = (tuple(state_space), model)
    return model


_BY_ARRAYS: dict[tuple[int, ...], tuple[tuple[FloatArray, ...], _Model]] = {}
"""Each form model's :class:`_Model` by the identity of its arrays (kept alive with them: the check
is ``is``)."""


@functools.lru_cache(maxsize=64)
def _cached(*masks: tuple[tuple[bool, ...], ...]) -> ModuleType:
    """The module of the gradient for the nonzero masks of ``(A, B, C, D)`` (generated once per process)."""
    return compiled(source(*(np.array(mask, dtype=bool) for mask in masks)), "gradient")


def _compensated(first: list[str], terms: list[tuple[str, str, str]]) -> list[str]:
    """Lines of a compensated sum: ``first`` products, then ``(coefficient, hi, lo)`` state terms."""
    lines = []
    for i, product in enumerate(first):
        lines.append(f"s, c = _acc({'0.0, 0.0' if i == 0 else 's, c'}, {product})")
    if not first:
        lines.append("s = c = 0.0")
    for coef, hi, lo in terms:
        lines += [f"s, c = _acc(s, c, {coef} * {hi})", f"c += {coef} * {lo}"]
    return lines


def source(A: NDArray[np.bool_], B: NDArray[np.bool_], C: NDArray[np.bool_], D: NDArray[np.bool_]) -> str:
    """Python source of ``gradient(A, B, C, D, q, r, x, xa, s0, out, col)`` for the nonzero masks given.

    The arguments are those of the generic recursion in mode ``H``
    (:func:`qpwash.forms.operator._ss_apply`), with ``xa`` of n rows, and the
    pair's first column ``col`` in ``x`` and ``out``.
    """
    nx = A.shape[0]
    names = [f"{m}{i}_{j}" for m, M in zip("ABCD", (A, B, C, D), strict=True) for i, j in np.argwhere(M)]
    load = [f"{name} = {name[0]}[{name[1:].replace('_', ', ')}]" for name in names]
    load += [f"q{i} = q[{i}]" for i in range(2)] + [f"r{i} = r[{i}]" for i in range(2)]
    load += [f"h{i} = s0[{i}]" for i in range(nx)] + [f"l{i} = 0.0" for i in range(nx)]
    load += ["c0 = col", "c1 = col + 1"]

    fwd = ["x0 = x[k, c0] - xa[k, 0]", "x1 = x[k, c1] - xa[k, 1]"]
    for i in range(2):
        first = [f"D{i}_{j} * x{j}" for j in range(2) if D[i, j]]
        fwd += _compensated(first, [(f"C{i}_{j}", f"h{j}", f"l{j}") for j in range(nx) if C[i, j]])
        fwd.append(f"out[k, c{i}] = q{i} * (s + c)")
    for i in range(nx):
        first = [f"B{i}_{j} * x{j}" for j in range(2) if B[i, j]]
        fwd += _compensated(first, [(f"A{i}_{j}", f"h{j}", f"l{j}") for j in range(nx) if A[i, j]])
        fwd += ["t = s + c", f"nh{i} = t", f"nl{i} = c - (t - s)"]
    fwd += [f"h{i} = nh{i}" for i in range(nx)] + [f"l{i} = nl{i}" for i in range(nx)]

    bwd = ["w0 = out[k, c0]", "w1 = out[k, c1]"]
    for j in range(2):
        first = [f"D{i}_{j} * w{i}" for i in range(2) if D[i, j]]
        bwd += _compensated(first, [(f"B{i}_{j}", f"h{i}", f"l{i}") for i in range(nx) if B[i, j]])
        bwd.append(f"out[k, c{j}] = 2.0 * ((s + c) + r{j} * x[k, c{j}])")
    for j in range(nx):
        first = [f"C{i}_{j} * w{i}" for i in range(2) if C[i, j]]
        bwd += _compensated(first, [(f"A{i}_{j}", f"h{i}", f"l{i}") for i in range(nx) if A[i, j]])
        bwd += ["t = s + c", f"nh{j} = t", f"nl{j} = c - (t - s)"]
    bwd += [f"h{i} = nh{i}" for i in range(nx)] + [f"l{i} = nl{i}" for i in range(nx)]

    body = [*load, "n = x.shape[0]", "for k in range(n):", *indent(fwd, 1)]
    body += [f"h{i} = 0.0" for i in range(nx)] + [f"l{i} = 0.0" for i in range(nx)]
    body += ["for k in range(n - 1, -1, -1):", *indent(bwd, 1)]
    text = [
        '"""The gradient of one pair, generated by qpwash.solvers.ipm.gen_gradient."""',
        "",
        "from numba import njit",
        "",
        "",
        "@njit(cache=True)",
        "def _acc(s, c, x):",
        "    t = s + x",
        "    big = (s - t) + x",
        "    small = (x - t) + s",
        "    return t, c + (big if abs(s) >= abs(x) else small)",
        "",
        "",
        "@njit(cache=True)",
        "def gradient(A, B, C, D, q, r, x, xa, s0, out, col):",
        *indent(body, 1),
    ]
    return "\n".join(text) + "\n"
