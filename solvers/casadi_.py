"""Backends reached through CasADi (``casadi.conic``, ``casadi.nlpsol``): qpOASES and FATROP.

CasADi takes ``min 1/2 x'Hx + g'x  s.t.  lba <= Ax <= uba, lbx <= x <= ubx``
with the sparsity of ``H`` and ``A`` fixed when the solver is constructed;
its multipliers ``lam_a``, ``lam_x`` are positive on an active upper bound and
negative on an active lower one, which is qpsolvers' convention (``z``,
``z_box``; ``y`` on equality rows). Construction (``casadi.conic``) is timed
as setup with writing the data, the call as solve.

* ``qpoases`` (online active set, Ferreau et al. 2014) on the dense condensed
  form: ``[G; A_eq]`` as ``A`` with ``lba = [-inf; b_eq]``, ``uba = [h; b_eq]``.
  Options: ``printLevel = "none"`` only. qpOASES has no absolute tolerance,
  so the profiles do not change the solve (its termination tolerance and
  ``nWSR`` stay CasADi's defaults); the certificate judges. Its ``CPUtime``
  option is not passed: through casadi 3.8.2 it does not stop the solve (a
  1 s ``CPUtime``, a 10.3 s solve at N = 250: ``python
  experiments/casadi/checks.py qpoases-cputime``), so the time limit is the
  watchdog's.
* ``fatrop`` (structure-exploiting OCP interior point, Vanroye et al. 2023) on
  the lifted form written stage by stage (:func:`qpwash.forms.ocp.ocp_form`),
  in CasADi's OCP layout ``[x_0 u_0 x_1 u_1 ... x_N]``, through CasADi's NLP
  interface ``casadi.nlpsol("fatrop")``: ``f = 1/2 w'Hw + p'w`` (the linear
  cost ``p`` a parameter, so one constructed solver serves every window of a
  length), the gap rows ``x_{k+1} - A_k x_k - B_k u_k = b_k`` as ``g`` and
  the structure passed explicitly (``structure_detection = "manual"``, ``N``,
  ``nx``, ``nu``, ``ng``). Not ``casadi.conic("fatrop")``: in casadi 3.8.2
  that plugin reports a zero objective to FATROP's line search, stalls and
  fails an assertion in the restoration phase on this QP
  (``experiments/casadi/fatrop_conic.py``). Options: ``fatrop = {tol: eps,
  print_level: 0}`` (FATROP's ``tol`` is its scaled overall KKT error, as
  Ipopt's); FATROP has no time limit (the watchdog).

DAQP through CasADi (``casadi.conic("daqp")``) is not a backend here: it gives
the direct ``daqp``'s statuses and plans on every window of a 10 s ride (plans
within 1.2e-13; median 1.72 ms per window against 0.27 ms direct, CasADi's
copies: ``python experiments/casadi/checks.py casadi-daqp``), it is no more
robust when memory runs out (SIGABRT, an uncaught ``std::bad_alloc``, where
the direct one gets SIGSEGV: ``experiments/daqp/oom_segfault.py``), and its
bundled DAQP stops at ``EXIT_ITERLIMIT`` on that script's random QP, which
DAQP 0.11 solves.

CasADi constructs the structured plugins in O(N^2) time even when it is told
the structure (it assembles the block sparsity one block at a time;
``experiments/casadi/conic_construction.py``), which is why ``hpipm`` calls
the library directly (:mod:`qpwash.solvers.hpipm_`).

:class:`Conic` keeps one constructed solver for one sparsity: a receding
horizon reuses it across windows of the same length, and qpOASES then hot
starts from the previous window's active set (CasADi calls ``hotstart`` on
every call after the first; it passes ``H`` and ``A`` again each time).
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .base import AccuracyProfile, Backend, BackendResult, Status, answered, package_version, solve_parts

if TYPE_CHECKING:
    from qpwash.forms.ocp import OcpQP

# The stage-wise form (and with it the problem stack, SciPy) is imported by the functions that
# solve, so that listing the backends loads no solver stack.

__all__ = [
    "Conic",
    "FatropNlp",
    "backends",
    "call",
    "casadi_ocp",
    "condensed_answer",
    "condensed_data",
    "conic_options",
    "conic_result",
    "layout_point",
    "ocp_answer",
]

FloatArray = NDArray[np.float64]

_PLUGINS = {
    "qpoases": ("qpoases", "condensed-dense", "online active set (qpOASES), dense condensed, hot-started"),
    "fatrop": ("fatrop", "lifted", "structure-exploiting OCP interior point (FATROP), stage-wise lifted"),
}


def conic_options(plugin: str, profile: AccuracyProfile) -> dict[str, Any]:
    """The profile's options under the plugin's names (module docstring)."""
    common: dict[str, Any] = {"error_on_fail": False}
    if plugin == "qpoases":
        return {**common, "printLevel": "none"}
    if plugin == "fatrop":
        return {"fatrop": {"tol": profile.eps_abs, "print_level": 0}, "print_time": False}
    raise ValueError(f"no CasADi plugin {plugin!r} here")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the C-level stdout (qpOASES's licence banner, FATROP's iteration log)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, ValueError, OSError):  # no real stdout (captured): nothing to silence
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


class Conic:
    """One ``casadi.conic`` solver for the sparsity of ``H`` and ``A`` (constructed once).

    Parameters
    ----------
    plugin
        CasADi's plugin name.
    H, A
        Matrices whose sparsity the solver is built for (dense arrays or sparse).
    options
        The plugin's options (:func:`conic_options`, plus structure options).
    """

    def __init__(self, plugin: str, H: Any, A: Any, options: dict[str, Any]) -> None:
        import casadi

        self.plugin = plugin
        self.options = options
        self.key = (_pattern(H), _pattern(A))
        with _quiet():
            self.function = casadi.conic(
                "qpwash", plugin, {"h": _dm(H).sparsity(), "a": _dm(A).sparsity()}, options
            )
        self.calls = 0

    def __call__(self, **data: Any) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        """Solve with ``h, g, a, lba, uba, lbx, ubx`` (and optionally ``x0``, ``lam_x0``, ``lam_a0``)."""
        import casadi

        args = {
            k: (_dm(v) if k in ("h", "a") else casadi.DM(np.asarray(v, dtype=float))) for k, v in data.items()
        }
        with _quiet():
            out = self.function(**args)
        self.calls += 1
        answer = {k: np.asarray(v.full()).ravel() for k, v in out.items()}
        return answer, dict(self.function.stats())


class FatropNlp:
    """FATROP through ``casadi.nlpsol`` for one stage layout (:func:`casadi_ocp`), constructed once.

    The call mirrors :class:`Conic`: ``g`` (linear cost), ``lba``/``uba``
    (the gap rows' right-hand side, CasADi's layout ``A_k x_k + B_k u_k -
    x_{k+1}``), ``lbx``/``ubx`` and an optional start ``x0``; the answer's
    ``lam_a`` is on those rows (the NLP's ``g`` is their negative).
    """

    def __init__(self, layout: dict[str, Any], options: dict[str, Any]) -> None:
        import casadi

        self.plugin = "fatrop"
        self.key = (_pattern(layout["H"]), _pattern(layout["A"]))
        n = layout["H"].shape[0]
        w = casadi.SX.sym("w", n)
        p = casadi.SX.sym("p", n)
        f = 0.5 * casadi.bilin(_dm(layout["H"]), w, w) + casadi.dot(p, w)
        g = casadi.mtimes(_dm(-layout["A"]), w)  # FATROP wants +I on x_{k+1}
        self.options = options
        structure = {
            "structure_detection": "manual",
            "N": layout["N"],
            "nx": layout["nx"],
            "nu": [*layout["nu"], 0],
            "ng": layout["ng"],
        }
        with _quiet():
            self.function = casadi.nlpsol(
                "qpwash", "fatrop", {"x": w, "p": p, "f": f, "g": g}, {**options, **structure}
            )
        self.calls = 0

    def __call__(self, **data: Any) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        """Solve with ``g, lba, uba, lbx, ubx`` (``H`` and ``A`` are the constructed ones), or ``x0``."""
        args: dict[str, Any] = {
            "p": data["g"],
            "lbg": -np.asarray(data["uba"], dtype=float),
            "ubg": -np.asarray(data["lba"], dtype=float),
            "lbx": data["lbx"],
            "ubx": data["ubx"],
        }
        if data.get("x0") is not None:
            args["x0"] = data["x0"]
        with _quiet():
            out = self.function(**args)
        self.calls += 1
        answer = {
            "x": np.asarray(out["x"].full()).ravel(),
            "lam_a": -np.asarray(out["lam_g"].full()).ravel(),
            "lam_x": np.asarray(out["lam_x"].full()).ravel(),
        }
        return answer, dict(self.function.stats())


def _dm(M: Any) -> Any:
    import casadi
    import scipy.sparse as sp

    if sp.issparse(M):
        M = sp.csc_matrix(M)
        return casadi.DM(
            casadi.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data
        )
    return casadi.DM(np.asarray(M, dtype=float))


def _pattern(M: Any) -> tuple[Any, ...]:
    import scipy.sparse as sp

    if sp.issparse(M):
        M = sp.csc_matrix(M)
        return (M.shape, M.indptr.tobytes(), M.indices.tobytes())
    return (np.shape(M), "dense")


def casadi_ocp(ocp: OcpQP) -> dict[str, Any]:
    """The stage-wise QP in CasADi's OCP layout (module docstring), with the maps back.

    Returns
    -------
    dict
        ``H``, ``A`` (CSC), ``g``, ``lba``, ``uba``, ``lbx``, ``ubx``, the
        structure options ``N``, ``nx``, ``nu``, ``ng`` and the offsets
        ``x_at``, ``u_at`` (first variable of each stage's states / inputs)
        and ``row_at`` (first gap row of each step).
    """
    import scipy.sparse as sp

    N = ocp.N
    nx, nu = ocp.nx.astype(int), ocp.nu.astype(int)
    width = nx + nu
    start = np.concatenate([[0], np.cumsum(width)])
    x_at, u_at = start[:-1], start[:-1] + nx
    rows = np.concatenate([[0], np.cumsum(nx[1:])])
    n_var, n_row = int(start[-1]), int(rows[-1])
    H_blocks = [np.block([[ocp.Q[i], ocp.S[i].T], [ocp.S[i], ocp.R[i]]]) for i in range(N + 1)]
    H = sp.block_diag(H_blocks, format="csc")
    g = np.zeros(n_var)
    lbx, ubx = np.full(n_var, -np.inf), np.full(n_var, np.inf)
    A_parts: list[Any] = []
    for i in range(N + 1):
        g[x_at[i] : x_at[i] + nx[i]] = ocp.q[i, : nx[i]]
        g[u_at[i] : u_at[i] + nu[i]] = ocp.r[i, : nu[i]]
        for j in range(ocp.nbx[i]):
            at = x_at[i] + ocp.idxbx[i, j]
            lbx[at], ubx[at] = ocp.lbx[i, j], ocp.ubx[i, j]
        for j in range(ocp.nbu[i]):
            at = u_at[i] + ocp.idxbu[i, j]
            lbx[at], ubx[at] = ocp.lbu[i, j], ocp.ubu[i, j]
    for i in range(N):
        block = sp.hstack([sp.csc_matrix(ocp.A[i]), sp.csc_matrix(ocp.B[i]), -sp.eye(nx[i + 1])])
        A_parts.append((rows[i], x_at[i], sp.coo_matrix(block)))
    coo = [(p.row + r0, p.col + c0, p.data) for r0, c0, p in A_parts]
    A = sp.csc_matrix(
        (
            np.concatenate([c[2] for c in coo]),
            (np.concatenate([c[0] for c in coo]), np.concatenate([c[1] for c in coo])),
        ),
        shape=(n_row, n_var),
    )
    rhs = -np.concatenate([ocp.b[i, : nx[i + 1]] for i in range(N)])
    return {
        "H": H,
        "A": A,
        "g": g,
        "lba": rhs,
        "uba": rhs.copy(),
        "lbx": lbx,
        "ubx": ubx,
        "N": N,
        "nx": nx.tolist(),
        "nu": nu[:N].tolist(),
        "ng": [0] * (N + 1),
        "x_at": x_at,
        "u_at": u_at,
        "row_at": rows,
    }


def layout_point(ocp: OcpQP, layout: dict[str, Any], x_lifted: FloatArray) -> FloatArray:
    """A point of the lifted form (a warm start) in the OCP layout of :func:`casadi_ocp`."""
    u, x = ocp.stage_guess(x_lifted)
    w = np.zeros(layout["H"].shape[0])
    for i in range(ocp.N + 1):
        xa, ua = int(layout["x_at"][i]), int(layout["u_at"][i])
        w[xa : xa + ocp.nx[i]] = x[i, : ocp.nx[i]]
        w[ua : ua + ocp.nu[i]] = u[i, : ocp.nu[i]]
    return w


def ocp_answer(ocp: OcpQP, layout: dict[str, Any], answer: dict[str, FloatArray]) -> dict[str, Any]:
    """CasADi's ``x, lam_a, lam_x`` on the OCP layout -> the lifted form's ``x, y, z, z_box``."""
    N = ocp.N
    x, lam_a, lam_x = answer["x"], answer["lam_a"], answer["lam_x"]
    u_st, x_st = np.zeros((N + 1, 2)), np.zeros((N + 1, ocp.b.shape[1]))
    pi = np.zeros((N, ocp.b.shape[1]))
    lam_lb, lam_ub = np.zeros((N + 1, 5)), np.zeros((N + 1, 5))
    for i in range(N + 1):
        nx_i, nu_i = int(ocp.nx[i]), int(ocp.nu[i])
        xa, ua = int(layout["x_at"][i]), int(layout["u_at"][i])
        x_st[i, :nx_i] = x[xa : xa + nx_i]
        u_st[i, :nu_i] = x[ua : ua + nu_i]
        nbu = int(ocp.nbu[i])
        box = np.concatenate([lam_x[ua + ocp.idxbu[i, :nbu]], lam_x[xa + ocp.idxbx[i, : ocp.nbx[i]]]])
        lam_ub[i, : box.size] = np.maximum(box, 0.0)
        lam_lb[i, : box.size] = np.maximum(-box, 0.0)
        if i < N:
            r0 = int(layout["row_at"][i])
            pi[i, : ocp.nx[i + 1]] = lam_a[r0 : r0 + ocp.nx[i + 1]]  # gap rows A x + B u - x+ = -b
    return ocp.lifted_solution(u_st, x_st, pi, lam_lb, lam_ub)


_CODES: dict[str, dict[int, tuple[str, Status]]] = {
    # FATROP's return code (0 solved; 1 the iteration limit, as a max_iter=3 run shows)
    "fatrop": {0: ("solved", Status.OPTIMAL), 1: ("max_iter", Status.MAX_ITER)},
}


def conic_result(
    plugin: str, stats: dict[str, Any], elapsed: float, profile: AccuracyProfile
) -> tuple[Status, str, int | None]:
    """``(status, native, iterations)`` from CasADi's ``stats()`` of one call.

    FATROP reports an integer code (:data:`_CODES`); qpOASES a
    message, mapped by its words (``successful``, ``infeasib``, ``CPU time``,
    ``working set recalculations``) and CasADi's ``unified_return_status``.
    """
    code = stats.get("return_status", "")
    unified = str(stats.get("unified_return_status", ""))
    iterations = stats.get("iter_count")
    iters = int(iterations) if isinstance(iterations, (int, float)) and iterations >= 0 else None
    if isinstance(code, (int, float)) and plugin in _CODES:
        native, status = _CODES[plugin].get(int(code), (f"code {int(code)}", Status.ERROR))
        if status is Status.OPTIMAL and not stats.get("success", True):
            status = Status.ERROR
        return status, native, iters
    native = str(code)
    text = native.lower()
    if stats.get("success"):
        status = Status.OPTIMAL
    elif "infeas" in text or unified == "SOLVER_RET_INFEASIBLE":
        status = Status.INFEASIBLE
    elif "time" in text or elapsed >= 0.99 * profile.time_limit_s:
        status = Status.TIME_LIMIT
    elif "working set" in text or "iter" in text or unified == "SOLVER_RET_LIMITED":
        status = Status.MAX_ITER
    else:
        status = Status.ERROR
    return status, native or unified or "unknown", iters


def condensed_data(form: Any) -> dict[str, Any]:
    """The dense condensed form for CasADi: ``A = [G; A_eq]``, ``lba = [-inf; b_eq]``, ``uba = [h; b_eq]``.

    ``m_g`` is the number of rows of ``G`` (where ``lam_a`` splits into ``z`` and ``y``).
    """
    import scipy.sparse as sp

    n = form.n_var
    G = form.G.toarray() if sp.issparse(form.G) else np.asarray(form.G)
    rows, lba, uba = [G], [np.full(G.shape[0], -np.inf)], [np.asarray(form.h, dtype=float)]
    if form.A_eq is not None:
        A_eq = form.A_eq.toarray() if sp.issparse(form.A_eq) else np.asarray(form.A_eq)
        rows.append(A_eq)
        lba.append(np.asarray(form.b_eq, dtype=float))
        uba.append(np.asarray(form.b_eq, dtype=float))
    A = np.vstack(rows) if rows else np.zeros((0, n))
    H = form.H.toarray() if sp.issparse(form.H) else np.asarray(form.H)
    return {
        "h": H,
        "g": form.c,
        "a": A,
        "lba": np.concatenate(lba),
        "uba": np.concatenate(uba),
        "lbx": form.lb,
        "ubx": form.ub,
        "m_g": G.shape[0],
    }


def condensed_answer(data: dict[str, Any], answer: dict[str, FloatArray]) -> dict[str, Any]:
    """CasADi's answer on the condensed form -> ``x, y, z, z_box`` (qpsolvers' convention)."""
    m_g = int(data["m_g"])
    lam_a = answer["lam_a"]
    return {
        "x": answer["x"],
        "z": lam_a[:m_g],
        "y": lam_a[m_g:] if lam_a.size > m_g else None,
        "z_box": answer["lam_x"],
    }


def call(
    engine: Conic | FatropNlp,
    data: dict[str, Any],
    profile: AccuracyProfile,
    mapper: Callable[[dict[str, FloatArray]], dict[str, Any]],
) -> BackendResult:
    """One call of a constructed solver, its answer mapped by ``mapper`` onto the form's variables.

    ``solve_time_s`` is the call; the status is :func:`conic_result`'s.
    """
    t0 = time.perf_counter()
    answer, stats = engine(**data)
    elapsed = time.perf_counter() - t0
    status, native, iterations = conic_result(engine.plugin, stats, elapsed, profile)
    mapped = mapper(answer) if np.all(np.isfinite(answer["x"])) else None
    extras = {"options": engine.options, "casadi_t_wall_solver": float(stats.get("t_wall_solver", math.nan))}
    return answered(mapped, status, native, iterations, solve_time_s=elapsed, extras=extras)


def _make_solve(name: str) -> Any:
    plugin, kind, _ = _PLUGINS[name]

    def solve(form: Any, profile: AccuracyProfile) -> BackendResult:
        if getattr(form, "parts", None) is not None:  # six DOF: independent pairs
            if form.problem.coupling is not None and kind == "lifted":
                return BackendResult(
                    x=None,
                    status=Status.ERROR,
                    native_status="unsupported",
                    message=f"{name}: coupled workspace rows are not stage-wise boxes",
                )
            return solve_parts(solve, form, profile)
        t0 = time.perf_counter()
        options = conic_options(plugin, profile)
        if kind == "lifted":
            from qpwash.forms.ocp import ocp_form

            ocp = ocp_form(form)
            layout = casadi_ocp(ocp)
            conic: Conic | FatropNlp = FatropNlp(layout, options)
            data = {k: layout[k] for k in ("g", "lba", "uba", "lbx", "ubx")}
        else:
            cdata = condensed_data(form)
            conic = Conic(plugin, cdata["h"], cdata["a"], options)
            data = {k: cdata[k] for k in ("h", "g", "a", "lba", "uba", "lbx", "ubx")}
        setup = time.perf_counter() - t0
        if kind == "lifted":
            result = call(conic, data, profile, lambda answer: ocp_answer(ocp, layout, answer))
        else:
            result = call(conic, data, profile, lambda answer: condensed_answer(cdata, answer))
        result.setup_time_s = setup
        return result

    return solve


def _casadi_installed() -> bool:
    return importlib.util.find_spec("casadi") is not None


def backends() -> list[Backend]:
    """QpOASES and FATROP through CasADi (installed with the casadi wheel)."""
    installed = _casadi_installed()
    version = package_version("casadi")
    out = []
    for name, (plugin, kind, description) in _PLUGINS.items():
        out.append(
            Backend(
                name=name,
                family="casadi",
                forms=(kind,),
                installed=installed,
                version=f"casadi {version} ({plugin} plugin)" if installed else "",
                install='pip install -e ".[casadi]" (or: pip install casadi)',
                solve=_make_solve(name) if installed else None,
                description=description,
            )
        )
    return out
