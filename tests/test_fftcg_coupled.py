"""fftcg and the operator form with coupled hexapod rows (issue 13): one interior point over the pairs."""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import pytest
from qpwash.solvers import Status, get_backend, get_profile
from qpwash.solvers.ipm import loop
from qpwash.solvers.ipm.gen_rows import MODE_MAX_STEP
from qpwash.solvers.ipm.loop import Settings, stages_of
from qpwash.solvers.ipm.riccati import RiccatiFactor, stage_model
from qpwash.solvers.ipm.rows import Rows
from qpwash.solvers.ipm.structure import split_coupled

from qpwash.forms import build_form
from qpwash.forms.stacked import coupling_matrix
from qpwash.forms.standard import residuals, standard_form
from qpwash.pipeline import reduce, solve
from qpwash.scenario import scenario_from_dict
from qpwash.sixdof import SixDofProblem
from qpwash.workspace import CouplingRows

from .reference import certified_reference

BASE: dict[str, Any] = {
    "dof": 6,
    "dt": 0.02,
    "trajectory": {"builtin": "random6", "duration": 1.0, "seed": 2, "rate_rms": 0.4, "acc_rms": 1.0},
    "vestibular": {"preset": "reid-nahon"},
    "simulator": {"preset": "eclipse-ii", "phi_max": 0.1, "theta_max": 0.1, "psi_max": 0.1},
}
BINDING = {"preset": "generic", "l_min": 0.29, "l_max": 0.305}  # legs that bind on this ride


def scenario(duration: float = 1.0, preset: str = "reid-nahon", **simulator: Any) -> Any:
    data = copy.deepcopy(BASE)
    data["trajectory"]["duration"] = duration
    data["vestibular"]["preset"] = preset
    data["simulator"].update(simulator)
    return scenario_from_dict(data)


def problem_of(sc: Any) -> SixDofProblem:
    problem = reduce(sc)
    assert isinstance(problem, SixDofProblem)
    return problem


def two_pair_problem() -> SixDofProblem:
    """Pitch-surge and roll-sway only (yaw and heave zero), coupled by the cylinder: m = 4."""
    sc = scenario(cylinder={"radius": 0.02})
    u = np.zeros_like(sc.ride.u)
    u[:, [0, 1, 3, 4]] = sc.ride.u[:, [0, 1, 3, 4]]
    problem = problem_of(sc.with_ride(dataclasses.replace(sc.ride, u=u)))
    assert problem.pairs == ("pitch-surge", "roll-sway")
    return problem


def relinearised(problem: SixDofProblem) -> SixDofProblem:
    """The problem with its legs linearised per sample about a pose of PIQP's answer (rows differ by k)."""
    outcome = solve(problem, "piqp", "lifted", "mid")
    out = problem.relinearised(problem.pose(outcome.trajectory.u_s))
    assert out.coupling is not None and out.coupling.F.ndim == 3
    return out


# ---------------------------------------------------------------- the operator form's rows
@pytest.mark.parametrize("per_sample", [False, True])
def test_operator_rows_and_adjoint_equal_the_condensed_and_lifted_matrices(per_sample: bool) -> None:
    problem = problem_of(scenario(0.4, hexapod=BINDING, cylinder={"radius": 0.03}))
    if per_sample:
        problem = relinearised(problem)
    op, cond, lifted = (build_form(problem, f) for f in ("operator", "condensed", "lifted"))
    C = op.coupling_operator
    dense = np.column_stack([C.matvec(e) for e in np.eye(C.shape[1])])
    ref, _, _ = coupling_matrix(problem, cond.parts)
    assert np.array_equal(dense != 0, ref.toarray() != 0)
    assert np.max(np.abs(dense - ref.toarray())) <= 1e-15
    adjoint = np.column_stack([C.rmatvec(e) for e in np.eye(C.shape[0])])
    assert np.max(np.abs(adjoint - dense.T)) <= 1e-15
    # The lifted form's coupling rows on the same inputs, and the standard views' last rows.
    rng = np.random.default_rng(0)
    u = rng.standard_normal(problem.u_a.shape)
    x_op, x_lifted = cond.from_inputs(u), lifted.from_inputs(u)  # the operator form has the condensed layout
    lifted_rows, _, _ = coupling_matrix(problem, lifted.parts)
    assert np.max(np.abs(C.matvec(x_op) - lifted_rows @ x_lifted)) <= 1e-13
    view_op, view_cond = standard_form(op), standard_form(cond)
    tail = 2 * C.shape[0]
    assert np.max(np.abs((view_op.G @ x_op)[-tail:] - (view_cond.G @ x_op)[-tail:])) <= 1e-13
    assert np.array_equal(view_op.array("h")[-tail:], view_cond.h[-tail:])
    z = rng.standard_normal(view_op.G.shape[0])
    z_cond = np.zeros(view_cond.G.shape[0])
    z_cond[-tail:] = z[-tail:]
    z[:-tail] = 0.0
    assert np.max(np.abs(view_op.G.T @ z - view_cond.G.T @ z_cond)) <= 1e-13


