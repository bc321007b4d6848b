"""One solve, end to end: scenario -> problem -> QP form -> backend -> judged trajectory.

:func:`solve` is what ``qpwash solve`` and the experiment runner call. The
backend's status is mapped onto the shared vocabulary and then judged by one
yardstick, the same computation whatever form the backend took
(:mod:`qpwash.certificate`): the answer is mapped back to the simulator input
and its multipliers onto the physical limit rows, and a backend that says
``optimal`` keeps that status only if the largest relative limit excess, the
relative dual residual and the relative duality gap are all within the
profile's tolerance; otherwise it is downgraded to ``inaccurate`` with the
measures that failed in the message. Both statuses are kept. A backend
without multipliers is judged on its limit excess only here (its cost is
judged against the certified lower bounds of other runs in the results
table), and the message says it is not certified.

The form's own residuals (qpsolvers' formulas in the form's variables, as
qpbenchmark computes them) are kept beside the certificate for the
qpbenchmark-compatible verdict.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._util import peak_rss_mb
from .certificate import Certificate, certify
from .forms import build_form
from .forms.operator import OperatorQP
from .forms.standard import residuals, standard_form
from .outcome import SolveOutcome
from .problem import WashoutProblem, build_problem
from .scenario import Scenario
from .scenario6 import Scenario6
from .sixdof import SixDofProblem, build_problem6, certify6, evaluate6
from .solvers import (
    AccuracyProfile,
    BackendResult,
    Status,
    get_backend,
    get_profile,
    preferred_form,
    resolve_form,
)
from .sqp import LEG_TOLERANCE_M, sequential_qp
from .trajectory import evaluate

__all__ = ["LEG_TOLERANCE_M", "SolveOutcome", "judge", "problem_size", "reduce", "solve"]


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


def judge(certificate: Certificate, eps: float) -> list[str]:
    """Why an ``optimal`` claim fails the yardstick at tolerance ``eps`` (``[]``: it stands).

    Without multipliers only the limit excess can be judged here.
    """
    if certificate.has_multipliers:
        return certificate.failures(eps)
    if not certificate.excess_rel <= eps:
        return [f"largest relative limit excess {certificate.excess_rel:.2g} > {eps:g}"]
    return []


def reduce(scenario: Scenario | Scenario6 | WashoutProblem | SixDofProblem) -> WashoutProblem | SixDofProblem:
    """The problem of a scenario: a 2-DOF :class:`WashoutProblem` or a :class:`SixDofProblem`."""
    if isinstance(scenario, (WashoutProblem, SixDofProblem)):
        return scenario
    if isinstance(scenario, Scenario6):
        return build_problem6(scenario)
    return build_problem(scenario)


def solve(
    scenario: Scenario | Scenario6 | WashoutProblem | SixDofProblem,
    solver: str,
    form: str | None = None,
    accuracy: str | AccuracyProfile = "mid",
    *,
    time_limit_s: float | None = None,
) -> SolveOutcome:
    """Solve one washout problem with one backend and judge the answer.

    Parameters
    ----------
    scenario
        A validated scenario, 2-DOF or six-DOF (or an already reduced problem).
    solver
        Backend name (``qpwash solvers`` lists them).
    form
        ``condensed``, ``lifted``, ``operator`` or a concrete kind such as
        ``condensed-dense``; ``None`` (the default): the backend's preferred form
        (:func:`qpwash.solvers.preferred_form`), as ``qpwash solve`` chooses it.
    accuracy
        Profile name (``low``, ``mid``, ``high``) or an :class:`AccuracyProfile`.
    time_limit_s
        Overrides the profile's time limit.

    A six-DOF problem with a hexapod gets its exact (nonlinear) leg lengths
    recomputed after the solve (``extras["legs"]``, a
    :class:`~qpwash.hexapod.LegReport`); if they exceed a stroke by more than
    :data:`LEG_TOLERANCE_M` and the scenario allows re-linearisations
    (``relinearise``), the legs are linearised about the solution's pose at
    every sample and the QP solved again, with a trust region on the pose
    when a step does not reduce the excess (:mod:`qpwash.sqp`), until they
    hold or the re-solves run out. ``extras["sqp_iterations"]`` counts the
    re-solves; times add up over them; the outcome returned is the last
    accepted one's.

    Raises
    ------
    SolverNotFound, FormError, InputError
        For an unknown solver, form or profile (before any work is done).
    """
    problem = reduce(scenario)
    outcome = _solve_once(problem, solver, form, accuracy, time_limit_s=time_limit_s)
    if not isinstance(problem, SixDofProblem) or problem.hexapod is None:
        return outcome
    return sequential_qp(
        problem, outcome, lambda p: _solve_once(p, solver, form, accuracy, time_limit_s=time_limit_s)
    )


def _solve_once(
    scenario: Scenario | Scenario6 | WashoutProblem | SixDofProblem,
    solver: str,
    form: str | None = None,
    accuracy: str | AccuracyProfile = "mid",
    *,
    time_limit_s: float | None = None,
) -> SolveOutcome:
    """One backend call on one problem, judged (:func:`solve` without the sequential QP)."""
    backend = get_backend(solver)
    kind = resolve_form(backend, preferred_form(backend) if form is None else form)
    profile = get_profile(accuracy) if isinstance(accuracy, str) else accuracy
    if time_limit_s is not None:
        profile = profile.with_time_limit(time_limit_s)

    t0 = time.perf_counter()
    problem = reduce(scenario)
    if not problem.at_rest:
        raise ValueError(
            "solve() judges a whole ride from rest; a receding-horizon window (initial state or terminal "
            "condition) is judged by qpwash.certificate.certify, see qpwash.mpc"
        )
    qp = build_form(problem, kind.split("-")[0], dense=kind == "condensed-dense")
    build_time = time.perf_counter() - t0
    n_var, n_con, nnz = problem_size(qp)
    if not backend.fft_spectra:  # the backend needs no FFT kernels; the judge's products run the recursion
        for part in getattr(qp, "parts", (qp,)):  # a six-DOF form: each pair's
            if isinstance(part, OperatorQP):
                part.toeplitz.release()

    assert backend.solve is not None  # installed backends always have one
    # Whatever the backend compiles for this form is compiled (or loaded) now, before its clock.
    compile_time = backend.prepare(qp) if backend.prepare is not None else 0.0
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

    trajectory: Any = None
    quality = None
    certificate = None
    kept: tuple[Any, Any] = (None, None)  # a hexapod's multipliers, for the sequential QP
    status = result.status
    message = result.message
    found = bool(result.extras.get("found", result.status is Status.OPTIMAL))
    if result.x is not None:
        # The form's residuals first: the trajectory's columns are not alive yet (memory at large N).
        quality = residuals(standard_form(qp), result.x, result.y, result.z, result.z_box)
        lam = qp.limit_multipliers(result.y, result.z, result.z_box)
        coupling_lam = qp.coupling_multipliers(result.z) if isinstance(problem, SixDofProblem) else None
        result = replace(result, y=None, z=None, z_box=None)  # mapped: free them before the trajectory
        u = qp.to_inputs(result.x)
        del qp  # the form's arrays (FFT kernels, linear term) are not needed past here
        # The certificate before the trajectory: it needs no array of the trajectory (memory at large N).
        if isinstance(problem, SixDofProblem):
            certificate = certify6(problem, u, lam, coupling_lam)
            if problem.hexapod is not None:
                kept = (lam, coupling_lam)
            del lam
            trajectory = evaluate6(problem, u)
        else:
            certificate = certify(problem, u, lam)
            del lam
            trajectory = evaluate(problem, u)
        if status is Status.OPTIMAL:
            failures = judge(certificate, profile.eps_abs)
            if failures:
                status = Status.INACCURATE
                message = "; ".join([*failures, *([message] if message else [])])
            elif not certificate.has_multipliers:
                message = "; ".join(["not certified: no multipliers", *([message] if message else [])])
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
        message=message,
        extras=result.extras,
        certificate=certificate,
        found=found,
        compile_time_s=compile_time,
        limit_lam=kept[0],
        coupling_lam=kept[1],
    )
