"""The yardstick: one certificate for every form, checked against dense algebra and perturbations."""

from __future__ import annotations

import numpy as np
import pytest

from qpwash.certificate import certify, cost_and_gradient, limit_adjoint, limit_quantities
from qpwash.forms import build_form, condensed_form
from qpwash.forms.lifted import N_STATES, STAGE_SIZE
from qpwash.forms.standard import StandardQP, residuals
from qpwash.pipeline import solve
from qpwash.problem import build_problem
from qpwash.simulator import platform_states

from .conftest import make_scenario

FORMS = ("condensed-dense", "condensed-sparse", "lifted", "operator")
MID = 1e-6


def _scenario():
    return make_scenario(
        dt=0.02,
        trajectory={"builtin": "random", "duration": 6.0, "seed": 4},
        simulator={"head_offset": 0.7, "theta_max": 0.4},
    )


@pytest.fixture(scope="module")
def exact():
    """A high-accuracy optimum (u, lambda) of a small scenario where several limits bind."""
    scenario = _scenario()
    problem = build_problem(scenario)
    qp = build_form(problem, "lifted")
    outcome = solve(scenario, "piqp", "lifted", "high")
    assert str(outcome.status) == "optimal"
    from qpwash.solvers import get_backend, get_profile

    result = get_backend("piqp").solve(qp, get_profile("high"))  # type: ignore[misc]
    lam = qp.limit_multipliers(result.y, result.z, result.z_box)
    assert lam is not None and np.count_nonzero(np.abs(lam) > 1e-8) > 5  # limits bind
    return problem, qp.to_inputs(result.x), lam


def _in_form(problem, kind: str, u: np.ndarray, lam: np.ndarray):
    """The answer (u, lambda) written in the variables of a form, then read back as the pipeline does."""
    form = build_form(problem, kind.split("-")[0], dense=kind == "condensed-dense")
    if form.form == "lifted":
        A, B = problem.model.A, problem.model.B
        x_e = np.zeros((problem.n, 8))
        for k in range(problem.n - 1):
            x_e[k + 1] = A @ x_e[k] + B @ (u[k] - problem.u_a[k])
        theta, v, d = platform_states(u, problem.dt)
        stage = np.zeros((problem.n, STAGE_SIZE))
        stage[:, :8] = x_e
        stage[:, 8:N_STATES] = np.column_stack([theta, v, d])
        stage[:, N_STATES:] = u
        x = stage.reshape(-1)
    else:
        x = u.reshape(-1).copy()
    mult = form.form_multipliers(lam)
    back = form.limit_multipliers(mult["y"], mult["z"], mult["z_box"])
    return form.to_inputs(x), back