@pytest.mark.parametrize("which", ["hexapod", "two pairs", "per sample"])
def test_the_coupled_riccati_solve_is_exact(which: str) -> None:
    problem = {
        "hexapod": lambda: problem_of(scenario(0.6, hexapod=BINDING, cylinder={"radius": 0.03})),
        "two pairs": two_pair_problem,
        "per sample": lambda: relinearised(problem_of(scenario(0.6, hexapod=BINDING))),
    }[which]()
    op = build_form(problem, "operator")
    stages = stages_of(op)
    rows = Rows(stages)
    model = stage_model(stages)
    rng = np.random.default_rng(1)
    sig = np.where(rows.active, rng.uniform(0.0, 1e4, rows.active.shape), 0.0)
    # Multipliers whose barrier weights z_l/s_l + z_h/s_h are sig at the rest start u = 0.
    u0 = np.zeros((problem.n, stages.m))
    s_l, s_h = rows.slacks(u0)
    z_l, z_h = 0.5 * sig * s_l, 0.5 * sig * s_h
    two_r = np.concatenate([2.0 * np.asarray(p.R) for p in op.parts])
    factor = RiccatiFactor.from_weights(
        model,
        problem.n,
        rows.barrier_weights(u0, z_l, z_h, two_r, None),
        terminal=rows.terminal_weights(u0, z_l, z_h),
    )
    r = rng.standard_normal((problem.n, 2 * len(op.parts)))
    x = factor.solve(r)
    zero = np.zeros_like(stages.p0)

    def S(v: np.ndarray) -> np.ndarray:  # H v + C' Sigma C v, by the forms' operators
        out = np.column_stack(
            [
                np.asarray(p.H.matvec(v[:, 2 * i : 2 * i + 2].reshape(-1))).reshape(-1, 2)
                for i, p in enumerate(op.parts)
            ]
        )
        rows.adjoint_add(sig * rows.values(v, zero), None, out)
        return out

    assert np.max(np.abs(S(x) - r)) <= 1e-9 * np.max(np.abs(r))


