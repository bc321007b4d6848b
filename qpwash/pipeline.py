"""One solve, end to end: scenario -> problem -> QP form -> backend -> judged trajectory.

:func:`solve` is what ``qpwash solve`` and the experiment runner call. The
backend's status is mapped onto the shared vocabulary and then checked
against the recomputed trajectory: a backend that says ``optimal`` while a
limit is violated by more than the profile's tolerance (relative to the
limit) is downgraded to ``inaccurate``; both statuses are kept.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._util import peak_rss_mb
from .forms import build_form
from .problem import WashoutProblem, build_problem
from .scenario import Scenario
from .solvers import (
    AccuracyProfile,
    BackendResult,
    Status,
    get_backend,
    get_profile,
    resolve_form,
)
from .solvers.quality import Residuals, residuals, standard_form
from .trajectory import Trajectory, evaluate

__all__ = ["SolveOutcome", "problem_size", "solve"]


@dataclass
class SolveOutcome:
    """Everything one solve produced, judged by recomputation."""

    solver: str
    form: str
    accuracy: str
    status: Status
    backend_status: Status
    native_status: str
    trajectory: Trajectory | None
    residuals: Residuals | None
    iterations: int | None
    build_time_s: float
    setup_time_s: float
    solve_time_s: float
    peak_rss_mb: float
    N: int
    dt: float
    n_var: int
    n_con: int
    nnz: int
    message: str = ""
    extras: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (the ``OUT.json`` of ``qpwash solve``)."""
        traj = self.trajectory
        res = self.residuals.as_dict() if self.residuals else {}
        return {
            "N": self.N,
            "dt": self.dt,
            "solver": self.solver,
            "form": self.form,
            "accuracy": self.accuracy,
            "status": str(self.status),
            "backend_status": str(self.backend_status),
            "native_status": self.native_status,
            "cost": traj.cost if traj else None,
            "violation": traj.violation if traj else None,
            "relative_violation": traj.relative_violation if traj else None,
            "max_violation_rel": traj.max_violation_rel if traj else None,
            "primal_residual": res.get("primal_residual"),
            "dual_residual": res.get("dual_residual"),
            "duality_gap": res.get("duality_gap"),
            "build_time_s": self.build_time_s,
            "setup_time_s": self.setup_time_s,
            "solve_time_s": self.solve_time_s,
            "iterations": self.iterations,
            "peak_rss_mb": self.peak_rss_mb,
            "n_var": self.n_var,
            "n_con": self.n_con,
            "nnz": self.nnz,
            "message": self.message,
        }


def _nnz(M: Any) -> int:
    if M is None:
        return 0
    if sp.issparse(M):
        return int(M.nnz)
    if isinstance(M, np.ndarray):
        return int(np.count_nonzero(M))
    return 0


def problem_size(form: Any) -> tuple[int, int, int]:
    """``(n_var, n_con, nnz)`` of a QP form; ``nnz`` is 0 for the operator form."""
    qp = standard_form(form)
    n_con = 0
    for M in (qp.G, qp.A):
        if M is not None:
            n_con += int(M.shape[0])
    for name in ("lb", "ub"):
        bound = qp.array(name)
        if bound is not None:
            n_con += int(np.count_nonzero(np.isfinite(bound)))
        del bound
    nnz = _nnz(qp.P) + _nnz(qp.G) + _nnz(qp.A)
    return int(form.n_var), n_con, nnz


VERIFY_FACTOR = 1e3
"""Looseness of the KKT re-check: gap and dual residual must be below ``1e3 eps`` (relative)."""


def _verified(trajectory: Trajectory, quality: Residuals, qp: Any, profile: AccuracyProfile) -> bool:
    """Re-check a backend's "optimal" against recomputed figures.

    The answer stands if (1) no limit is violated by more than ``eps_abs``
    relative to the limit, and (2) where multipliers exist, the duality gap
    relative to ``max(1, |J|)`` and the dual residual relative to
    ``max(1, ||q||_inf)`` are at most ``VERIFY_FACTOR * eps_abs`` (a looser
    re-check, in the spirit of qpbenchmark's validation, that catches answers
    that are far from optimal without failing interior-point solutions that
    stop at an absolute tolerance).
    """
    if trajectory.max_violation_rel > profile.eps_abs:
        return False
    bound = VERIFY_FACTOR * profile.eps_abs
    if np.isfinite(quality.gap) and quality.gap / max(1.0, abs(trajectory.cost)) > bound:
        return False
    q = standard_form(qp).q
    scale = max(1.0, float(np.max(np.abs(q), initial=0.0)))
    return not (np.isfinite(quality.dual) and quality.dual / scale > bound)


def solve(
    scenario: Scenario | WashoutProblem,
    solver: str,
    form: str = "lifted",
    accuracy: str | AccuracyProfile = "mid",
    *,
    time_limit_s: float | None = None,
) -> SolveOutcome:
    """Solve one washout problem with one backend and judge the answer.

    Parameters
    ----------
    scenario
        A validated scenario (or an already reduced problem).
    solver
        Backend name (``qpwash solvers`` lists them).
    form
        ``condensed``, ``lifted``, ``operator`` or a concrete kind such as
        ``condensed-dense``.
    accuracy
        Profile name (``low``, ``mid``, ``high``) or an :class:`AccuracyProfile`.
    time_limit_s
        Overrides the profile's time limit.

    Raises
    ------
    SolverNotFound, FormError, InputError
        For an unknown solver, form or profile (before any work is done).
    """
    backend = get_backend(solver)
    kind = resolve_form(backend, form)
    profile = get_profile(accuracy) if isinstance(accuracy, str) else accuracy
    if time_limit_s is not None:
        profile = profile.with_time_limit(time_limit_s)

    t0 = time.perf_counter()
    problem = scenario if isinstance(scenario, WashoutProblem) else build_problem(scenario)
    qp = build_form(problem, kind.split("-")[0], dense=kind == "condensed-dense")
    build_time = time.perf_counter() - t0
    n_var, n_con, nnz = problem_size(qp)

    assert backend.solve is not None  # installed backends always have one
    try:
        result = backend.solve(qp, profile)
    except Exception as exc:  # a backend that raises is recorded, not fatal
        message = f"{type(exc).__name__}: {exc}".splitlines()[0]
        result = BackendResult(
            x=None,
            status=Status.ERROR,
            native_status="exception",
            message=message,
            extras={"traceback": traceback.format_exc()},
        )

    trajectory = None
    quality = None
    status = result.status
    if result.x is not None:
        # The KKT residuals first: the trajectory's columns are not alive yet (memory at large N).
        quality = residuals(standard_form(qp), result.x, result.y, result.z, result.z_box)
        result = replace(result, y=None, z=None, z_box=None)  # judged: free them before the trajectory
        trajectory = evaluate(problem, qp.to_inputs(result.x))
        if status is Status.OPTIMAL and not _verified(trajectory, quality, qp, profile):
            status = Status.INACCURATE
    elif status is Status.OPTIMAL:
        status = Status.ERROR
    return SolveOutcome(
        solver=solver,
        form=kind,
        accuracy=profile.name,
        status=status,
        backend_status=result.status,
        native_status=result.native_status,
        trajectory=trajectory,
        residuals=quality,
        iterations=result.iterations,
        build_time_s=build_time,
        setup_time_s=result.setup_time_s,
        solve_time_s=result.solve_time_s,
        peak_rss_mb=peak_rss_mb(),
        N=problem.N,
        dt=problem.dt,
        n_var=n_var,
        n_con=n_con,
        nnz=nnz,
        message=result.message,
        extras=result.extras,
    )
