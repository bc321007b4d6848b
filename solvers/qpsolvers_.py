"""Backends reached through qpsolvers (``qpsolvers.solve_problem``).

The adapter only translates: the qpwash form becomes a ``qpsolvers.Problem``
(dense arrays or CSC matrices, as the backend needs), the accuracy profile
becomes the backend's own option names (qpbenchmark's mapping), and the
backend's answer becomes a :class:`~qpwash.solvers.base.BackendResult` with the
native status kept. Building the problem is timed as setup, the call as solve.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from .base import AccuracyProfile, Backend, BackendResult, Status, package_installed, package_version

__all__ = ["backends", "daqp_memory_shortfall", "profile_options"]

# name -> (import name of the package, pip name, one-line description)
_KNOWN: dict[str, tuple[str, str, str]] = {
    "clarabel": ("clarabel", "clarabel", "interior point, sparse LDL^T (Rust)"),
    "daqp": ("daqp", "daqp", "dual active set, dense"),
    "ecos": ("ecos", "ecos", "interior point for SOCP (QP via epigraph), sparse"),
    "highs": ("highspy", "highspy", "active set (HiGHS QP), sparse"),
    "osqp": ("osqp", "osqp", "ADMM, sparse direct (QDLDL)"),
    "piqp": ("piqp", "piqp", "proximal interior point, sparse LDL^T"),
    "proxqp": ("proxsuite", "proxsuite", "proximal augmented Lagrangian"),
    "qpalm": ("qpalm", "qpalm", "proximal augmented Lagrangian, sparse"),
    "quadprog": ("quadprog", "quadprog", "Goldfarb-Idnani active set, dense"),
    "scs": ("scs", "scs", "ADMM on the homogeneous self-dual embedding, sparse"),
}
_DENSE_ONLY = {"daqp", "quadprog", "ecos"}
_BOTH = {"piqp", "proxqp"}


def profile_options(solver: str, profile: AccuracyProfile) -> dict[str, Any]:
    """Map an accuracy profile onto ``solver``'s option names, exactly as qpbenchmark 2.7.1 does.

    ``TestSet.define_solver_settings``: tolerances for every backend, the time
    limit only where qpbenchmark passes one (HiGHS, OSQP, QPALM, SCS). Clarabel,
    PIQP and ProxQP get none; the runner's kill at ``time_limit_s + grace_s``
    stops them. (Clarabel used to get ``time_limit`` here, which qpbenchmark does
    not pass: a Clarabel run that qpbenchmark lets finish after the limit, and
    counts as found, stopped with ``MaxTime`` in qpwash. Issue 10.)
    """
    eps, rel, limit = profile.eps_abs, profile.eps_rel, profile.time_limit_s
    table: dict[str, dict[str, Any]] = {
        "clarabel": {"tol_feas": eps, "tol_gap_abs": eps, "tol_gap_rel": rel},
        "daqp": {"primal_tol": eps, "dual_tol": eps},
        "ecos": {"feastol": eps},
        "highs": {
            "primal_feasibility_tolerance": eps,
            "dual_feasibility_tolerance": eps,
            "time_limit": limit,
        },
        "osqp": {"eps_abs": eps, "eps_rel": rel, "time_limit": limit},
        "piqp": {
            "eps_abs": eps,
            "eps_rel": rel,
            "eps_duality_gap_abs": eps,
            "eps_duality_gap_rel": rel,
            "check_duality_gap": True,
        },
        "proxqp": {
            "eps_abs": eps,
            "eps_rel": rel,
            "eps_duality_gap_abs": eps,
            "eps_duality_gap_rel": rel,
            "check_duality_gap": True,
        },
        "qpalm": {"eps_abs": eps, "eps_rel": rel, "time_limit": limit},
        "quadprog": {},
        "scs": {"eps_abs": eps, "eps_rel": rel, "time_limit_secs": limit},
    }
    return dict(table[solver])


def _native_status(solver: str, solution: Any) -> tuple[str, int | None]:
    extras = solution.extras or {}
    info = extras.get("info")
    status: Any = None
    iterations: Any = None
    if info is not None:
        status = getattr(info, "status", None)
        iterations = getattr(info, "iter", None)
    if "status" in extras:
        status = extras["status"]
    if "iter" in extras:
        iterations = extras["iter"]
    if solver == "quadprog" and "iterations" in extras:
        iterations = int(np.asarray(extras["iterations"]).ravel()[0])
    if status is None:
        return ("found" if solution.found else "not found"), None
    text = str(status)
    text = text.split(".")[-1] if text.count(".") == 1 else text
    return text, (int(iterations) if iterations is not None else None)


def _map_status(native: str, found: bool) -> Status:
    text = native.lower().replace(" ", "_")
    if "infeas" in text:
        return Status.INFEASIBLE
    if "inaccurate" in text or "almost" in text or "insufficient" in text:
        return Status.INACCURATE
    if "time" in text:
        return Status.TIME_LIMIT
    if "iter" in text:
        return Status.MAX_ITER
    if found:
        return Status.OPTIMAL
    return Status.ERROR


def _problem(solver: str, form: Any, dense: bool) -> Any:
    import qpsolvers
    import scipy.sparse as sp

    def mat(M: Any) -> Any:
        if M is None:
            return None
        if dense:
            return M.toarray() if sp.issparse(M) else np.asarray(M)
        return sp.csc_matrix(M)

    if form.form == "condensed":
        return qpsolvers.Problem(
            mat(form.H), form.c, mat(form.G), form.h, mat(form.A_eq), form.b_eq, lb=form.lb, ub=form.ub
        )
    if form.form == "lifted":
        lb, ub = form.lb, form.ub
        return qpsolvers.Problem(mat(form.P), form.q, mat(form.G), form.h, mat(form.A), form.b, lb=lb, ub=ub)
    raise ValueError(f"qpsolvers backends do not take the {form.form!r} form")


def _address_space_left() -> float:
    """Bytes this process may still map under its soft ``RLIMIT_AS`` (``inf`` without a limit)."""
    import resource

    from qpwash._util import mapped_bytes

    soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    mapped = mapped_bytes()
    if soft == resource.RLIM_INFINITY or not math.isfinite(mapped):
        return math.inf
    return float(soft) - mapped


def daqp_memory_shortfall(n: int, m: int) -> str:
    """Why DAQP must not be called on ``n`` variables and ``m`` rows here (``""``: it may).

    DAQP does not check its ``malloc`` results (``allocate_daqp_ldp`` in
    darnstrom/daqp ``src/api.c`` writes into ``work->scaling`` right after
    allocating it): an allocation refused under an address-space limit
    (``RLIMIT_AS``, which the experiment runner sets) is a SIGSEGV, not a
    ``MemoryError`` (``experiments/daqp/oom_segfault.py``). What is allocated
    after this check: qpsolvers' stacked copy of the rows and DAQP's ``M``
    (each ``n (m - n)`` doubles), ``R^{-1}`` and the working set's LDL (about
    ``n^2`` doubles together) and a few vectors of length ``m`` (``m``
    counts the box rows); with a margin of a quarter, a shortfall is
    reported rather than the call made.
    """
    need = 8.0 * (2 * n * m + 16 * (m + n)) * 1.25
    left = _address_space_left()
    if need <= left:
        return ""
    return (
        f"not called: DAQP would allocate about {need / 2**20:.0f} MiB for n = {n}, m = {m}, "
        f"{left / 2**20:.0f} MiB are left under the address-space limit, and DAQP crashes (SIGSEGV) "
        "when an allocation fails"
    )


def _make_solve(solver: str, extra: dict[str, Any] | None = None) -> Any:
    def solve(form: Any, profile: AccuracyProfile, initvals: Any = None) -> BackendResult:
        import qpsolvers

        dense = solver in _DENSE_ONLY or (form.form == "condensed" and getattr(form, "dense", False))
        t0 = time.perf_counter()
        problem = _problem(solver, form, dense)
        options = profile_options(solver, profile)
        options.update(extra or {})
        if solver in ("piqp", "proxqp"):
            options["backend"] = "dense" if dense else "sparse"
        setup = time.perf_counter() - t0
        if solver == "daqp":
            rows = sum(0 if M is None else M.shape[0] for M in (problem.G, problem.A)) + form.n_var
            shortfall = daqp_memory_shortfall(form.n_var, rows)
            if shortfall:
                return BackendResult(
                    x=None, status=Status.ERROR, native_status="memory", setup_time_s=setup, message=shortfall
                )
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solution = qpsolvers.solve_problem(
                problem, solver=solver, initvals=initvals, verbose=False, **options
            )
        elapsed = time.perf_counter() - t1
        native, iterations = _native_status(solver, solution)
        status = _map_status(native, bool(solution.found))
        if status is Status.ERROR and elapsed >= 0.99 * profile.time_limit_s:
            # Backends that report no status (qpsolvers keeps only "found")
            # and stopped at the time limit.
            status = Status.TIME_LIMIT
        x = solution.x if solution.x is not None and np.all(np.isfinite(solution.x)) else None
        if x is None and status is Status.OPTIMAL:
            status = Status.ERROR
        return BackendResult(
            x=x,
            status=status,
            native_status=native,
            iterations=iterations,
            setup_time_s=setup,
            solve_time_s=elapsed,
            y=solution.y,
            z=solution.z,
            z_box=solution.z_box,
            extras={
                "options": {k: v for k, v in options.items() if k != "backend"},
                "found": bool(solution.found),  # qpsolvers' own flag, qpbenchmark's "found"
            },
        )

    return solve


def _multistage(form: Any, profile: AccuracyProfile, initvals: Any = None) -> BackendResult:
    """PIQP with its multistage KKT solver (PIQP is imported here, at the solve, not by the registry)."""
    import piqp

    return _make_solve("piqp", {"kkt_solver": piqp.KKTSolver.sparse_multistage})(form, profile, initvals)


def backends() -> list[Backend]:
    """All qpsolvers backends qpwash knows, installed or not (found without importing them)."""
    have_qpsolvers = package_installed("qpsolvers")
    out = []
    for name, (module, pip_name, description) in _KNOWN.items():
        if name in _DENSE_ONLY:
            forms: tuple[str, ...] = ("condensed-dense",)
        elif name in _BOTH:
            forms = ("condensed-dense", "condensed-sparse", "lifted")
        else:
            forms = ("condensed-sparse", "lifted")
        installed = have_qpsolvers and package_installed(module)
        out.append(
            Backend(
                name=name,
                family="qpsolvers",
                forms=forms,
                installed=installed,
                version=package_version(pip_name),
                install=f"pip install qpsolvers {pip_name}",
                solve=_make_solve(name) if installed else None,
                description=description,
            )
        )
    piqp_installed = have_qpsolvers and package_installed("piqp")
    out.append(
        Backend(
            name="piqp_multistage",
            family="qpsolvers",
            forms=("lifted",),
            installed=piqp_installed,
            version=package_version("piqp"),
            install="pip install qpsolvers piqp",
            solve=_multistage if piqp_installed else None,
            description="PIQP with its block-tridiagonal (multistage) KKT solver, stage-ordered",
        )
    )
    return out
