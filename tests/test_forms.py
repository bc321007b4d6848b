import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpwash.forms import condensed_form, lifted_form, operator_form
from qpwash.forms.condensed import kinematic_L, kinematic_M
from qpwash.problem import build_problem
from qpwash.simulator import platform_states

from .conftest import make_scenario


@pytest.fixture(scope="module")
def forms():
    scenario = make_scenario(
        trajectory={"builtin": "random", "duration": 3.0, "seed": 5},
        simulator={"head_offset": 0.7},
    )
    problem = build_problem(scenario)
    return problem, condensed_form(problem), operator_form(problem)


def rel(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_L_and_M_agree_with_the_recursion() -> None:
    n, dt = 50, 0.02
    u = np.random.default_rng(0).standard_normal((n, 2))
    theta, v, d = platform_states(u, dt)
    # Direct recursion, written out.
    th, vv, dd = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(n - 1):
        th[k + 1] = th[k] + u[k, 0] * dt
        vv[k + 1] = vv[k] + u[k, 1] * dt
        dd[k + 1] = dd[k] + vv[k] * dt + 0.5 * u[k, 1] * dt**2
    np.testing.assert_allclose(theta, th, atol=1e-14)
    np.testing.assert_allclose(v, vv, atol=1e-14)
    np.testing.assert_allclose(d, dd, atol=1e-14)
    np.testing.assert_allclose(kinematic_M(n, dt) @ u[:, 0], th, atol=1e-14)
    np.testing.assert_allclose(kinematic_L(n, dt) @ u[:, 1], dd, atol=1e-14)
    # L is strictly lower triangular with 1, 3, 5, ... dt^2/2 below the diagonal.
    L = kinematic_L(4, 1.0).toarray()
    np.testing.assert_array_equal(L, 0.5 * np.array([[0, 0, 0, 0], [1, 0, 0, 0], [3, 1, 0, 0], [5, 3, 1, 0]]))


@pytest.mark.parametrize("name", ["K", "H", "M", "F"])
def test_operator_products_equal_dense(forms, name: str) -> None:
    _, cond, op = forms
    dense = {"K": cond.K, "H": cond.H, "M": cond.M, "F": cond.F}[name]
    operator = getattr(op, name)
    rng = np.random.default_rng(1)
    for _ in range(3):
        x = rng.standard_normal(operator.shape[1])
        y = rng.standard_normal(operator.shape[0])
        assert rel(operator.matvec(x), dense @ x) < 1e-10
        assert rel(operator.rmatvec(y), dense.T @ y) < 1e-10


def test_operator_L_and_linear_term(forms) -> None:
    _, cond, op = forms
    a = np.random.default_rng(2).standard_normal(cond.n_samples)
    assert rel(op.L.matvec(a), cond.L @ a) < 1e-12
    assert rel(op.L.rmatvec(a), cond.L.T @ a) < 1e-12
    assert rel(op.c, cond.c) < 1e-10
    assert op.constant == pytest.approx(cond.constant, rel=1e-10)
    np.testing.assert_array_equal(op.g, cond.g)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(min_value=3, max_value=300), seed=st.integers(0, 2**31 - 1))
def test_adjoint_identity(n: int, seed: int) -> None:
    scenario = make_scenario(trajectory={"builtin": "surge-ramp", "duration": (n - 1) * 0.01})
    op = operator_form(build_problem(scenario))
    rng = np.random.default_rng(seed)
    for operator in (op.K, op.H, op.M, op.L, op.F):
        x = rng.standard_normal(operator.shape[1])
        y = rng.standard_normal(operator.shape[0])
        lhs = y @ operator.matvec(x)
        rhs = operator.rmatvec(y) @ x
        assert abs(lhs - rhs) <= 1e-11 * max(1.0, np.linalg.norm(y) * np.linalg.norm(operator.matvec(x)))


def test_cost_is_the_same_in_every_form(forms) -> None:
    # J of an arbitrary (even infeasible) input, four ways.
    from qpwash.trajectory import evaluate

    problem, cond, op = forms
    lift = lifted_form(problem)
    u = np.random.default_rng(6).standard_normal((problem.n, 2))
    J = evaluate(problem, u).cost
    assert cond.objective(u.reshape(-1)) == pytest.approx(J, rel=1e-10)
    assert op.objective(u.reshape(-1)) == pytest.approx(J, rel=1e-10)
    # Lifted: fill the states by simulation so that Ax = b holds.
    z = np.zeros((problem.n, 13))
    xe = np.zeros(8)
    theta, v, d = platform_states(u, problem.dt)
    for k in range(problem.n):
        z[k, :8] = xe
        xe = problem.model.A @ xe + problem.model.B @ (u[k] - problem.u_a[k])
    z[:, 8], z[:, 9], z[:, 10], z[:, 11:] = theta, v, d, u
    x = z.reshape(-1)
    assert np.max(np.abs(lift.A @ x - lift.b)) < 1e-10
    assert lift.objective(x) == pytest.approx(J, rel=1e-10)
    np.testing.assert_array_equal(lift.to_inputs(x), u)


def test_infinite_limits_drop_rows() -> None:
    problem = build_problem(make_scenario(simulator={"v_max": "inf", "d_max": float("inf")}))
    cond = condensed_form(problem)
    assert cond.G.shape[0] == 0
    problem = build_problem(make_scenario(simulator={"theta_max": 0.3}))
    cond = condensed_form(problem)
    # theta and v rows for k = 1..N (k = 0 is identically zero), and d rows.
    assert cond.G.shape[0] == 4 * problem.N + 2 * problem.N


def test_operator_standard_form_is_the_limit_rows_of_F() -> None:
    # The residual check's G, G^T and h for the operator form are F's rows 4n: and g's.
    from qpwash.forms.standard import standard_form

    op = operator_form(
        build_problem(make_scenario(trajectory={"builtin": "random", "duration": 0.5, "seed": 4}))
    )
    n2 = op.n_var
    std = standard_form(op)
    rng = np.random.default_rng(0)
    x = rng.standard_normal(n2)
    z = rng.standard_normal(3 * n2)
    np.testing.assert_allclose(std.G @ x, op.F.matvec(x)[2 * n2 :], rtol=0, atol=1e-12)
    full = np.zeros(5 * n2)
    full[2 * n2 :] = z
    np.testing.assert_allclose(std.G.T @ z, op.F.rmatvec(full), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(std.h(), op.g[2 * n2 :])
    assert std.G.shape == (3 * n2, n2)
