"""The in-house solver: its exact Riccati preconditioner and its answers."""

import numpy as np
import pytest
from qpwash.solvers.ipm import gen_rows, loop
from qpwash.solvers.ipm.loop import Settings
from qpwash.solvers.ipm.riccati import RiccatiFactor, StageModel, augmented_model
from qpwash.solvers.ipm.structure import KINEMATIC, Stages

from qpwash.forms import condensed_form, operator_form
from qpwash.forms.condensed import kinematic_L
from qpwash.forms.standard import residuals, standard_form
from qpwash.pipeline import solve
from qpwash.problem import build_problem

from .conftest import make_scenario
from .reference import certified_reference


def fftcg(op, settings: Settings):
    """The in-house interior point on one 2-DOF operator form."""
    return loop.solve(Stages.of_pair(op), settings)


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


@pytest.mark.parametrize("segment", [None, 1, 37])
@pytest.mark.parametrize("spread", [0, 4])
@pytest.mark.parametrize("head_offset", [0.0, 0.9])
def test_riccati_solve_is_the_exact_inverse(spread: int, head_offset: float, segment: int | None) -> None:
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
    model = augmented_model(m.A, m.B, m.C, m.D, problem.dt)
    factor = RiccatiFactor(StageModel.of_pair(model, 2 * problem.Q, 3), d_in, w_state, segment=segment)
    S = dense_newton_matrix(problem, d_in, w_state)
    r = rng.standard_normal((n, 2))
    x = factor.solve(r).reshape(-1)
    ref = np.linalg.solve(S, r.reshape(-1))
    assert np.linalg.norm(x - ref) / np.linalg.norm(ref) < 1e-9
    # The right-hand side given at construction (backward pass fused with the factor pass).
    fused = RiccatiFactor(StageModel.of_pair(model, 2 * problem.Q, 3), d_in, w_state, segment=segment, rhs=r)
    np.testing.assert_allclose(fused.first_solution().reshape(-1), x, rtol=0, atol=1e-12 * np.max(np.abs(x)))
    with pytest.raises(ValueError, match="right-hand side"):
        fused.first_solution()


@pytest.mark.parametrize("kinematic", [("v", "d"), ("d",), ("theta",), ()])
def test_riccati_with_fewer_platform_states(kinematic) -> None:
    # Leaving out the states whose limit is infinite gives the same solve as zero weights on them.
    problem = build_problem(make_scenario(trajectory={"builtin": "random", "duration": 1.0, "seed": 3}))
    n, m = problem.n, problem.model
    kept = [name for name in KINEMATIC if name in kinematic or (name == "v" and "d" in kinematic)]
    cols = [KINEMATIC.index(name) for name in kept]
    rng = np.random.default_rng(1)
    w_full = np.zeros((n, 3))
    for name in kinematic:
        w_full[1:, KINEMATIC.index(name)] = 10.0 ** rng.uniform(-2, 3, n - 1)
    d_in = 2 * problem.R + rng.uniform(0, 5, (n, 2))
    full_model = StageModel.of_pair(augmented_model(m.A, m.B, m.C, m.D, problem.dt), 2 * problem.Q, 3)
    full = RiccatiFactor(full_model, d_in, w_full)
    small_model = augmented_model(m.A, m.B, m.C, m.D, problem.dt, kinematic)
    assert small_model[0].shape[0] == m.A.shape[0] + len(kept)
    small = RiccatiFactor(StageModel.of_pair(small_model, 2 * problem.Q, len(cols)), d_in, w_full[:, cols])
    r = rng.standard_normal((n, 2))
    assert np.allclose(small.solve(r), full.solve(r), rtol=1e-10, atol=1e-12)


def test_riccati_rejects_bad_arguments() -> None:
    problem = build_problem(make_scenario(trajectory={"builtin": "surge-ramp"}))
    m = problem.model
    model = augmented_model(m.A, m.B, m.C, m.D, problem.dt)
    with pytest.raises(ValueError, match="unknown kinematic"):
        augmented_model(m.A, m.B, m.C, m.D, problem.dt, ("x",))
    with pytest.raises(ValueError, match="segment"):
        RiccatiFactor(
            StageModel.of_pair(model, 2 * problem.Q, 3), np.ones((5, 2)), np.zeros((5, 3)), segment=0
        )


REFERENCE = {"doublet-pitch": 218.567, "surge-ramp": 0.199798, "pitch-surge": 220.674}