def test_gradient_and_adjoint_equal_the_dense_matrices() -> None:
    problem = build_problem(_scenario())
    dense = condensed_form(problem, dense=True)
    rng = np.random.default_rng(0)
    u = rng.standard_normal((problem.n, 2))
    cost, grad, _, _ = cost_and_gradient(problem, u)
    x = u.reshape(-1)
    assert cost == pytest.approx(dense.objective(x), rel=1e-11)
    np.testing.assert_allclose(
        grad.reshape(-1), dense.H @ x + dense.c, rtol=0, atol=1e-9 * np.abs(dense.c).max()
    )
    lam = rng.standard_normal((problem.n, 5))
    lam[0, 2:] = 0.0
    z6 = np.zeros(6 * problem.n)
    z6[: 2 * problem.n].reshape(problem.n, 2)[:] = lam[:, 2:4]
    z6[4 * problem.n : 5 * problem.n] = lam[:, 4]
    expected = lam[:, :2].reshape(-1) + dense.F[4 * problem.n :].T @ z6
    np.testing.assert_allclose(limit_adjoint(problem, lam).reshape(-1), expected, rtol=1e-12, atol=1e-12)
    y = limit_quantities(problem, u)
    np.testing.assert_allclose(y[:, 2:4].reshape(-1), dense.M @ x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(y[:, 4], dense.L @ u[:, 1], rtol=1e-12, atol=1e-12)


def test_one_exact_solution_gets_the_same_certificate_through_every_form(exact) -> None:
    problem, u, lam = exact
    certificates = []
    for kind in FORMS:
        u_back, lam_back = _in_form(problem, kind, u, lam)
        certificates.append(certify(problem, u_back, lam_back))
    first = certificates[0]
    assert first.passes(MID) and first.has_multipliers
    assert first.stationarity_rel < 1e-9 and first.gap_rel < 1e-9 and first.bound_gap_rel < 1e-6
    for other in certificates[1:]:
        assert other.passes(MID)
        for name in ("cost", "stationarity", "complementarity", "gap", "lower_bound"):
            a, b = getattr(first, name), getattr(other, name)
            assert abs(a - b) <= 1e-8 * max(abs(a), abs(b), 1e-300) + 1e-15, name


def _scaled_until(problem, u, target, increase):
    """u scaled by (1 - s) (or 1 + s) with the cost (or the largest excess) raised by ``target``."""
    J0 = certify(problem, u, None).cost

    def measure(s: float) -> float:
        if increase == "cost":
            return certify(problem, (1 - s) * u, None).cost / J0 - 1.0
        return certify(problem, (1 + s) * u, None).excess_rel

    lo, hi = 0.0, 0.5
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if measure(mid) < target else (lo, mid)
    return (1 - hi) * u if increase == "cost" else (1 + hi) * u


@pytest.mark.parametrize("kind", FORMS)
def test_perturbed_solutions_fail_at_mid_on_every_form(exact, kind: str) -> None:
    problem, u, lam = exact
    off_cost = _scaled_until(problem, u, 1e-4, "cost")
    over_limit = _scaled_until(problem, u, 1e-4, "excess")
    rng = np.random.default_rng(1)
    scrambled = lam[rng.permutation(problem.n)]
    for label, (uu, ll) in {
        "cost off by 1e-4": (off_cost, lam),
        "limit exceeded by 1e-4": (over_limit, lam),
        "multipliers scrambled": (u, scrambled),
    }.items():
        u_back, lam_back = _in_form(problem, kind, uu, ll)
        cert = certify(problem, u_back, lam_back)
        assert not cert.passes(MID), f"{kind}: {label} passed: {cert}"
        assert cert.failures(MID), label
    # the bound stays a lower bound of the optimum, whatever the multipliers
    J_star = certify(problem, u, lam).cost
    for ll in (lam, scrambled, np.abs(lam), 0.0 * lam):
        assert certify(problem, off_cost, ll).lower_bound <= J_star * (1 + 1e-12)


def test_without_multipliers_only_the_excess_is_known(exact) -> None:
    problem, u, _ = exact
    cert = certify(problem, u, None)
    assert not cert.has_multipliers and cert.lower_bound == -np.inf
    assert cert.failures(MID) == [
        "relative dual residual not defined (no multipliers)",
        "relative duality gap not defined (no multipliers)",
    ]


def test_infinite_bounds_are_ignored_in_the_form_gap() -> None:
    # qpsolvers' convention: a multiplier of 5e-18 on a bound that does not exist changes nothing
    qp = StandardQP(
        P=np.eye(2), q=np.array([-1.0, 0.0]), lb=np.array([-np.inf, -1.0]), ub=np.array([np.inf, 1.0])
    )
    x = np.array([1.0, 0.0])
    clean = residuals(qp, x, z_box=np.zeros(2))
    dirty = residuals(qp, x, z_box=np.array([5e-18, 0.0]))
    assert np.isfinite(dirty.gap) and dirty.gap == pytest.approx(clean.gap, abs=1e-15)


def test_the_pipeline_downgrades_and_says_why() -> None:
    # OSQP at max_iter keeps its status; fftcg and PIQP are certified on the same ride
    scenario = make_scenario(trajectory={"builtin": "pitch-surge", "duration": 2.0})
    good = solve(scenario, "fftcg", "operator", "mid")
    assert str(good.status) == "optimal" and good.certificate is not None and good.certificate.passes(MID)
    piqp = solve(scenario, "piqp", "lifted", "high")
    assert piqp.certificate is not None and piqp.certificate.passes(1e-9)
    assert abs(good.certificate.cost - piqp.certificate.cost) <= 1e-6 * piqp.certificate.cost
    assert piqp.certificate.lower_bound <= good.certificate.cost
