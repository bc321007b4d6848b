"""The paper's CG (Cho et al., Sec. 3.1 steps 1-8) as the backend ``paper-cg``.

The thresholds are data measured on the 2-core CI machine: a 40 s random ride
(N = 4001) took 1396 iterations at mid accuracy; unlimited 4 s rides 449-697.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from qpwash.solvers import Status, get_backend
from qpwash.solvers.papercg import MAX_ITER_FACTOR, NATIVE_STATUSES, PaperCGSettings, limit_excess, paper_cg
from qpwash.solvers.papercg_ import STATUS
from scipy.sparse.linalg import aslinearoperator

from qpwash.forms import operator_form
from qpwash.pipeline import solve
from qpwash.problem import build_problem

from .conftest import make_scenario
from .reference import certified_reference

INF = math.inf
UNLIMITED = {"theta_dot_max": INF, "a_max": INF, "v_max": INF, "d_max": INF}
RANDOM_40S_MIN_ITERATIONS = 1000
"""Lower bound on the iterations of the 40 s random ride at mid (measured 1396)."""


@dataclass
class _DenseQP:
    """A stand-in for OperatorQP: ``min 1/2 x'Hx + c'x  s.t.  x <= g`` from dense data."""

    H: Any
    F: Any
    c: np.ndarray
    g: np.ndarray


def _dense_qp(n: int, seed: int, g: float = INF) -> _DenseQP:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    H = A @ A.T + n * np.eye(n)
    return _DenseQP(aslinearoperator(H), aslinearoperator(np.eye(n)), rng.standard_normal(n), np.full(n, g))


def test_unlimited_ride_reaches_the_unconstrained_optimum() -> None:
    scenario = make_scenario(
        simulator=UNLIMITED, trajectory={"builtin": "random", "duration": 4.0, "seed": 1}
    )
    reference = certified_reference(scenario, "high", rel=1e-6)
    outcome = solve(scenario, "paper-cg", "operator", "high")
    assert outcome.trajectory is not None
    assert outcome.backend_status is Status.OPTIMAL and outcome.status is Status.OPTIMAL
    assert outcome.native_status == "optimal"
    reference.assert_matches(outcome.trajectory.cost, outcome.certificate, 1e-6)
    assert outcome.trajectory.max_violation_rel == 0.0


def test_binding_limits_are_violated_and_reported() -> None:
    outcome = solve(make_scenario(trajectory={"builtin": "doublet-pitch"}), "paper-cg", "operator", "mid")
    assert outcome.trajectory is not None
    assert outcome.status is not Status.OPTIMAL
    assert outcome.backend_status is Status.INACCURATE
    assert outcome.native_status == "converged, limits violated"
    violation = outcome.trajectory.max_violation_rel
    assert violation > 0.1  # measured 0.49993: CG goes straight through the limits
    # The excess paper-cg reports (from F u) is the one the judge recomputes from the kinematics.
    assert outcome.extras["limit_excess_rel"] == pytest.approx(violation, rel=1e-6)
    assert "largest relative limit excess" in outcome.message


def test_iterations_on_a_40s_random_ride_are_far_above_20() -> None:
    scenario = make_scenario(trajectory={"builtin": "random", "duration": 40.0, "seed": 0})
    outcome = solve(scenario, "paper-cg", "operator", "mid", time_limit_s=120.0)
    assert outcome.native_status == "converged, limits violated"
    assert outcome.iterations is not None and outcome.iterations >= RANDOM_40S_MIN_ITERATIONS
    assert outcome.extras["h_products"] == 1 + 2 * outcome.iterations
    assert outcome.extras["f_products"] == outcome.iterations
    assert f"{outcome.iterations} iterations" in outcome.message


def test_steps_solve_a_small_dense_system_as_cg_does() -> None:
    qp = _dense_qp(12, seed=0)
    result = paper_cg(qp, PaperCGSettings(eps=1e-10))
    expected = np.linalg.solve(qp.H.matmat(np.eye(12)), -qp.c)
    assert result.status == "optimal"
    assert result.iterations <= 2 * 12  # exact CG needs at most n
    np.testing.assert_allclose(result.x, expected, rtol=1e-8, atol=1e-10)
    assert result.grad_norm <= result.zeta


def test_unconstrained_minimiser_outside_the_limits_stops_as_converged() -> None:
    qp = _dense_qp(8, seed=1, g=1e-3)
    result = paper_cg(qp, PaperCGSettings(eps=1e-8))
    assert result.status == "converged, limits violated"
    assert result.grad_norm <= result.zeta and result.excess_rel > result.tau
    assert result.excess_rel == pytest.approx(limit_excess(result.x, qp.g))


def test_breakdown_returns_the_iterate_without_nan() -> None:
    n = 5
    qp = _DenseQP(
        aslinearoperator(np.zeros((n, n))), aslinearoperator(np.eye(n)), np.ones(n), np.full(n, INF)
    )
    result = paper_cg(qp)
    assert result.status == "breakdown"
    assert np.all(np.isfinite(result.x)) and result.iterations == 0
    assert result.h_products == 2


def test_zero_gradient_stops_at_step_2() -> None:
    qp = _dense_qp(4, seed=2)
    qp.c[:] = 0.0
    result = paper_cg(qp)
    assert result.status == "optimal" and result.iterations == 0 and result.h_products == 1


@pytest.mark.parametrize(
    "settings, status, iterations",
    [({"max_iter": 3}, "max_iter", 3), ({"time_limit_s": 1e-12}, "time_limit", 1)],
)
def test_iteration_and_time_limits(settings: dict[str, float], status: str, iterations: int) -> None:
    op = operator_form(build_problem(make_scenario()))
    result = paper_cg(op, PaperCGSettings(eps=1e-9, **settings))
    assert result.status == status and result.iterations == iterations
    assert result.h_products == 1 + 2 * iterations
    assert np.all(np.isfinite(result.x))


def test_default_max_iter_is_a_multiple_of_the_size() -> None:
    # Not by a run that never converges: whether the gradient of a 6-variable CG run reaches exactly
    # 0 (and a test at eps = 1e-300 holds) depends on the CPU's rounding (it did on an AVX2 EPYC).
    assert PaperCGSettings().iteration_limit(6) == MAX_ITER_FACTOR * 6
    assert PaperCGSettings(max_iter=7).iteration_limit(6) == 7


def test_max_iter_stops_a_run_that_has_not_converged() -> None:
    qp = _dense_qp(60, seed=3)  # CG needs about 60 steps here, far from converged after 3
    result = paper_cg(qp, PaperCGSettings(eps=1e-12, max_iter=3))
    assert result.status == "max_iter" and result.iterations == 3


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"eps": 0.0}, "eps must be in"),
        ({"eps": 1.0}, "eps must be in"),
        ({"max_iter": 0}, "max_iter must be"),
        ({"time_limit_s": 0.0}, "time_limit_s must be"),
    ],
)
def test_invalid_settings(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PaperCGSettings(**kwargs)


def test_limit_excess_ignores_infinite_limits() -> None:
    Fu = np.array([3.0, -1.0, 5.0, 1e300])
    g = np.array([2.0, 1.0, 4.0, INF])
    assert limit_excess(Fu, g) == pytest.approx(0.5)
    assert limit_excess(Fu[:2] * 0, g[:2]) == 0.0


def test_registered_with_every_native_status_mapped() -> None:
    backend = get_backend("paper-cg")
    assert backend.forms == ("operator",) and backend.family == "qpwash"
    assert set(STATUS) == set(NATIVE_STATUSES)
    assert STATUS["converged, limits violated"] is Status.INACCURATE
