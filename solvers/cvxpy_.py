"""Backends reached through cvxpy: the same QP data written as a cvxpy problem.

The lifted form (or the sparse condensed form) is written as

.. code-block:: python

    x = cp.Variable(n)
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, P, assume_PSD=True) + q @ x),
               [A @ x == b, G @ x <= h, x >= lb, x <= ub])

and handed to each installed cvxpy QP solver, so the comparison measures
cvxpy's canonicalisation on top of the solver. Setup is the time to write the
problem plus cvxpy's compilation; solve is the rest of ``Problem.solve``.
Multipliers come back from the constraints' ``dual_value`` in qpsolvers' sign
convention, so residuals are computed exactly as for the other backends.
Solver options are the profile's, under the solver's own names.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from .base import AccuracyProfile, Backend, BackendResult, Status, package_installed, package_version
from .qpsolvers_ import profile_options

__all__ = ["backends"]

# cvxpy solver name -> (qpsolvers-style option table key, pip package, import name)
_SOLVERS: dict[str, tuple[str, str, str]] = {
    "CLARABEL": ("clarabel", "clarabel", "clarabel"),
    "OSQP": ("osqp", "osqp", "osqp"),
    "PIQP": ("piqp", "piqp", "piqp"),
    "PROXQP": ("proxqp", "proxsuite", "proxsuite"),
    "QPALM": ("qpalm", "qpalm", "qpalm"),
    "SCS": ("scs", "scs", "scs"),
    "ECOS": ("ecos", "ecos", "ecos"),
    "HIGHS": ("highs", "highspy", "highspy"),
    "DAQP": ("daqp", "daqp", "daqp"),
}
_STATUS = {
    "optimal": Status.OPTIMAL,
    "optimal_inaccurate": Status.INACCURATE,
    "infeasible": Status.INFEASIBLE,
    "infeasible_inaccurate": Status.INFEASIBLE,
    "unbounded": Status.ERROR,
    "unbounded_inaccurate": Status.ERROR,
    "user_limit": Status.TIME_LIMIT,
    "solver_error": Status.ERROR,
}


def _options(solver: str, profile: AccuracyProfile) -> dict[str, Any]:
    key = _SOLVERS[solver][0]
    options = profile_options(key, profile)
    if key == "ecos":
        options.update({"abstol": profile.eps_abs, "reltol": max(profile.eps_rel, 1e-12)})
    if key == "highs":
        # cvxpy's HiGHS interface takes the time limit as "time_limit" too.
        pass
    return options


def _make_solve(solver: str) -> Any:
    def solve(form: Any, profile: AccuracyProfile) -> BackendResult:
        import cvxpy as cp
        import scipy.sparse as sp

        t0 = time.perf_counter()
        if form.form == "lifted":
            P, q, A, b, G, h = form.P, form.q, form.A, form.b, form.G, form.h
        elif form.form == "condensed":
            A_eq = None if form.A_eq is None else sp.csc_matrix(form.A_eq)
            P, q, A, b, G, h = sp.csc_matrix(form.H), form.c, A_eq, form.b_eq, sp.csc_matrix(form.G), form.h
        else:
            raise ValueError(f"cvxpy backends do not take the {form.form!r} form")
        n = form.n_var
        x = cp.Variable(n)
        constraints: list[Any] = []
        eq = ineq = None
        if A is not None:
            eq = A @ x == b
            constraints.append(eq)
        if G is not None and G.shape[0] > 0:
            ineq = G @ x <= h
            constraints.append(ineq)
        lower_idx = np.flatnonzero(np.isfinite(form.lb))
        upper_idx = np.flatnonzero(np.isfinite(form.ub))
        lower = x[lower_idx] >= form.lb[lower_idx]
        upper = x[upper_idx] <= form.ub[upper_idx]
        constraints += [lower, upper]
        objective = cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(P)) + q @ x)
        problem = cp.Problem(objective, constraints)
        built = time.perf_counter() - t0
        options = _options(solver, profile)
        t1 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                problem.solve(solver=solver, verbose=False, **options)
            except cp.error.SolverError as exc:
                return BackendResult(
                    x=None,
                    status=Status.ERROR,
                    native_status="solver_error",
                    setup_time_s=built,
                    solve_time_s=time.perf_counter() - t1,
                    message=str(exc).splitlines()[0] if str(exc) else "SolverError",
                )
        elapsed = time.perf_counter() - t1
        compile_time = float(getattr(problem, "compilation_time", 0.0) or 0.0)
        native = str(problem.status)
        status = _STATUS.get(native, Status.ERROR)
        if status is Status.TIME_LIMIT and elapsed < 0.99 * profile.time_limit_s:
            status = Status.MAX_ITER  # cvxpy reports both limits as "user_limit"
        stats = problem.solver_stats
        iterations = getattr(stats, "num_iters", None) if stats is not None else None
        value = x.value
        if value is None or not np.all(np.isfinite(value)):
            return BackendResult(
                x=None,
                status=Status.ERROR if status is Status.OPTIMAL else status,
                native_status=native,
                iterations=iterations,
                setup_time_s=built + compile_time,
                solve_time_s=elapsed - compile_time,
            )
        z_box = np.zeros(n)
        if lower.dual_value is not None:
            z_box[lower_idx] -= np.asarray(lower.dual_value).reshape(-1)
        if upper.dual_value is not None:
            z_box[upper_idx] += np.asarray(upper.dual_value).reshape(-1)
        y = None
        if eq is not None and eq.dual_value is not None:
            # cvxpy's Lagrangian adds nu'(Ax - b): the same sign as qpsolvers' y.
            y = np.asarray(eq.dual_value).reshape(-1)
        z = None
        if ineq is not None and ineq.dual_value is not None:
            z = np.asarray(ineq.dual_value).reshape(-1)
        elif G is not None:
            z = np.zeros(0)
        return BackendResult(
            x=np.asarray(value, dtype=float),
            status=status,
            native_status=native,
            iterations=int(iterations) if iterations is not None else None,
            setup_time_s=built + compile_time,
            solve_time_s=elapsed - compile_time,
            y=y,
            z=z,
            z_box=z_box,
            extras={"options": options, "solver_time_s": getattr(stats, "solve_time", None)},
        )

    return solve


def backends() -> list[Backend]:
    """One backend per cvxpy QP solver (installed or not; found without importing cvxpy)."""
    have_cvxpy = package_installed("cvxpy")
    cvxpy_version = package_version("cvxpy")
    out = []
    for solver, (_key, package, module) in _SOLVERS.items():
        ok = have_cvxpy and package_installed(module)
        out.append(
            Backend(
                name=f"cvxpy-{solver.lower()}",
                family="cvxpy",
                forms=("condensed-sparse", "lifted"),
                installed=ok,
                version=f"cvxpy {cvxpy_version}, {package} {package_version(package)}" if ok else "",
                install=f"pip install cvxpy {package}",
                solve=_make_solve(solver) if ok else None,
                description=f"cvxpy canonicalisation, then {solver}",
            )
        )
    return out