@pytest.mark.parametrize("ride", sorted(REFERENCE))
def test_fftcg_reaches_the_reference_optimum_inside_the_limits(ride: str) -> None:
    scenario = make_scenario(trajectory={"builtin": ride})
    reference = certified_reference(scenario, "high", rel=1e-6)
    outcome = solve(scenario, "fftcg", "operator", "mid")
    assert outcome.status == "optimal"
    reference.assert_matches(outcome.trajectory.cost, outcome.certificate, 1e-6, ride)
    assert outcome.trajectory.cost == pytest.approx(REFERENCE[ride], rel=1e-5)
    # Strictly feasible iterates: no limit exceeded at all (beyond rounding).
    assert outcome.trajectory.max_violation_rel <= 1e-12
    assert outcome.residuals.dual <= 1e-6 and outcome.residuals.gap <= 1e-6


def test_multipliers_map_onto_the_standard_form() -> None:
    problem = build_problem(make_scenario(trajectory={"builtin": "surge-ramp"}))
    op = operator_form(problem)
    result = fftcg(op, Settings(eps=1e-9))
    recomputed = residuals(standard_form(op), result.x, None, result.z, result.z_box)
    assert recomputed.dual == pytest.approx(result.dual_residual, rel=1e-6, abs=1e-12)
    assert result.status == "optimal" and recomputed.dual <= 1e-9


def test_iteration_counts_do_not_grow_with_N() -> None:
    counts = {}
    for duration in (10.0, 100.0):
        op = operator_form(
            build_problem(make_scenario(trajectory={"builtin": "random", "duration": duration, "seed": 0}))
        )
        result = fftcg(op, Settings(eps=1e-6))
        assert result.status == "optimal"
        counts[duration] = result.iterations
    assert counts[100.0] <= 2 * counts[10.0], counts


def test_limited_quantities_and_their_adjoint_match_the_operator_form() -> None:
    # The sweeps' running sums are the operator form's M and L, and adjoint_add is their transpose.
    op = operator_form(
        build_problem(make_scenario(trajectory={"builtin": "random", "duration": 0.7, "seed": 5}))
    )
    n, dt = op.n_samples, op.dt
    kern = gen_rows.kernels(gen_rows.RowPattern(n_pairs=1))
    span = np.array([[0, 5]], dtype=np.int64)  # every quantity a row: (quantity, first sample, weight, other)
    cols = np.array([[q, int(q >= 2), q - 2, q - 2] for q in range(5)], dtype=np.int64)
    no_rows = np.zeros((1, 0, 6))
    rng = np.random.default_rng(3)
    u = rng.standard_normal((n, 2))
    y = np.empty((n, 5))
    kern.values(u, dt, np.zeros((1, 3)), span, cols, no_rows, y)
    mv = op.M.matvec(u.reshape(-1)).reshape(n, 2)
    np.testing.assert_array_equal(y[:, :2], u)
    np.testing.assert_allclose(y[:, 2:4], mv, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(y[:, 4], op.L.matvec(u[:, 1]), rtol=1e-12, atol=1e-12)
    w = rng.standard_normal((n, 5))
    w[0, 2:] = 0.0  # rows k < first are not constrained
    out = np.zeros((n, 2))
    kern.adjoint_add(w, w, False, dt, span, cols, no_rows, out)
    assert float(np.sum(out * u)) == pytest.approx(float(np.sum(w * y)), rel=1e-12)


@pytest.mark.parametrize("settings", [Settings(eps=1e-9, segment=16), Settings(eps=1e-9, cg_max_iter=3)])
def test_segmented_and_refined_solves_give_the_same_answer(settings: Settings) -> None:
    op = operator_form(
        build_problem(make_scenario(trajectory={"builtin": "random", "duration": 3.0, "seed": 1}))
    )
    plain = fftcg(op, Settings(eps=1e-9))
    other = fftcg(op, settings)
    assert plain.status == other.status == "optimal"
    assert op.objective(other.x) == pytest.approx(op.objective(plain.x), rel=1e-9)
    np.testing.assert_allclose(other.x, plain.x, rtol=0, atol=1e-6 * np.max(np.abs(plain.x)))
    if settings.cg_max_iter:
        assert len(other.cg_iterations) == 2 * other.iterations


def test_warmup_runs() -> None:
    from qpwash.solvers import get_backend

    for name in ("fftcg", "fftcg_stored"):
        backend = get_backend(name)
        assert backend.warmup is not None
        backend.warmup()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"eps": 0.0}, "eps"),
        ({"cg_max_iter": -1}, "cg_max_iter"),
        ({"step_fraction": 1.0}, "step_fraction"),
        ({"max_iter": 0}, "max_iter"),
        ({"cg_rtol": 2.0}, "cg_rtol"),
        ({"segment": 0}, "segment"),
    ],
)
def test_settings_are_validated(kwargs, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Settings(**kwargs)