@pytest.mark.parametrize("which", ["hexapod", "per sample"])
def test_the_sweeps_see_the_rows_of_a_direction_as_values_does(which: str) -> None:
    # The step to the boundary comes from the sweep's own sums of the direction (C du in the
    # Riccati recursion's arithmetic); it must be the one the rows' values give, coupled rows too.
    problem = {
        "hexapod": lambda: problem_of(scenario(0.6, hexapod=BINDING, cylinder={"radius": 0.03})),
        "per sample": lambda: relinearised(problem_of(scenario(0.6, hexapod=BINDING))),
    }[which]()
    stages = stages_of(build_form(problem, "operator"))
    rows = Rows(stages)
    rng = np.random.default_rng(4)
    u = np.zeros((problem.n, stages.m))
    du = rng.standard_normal(u.shape)
    z = np.where(rows.active, 1.0, 0.0)
    a_p, _ = rows.sweep(MODE_MAX_STEP, du, None, 0.0, 0.0, u, z.copy(), z.copy())
    s_l, s_h = rows.slacks(u)
    dy = rows.values(du, np.zeros_like(stages.p0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dy < 0, -s_l / dy, np.where(dy > 0, s_h / dy, np.inf))
    expected = float(np.min(np.where(rows.active, ratio, np.inf)))
    assert a_p == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------------- fftcg against PIQP and Clarabel
CASES = {
    "legs and cylinder": lambda: scenario(hexapod=BINDING, cylinder={"radius": 0.03}),
    "head offset, telban-cardullo": lambda: scenario(
        preset="telban-cardullo", head_offset=0.8, hexapod=BINDING
    ),
    "generic-1m, tight stroke": lambda: scenario(
        hexapod={"preset": "generic-1m", "l_min": 1.31, "l_max": 1.36}
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fftcg_agrees_with_the_certified_reference_on_the_lifted_form(case: str) -> None:
    problem = problem_of(CASES[case]())
    ours = solve(problem, "fftcg", "operator", "high")
    assert ours.status == Status.OPTIMAL, ours.message
    assert ours.extras.get("coupled") is True
    assert ours.certificate is not None and ours.certificate.passes(1e-9), ours.certificate.failures(1e-9)
    tried: dict[str, Any] = {}
    certified_reference(problem, "high", rel=1e-6, tried=tried).assert_matches(
        ours.trajectory.cost, ours.certificate, 1e-6, case
    )
    for solver, ref in tried.items():  # every reference that is certified agrees
        assert ref.status != Status.OPTIMAL or abs(ours.trajectory.cost - ref.trajectory.cost) <= 1e-6 * abs(
            ref.trajectory.cost
        ), solver


def test_per_sample_rows_of_a_relinearisation_agree_with_the_reference() -> None:
    problem = relinearised(problem_of(scenario(hexapod=BINDING, cylinder={"radius": 0.03})))
    ours = solve(problem, "fftcg", "operator", "high")
    assert ours.status == Status.OPTIMAL and ours.extras.get("coupled") is True, ours.message
    certified_reference(problem, "high", rel=1e-6).assert_matches(
        ours.trajectory.cost, ours.certificate, 1e-6
    )


def test_the_high_profile_reaches_the_rounding_floor_at_n_6000() -> None:
    # dt = 0.01, 60 s: without the slack floors (_FLOOR_FACTOR = 0) this run ends inaccurate, a slack
    # lost to rounding at every step length, relative dual residual 1.1e-9 (docs/six_dof.md §5).
    data = copy.deepcopy(BASE)
    data["dt"] = 0.01
    data["trajectory"].update(duration=60.0, rate_rms=0.3, acc_rms=0.5, seed=0)
    data["simulator"] = {"preset": "eclipse-ii", "hexapod": "generic", "cylinder": {"radius": 0.0372}}
    outcome = solve(scenario_from_dict(data), "fftcg", "operator", "high")
    assert outcome.status == Status.OPTIMAL, outcome.message
    assert outcome.certificate is not None and outcome.certificate.passes(1e-9), outcome.certificate.failures(
        1e-9
    )


def test_the_legs_bind_in_the_cases() -> None:
    # Without the workspace rows the cost is lower by more than the 1e-6 agreement asked above.
    base = solve(scenario(), "fftcg", "operator", "high").trajectory.cost
    legs = solve(
        scenario(hexapod=BINDING, cylinder={"radius": 0.03}), "fftcg", "operator", "high"
    ).trajectory.cost
    assert legs > base * (1 + 1e-3)


def test_the_two_pair_cylinder_problem() -> None:
    problem = two_pair_problem()
    ours = solve(problem, "fftcg", "operator", "high")
    assert ours.status == Status.OPTIMAL and ours.extras.get("coupled") is True, ours.message
    certified_reference(problem, "high", rel=1e-6).assert_matches(
        ours.trajectory.cost, ours.certificate, 1e-6
    )


def test_a_pair_no_coupled_row_reads_is_solved_apart() -> None:
    problem = problem_of(scenario(cylinder={"radius": 0.02}))  # the cylinder reads x and y only
    assert problem.pairs == ("pitch-surge", "roll-sway", "yaw-heave")
    ours = solve(problem, "fftcg", "operator", "high")
    assert ours.status == Status.OPTIMAL, ours.message
    assert ours.extras["coupled_pairs"] == ["pitch-surge", "roll-sway"]
    assert ours.extras["apart_pairs"] == ["yaw-heave"]
    assert ours.certificate is not None and ours.certificate.passes(1e-9), ours.certificate.failures(1e-9)
    certified_reference(problem, "high", rel=1e-6).assert_matches(
        ours.trajectory.cost, ours.certificate, 1e-6
    )


def test_a_hexapod_that_never_binds_gives_the_per_pair_answer() -> None:
    alone = solve(scenario(), "fftcg", "operator", "high")
    assert "coupled" not in alone.extras  # pair by pair
    big = solve(scenario(hexapod="generic-1m"), "fftcg", "operator", "high")
    assert big.extras.get("coupled") is True and big.status == Status.OPTIMAL, big.message
    assert abs(big.trajectory.cost - alone.trajectory.cost) <= 1e-9 * alone.trajectory.cost


def test_internal_dual_residual_equals_the_recomputed_one() -> None:
    problem = problem_of(scenario(hexapod=BINDING, cylinder={"radius": 0.03}))
    form = build_form(problem, "operator")
    result = get_backend("fftcg").solve(form, get_profile("high"))  # type: ignore[misc]
    quality = residuals(standard_form(form), result.x, result.y, result.z, result.z_box)
    internal = result.extras["dual_residual_internal"]
    assert abs(quality.dual - internal) <= 1e-9 * max(1.0, float(np.max(np.abs(standard_form(form).q))))
    lam_c = form.coupling_multipliers(result.z)
    assert lam_c is not None and np.max(np.abs(lam_c)) > 0


def test_sequential_qp_with_fftcg_brings_the_exact_legs_within_their_stroke() -> None:
    hexapod = {"preset": "generic", "l_min": 0.285, "l_max": 0.31}
    once = solve(scenario(2.0, hexapod=hexapod), "fftcg", "operator", "mid")
    assert once.extras["legs"]["worst"] > 1e-6  # the neutral linearisation is off
    sqp = solve(scenario(2.0, hexapod={**hexapod, "relinearise": 6}), "fftcg", "operator", "mid")
    assert 1 <= sqp.extras["sqp_iterations"] <= 6
    assert sqp.extras["legs"]["worst"] <= 1e-6
    assert sqp.status == Status.OPTIMAL, sqp.message


# ---------------------------------------------------------------- failures are statuses
def test_no_strictly_feasible_start_is_an_error_status() -> None:
    problem = problem_of(scenario(0.4, hexapod=BINDING))
    assert problem.coupling is not None
    c = problem.coupling
    lo = c.lo.copy()
    lo[0] = 0.001  # leg 1 must be 1 mm longer than its neutral linearisation gives at rest
    shifted = CouplingRows(F=c.F, lo=lo, hi=c.hi, labels=c.labels)
    bad = dataclasses.replace(problem, coupling=shifted)
    outcome = solve(bad, "fftcg", "operator", "mid")
    assert outcome.backend_status == Status.ERROR
    assert "no strictly feasible start" in outcome.message


def test_a_poisoned_newton_step_returns_a_status_and_the_last_iterate(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    problem = problem_of(scenario(0.4, hexapod=BINDING))
    form = build_form(problem, "operator")
    calls = [0]
    real = RiccatiFactor.first_solution

    def poisoned(self: RiccatiFactor) -> np.ndarray:
        calls[0] += 1
        out = real(self)
        if calls[0] > 3:  # the fourth iteration's predictor
            out[3, 0] = np.nan
        return out

    monkeypatch.setattr(RiccatiFactor, "first_solution", poisoned)
    joint, _, _ = split_coupled(form)
    result = loop.solve(stages_of(joint), Settings(eps=1e-9))
    assert result.status == "inaccurate"
    assert "predictor direction is not finite" in result.message
    assert np.all(np.isfinite(result.x)) and result.iterations == 3


# ---------------------------------------------------------------- a window with coupled rows (issue 21)
def coupled_window(terminal: bool = True, moving: bool = True) -> SixDofProblem:
    """A 0.5 s window of the binding-legs ride from a moving platform (seeded x0, p0 inside the limits)."""
    problem = problem_of(scenario(2.0, hexapod=BINDING, cylinder={"radius": 0.03}))
    rng = np.random.default_rng(0)
    p0 = [np.array([0.02, 0.05, 0.005]) * rng.uniform(-1, 1, 3) if moving else None for _ in problem.pairs]
    x0 = [0.05 * rng.standard_normal(p.model.A.shape[0]) for p in problem.problems]
    return problem.window(problem.u_a[20:46], x0=x0, p0=p0, terminal=terminal)


def window_answer(window: SixDofProblem, solver: str, kind: str, accuracy: str = "high") -> tuple[Any, Any]:
    """A backend's answer on a six-DOF window, judged by the six-DOF certificate."""
    from qpwash.sixdof import certify6

    qp = build_form(window, kind)
    result = get_backend(solver).solve(qp, get_profile(accuracy))  # type: ignore[misc]
    assert result.status == Status.OPTIMAL, (solver, result.native_status, result.message)
    lam, lam_c = qp.limit_multipliers(result.y, result.z, result.z_box), qp.coupling_multipliers(result.z)
    return result, certify6(window, qp.to_inputs(result.x), lam, lam_c)


@pytest.mark.parametrize("terminal", [True, False])
def test_a_six_dof_window_with_coupled_rows_from_a_moving_platform_equals_piqp(terminal: bool) -> None:
    # The building block of the receding horizon on a hexapod: each pair a window with its start
    # p0 (and terminal rows), the legs and the cylinder coupling them, one interior point.
    window = coupled_window(terminal)
    assert window.terminal == terminal and not window.at_rest and window.rows == window.n + int(terminal)
    _, ref = window_answer(window, "piqp", "lifted")
    assert ref.passes(1e-9), ref.failures(1e-9)
    for solver in ("fftcg", "fftcg_stored"):
        result, cert = window_answer(window, solver, "operator")
        assert result.extras.get("coupled") is True
        assert cert.passes(1e-9), (solver, cert.failures(1e-9))
        assert abs(cert.cost - ref.cost) <= 1e-6 * ref.cost, (solver, cert.cost, ref.cost)
    # The start and the legs both matter: from rest, or without the coupled rows, the optimum moves.
    _, still = window_answer(coupled_window(terminal, moving=False), "fftcg", "operator")
    free = dataclasses.replace(window, coupling=None)
    _, loose = window_answer(free, "fftcg", "operator")
    assert abs(still.cost - ref.cost) > 1e-3 * ref.cost and abs(loose.cost - ref.cost) > 1e-3 * ref.cost


def test_the_coupled_rows_of_a_window_are_the_same_in_every_form() -> None:
    window = coupled_window()
    op, cond, lifted = (build_form(window, f) for f in ("operator", "condensed", "lifted"))
    rng = np.random.default_rng(0)
    u = 0.1 * rng.standard_normal(window.u_a.shape)
    x_op, x_lifted = cond.from_inputs(u), lifted.from_inputs(u)
    tail = 2 * window.coupling.m * window.rows
    views = [standard_form(f) for f in (op, cond, lifted)]
    values = [
        (v.G @ x)[-tail:] - v.array("h")[-tail:] for v, x in zip(views, (x_op, x_op, x_lifted), strict=True)
    ]
    for other in values[1:]:
        np.testing.assert_allclose(values[0], other, rtol=0, atol=1e-12)
    # G x - h of the upper rows is F q - hi with the exact pose from the pairs' starts.
    F, _, hi = window.coupling.at(window.rows)
    exact = np.einsum("nij,nj->ni", F, window.pose(u)) - hi
    np.testing.assert_allclose(values[0][: tail // 2], exact.T.reshape(-1), rtol=0, atol=1e-12)
