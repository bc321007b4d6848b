"""The in-house solver: its exact Riccati preconditioner and its answers."""

import numpy as np
import pytest
from qpwash.solvers.fftcg import FFTCGSettings, fftcg
from qpwash.solvers.quality import residuals, standard_form
from qpwash.solvers.riccati import RiccatiFactor, augmented_model

from qpwash.forms import condensed_form, operator_form
from qpwash.forms.condensed import kinematic_L
from qpwash.pipeline import solve
from qpwash.problem import build_problem

from .conftest import make_scenario


def dense_newton_matrix(problem, d_in, w_state):
    n, dt = problem.n, problem.dt
    cond = condensed_form(problem, dense=True)
    M1 = dt * np.tril(np.ones((n, n)), -1)
    L1 = kinematic_L(n, dt).toarray()
    St = np.zeros((n, 2 * n))
    St[:, 0::2] = np.eye(n)
    Sa = np.zeros((n, 2 * n))
    Sa[:, 1::2] = np.eye(n)
    S = cond.H - np.diag(np.tile(2 * problem.R, n)) + np.diag(d_in.reshape(-1))
    S += St.T @ M1.T @ np.diag(w_state[:, 0]) @ M1 @ St
    S += Sa.T @ M1.T @ np.diag(w_state[:, 1]) @ M1 @ Sa
    S += Sa.T @ L1.T @ np.diag(w_state[:, 2]) @ L1 @ Sa
    return S


@pytest.mark.parametrize("spread", [0, 4])
@pytest.mark.parametrize("head_offset", [0.0, 0.9])
def test_riccati_solve_is_the_exact_inverse(spread: int, head_offset: float) -> None:
    problem = build_problem(
        make_scenario(
            trajectory={"builtin": "random", "duration": 2.5, "seed": 2},
            simulator={"head_offset": head_offset},
        )
    )
    n = problem.n
    rng = np.random.default_rng(spread)
    w_state = 10.0 ** rng.uniform(-spread, spread, (n, 3))
    w_state[0] = 0.0
    d_in = 2 * problem.R + 10.0 ** rng.uniform(-spread, spread, (n, 2))
    m = problem.model
    factor = RiccatiFactor(augmented_model(m.A, m.B, m.C, m.D, problem.dt), 2 * problem.Q, d_in, w_state)
    S = dense_newton_matrix(problem, d_in, w_state)
    r = rng.standard_normal((n, 2))
    x = factor.solve(r).reshape(-1)
    ref = np.linalg.solve(S, r.reshape(-1))
    assert np.linalg.norm(x - ref) / np.linalg.norm(ref) < 1e-9


REFERENCE = {"doublet-pitch": 218.567, "surge-ramp": 0.199798, "pitch-surge": 220.674}


@pytest.mark.parametrize("ride", sorted(REFERENCE))
def test_fftcg_reaches_the_reference_optimum_inside_the_limits(ride: str) -> None:
    scenario = make_scenario(trajectory={"builtin": ride})
    reference = solve(scenario, "piqp", "lifted", "high").trajectory.cost
    outcome = solve(scenario, "fftcg", "operator", "mid")
    assert outcome.status == "optimal"
    assert outcome.trajectory.cost == pytest.approx(reference, rel=1e-6)
    assert outcome.trajectory.cost == pytest.approx(REFERENCE[ride], rel=1e-5)
    # Strictly feasible iterates: no limit exceeded at all (beyond rounding).
    assert outcome.trajectory.max_violation_rel <= 1e-12
    assert outcome.residuals.dual <= 1e-6 and outcome.residuals.gap <= 1e-6


def test_multipliers_map_onto_the_standard_form() -> None:
    problem = build_problem(make_scenario(trajectory={"builtin": "surge-ramp"}))
    op = operator_form(problem)
    result = fftcg(op, FFTCGSettings(eps_abs=1e-9))
    recomputed = residuals(standard_form(op), result.x, None, result.z, result.z_box)
    assert recomputed.dual == pytest.approx(result.dual_residual, rel=1e-6, abs=1e-12)
    assert result.status == "optimal" and recomputed.dual <= 1e-9


def test_iteration_counts_do_not_grow_with_N() -> None:
    counts = {}
    for duration in (10.0, 100.0):
        op = operator_form(
            build_problem(make_scenario(trajectory={"builtin": "random", "duration": duration, "seed": 0}))
        )
        result = fftcg(op, FFTCGSettings(eps_abs=1e-6))
        assert result.status in ("optimal", "inaccurate")
        counts[duration] = (result.iterations, max(result.cg_iterations))
    assert counts[100.0][0] <= 2 * counts[10.0][0], counts
    assert counts[100.0][1] <= 50, counts


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"eps_abs": 0.0}, "eps_abs"),
        ({"step_fraction": 1.0}, "step_fraction"),
        ({"max_iter": 0}, "max_iter"),
        ({"cg_rtol": 2.0}, "cg_rtol"),
    ],
)
def test_settings_are_validated(kwargs, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        FFTCGSettings(**kwargs)
