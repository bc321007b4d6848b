"""The hexapod's sequential QP (issue 24): the legs' curvature, the step test, the exact-leg KKT residual."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from qpwash.solvers import Status

from qpwash.errors import FormError
from qpwash.forms import build_form
from qpwash.forms.standard import standard_form
from qpwash.hexapod import hexapod_preset
from qpwash.pipeline import _solve_once, reduce, solve
from qpwash.pose_weight import PoseWeight, leg_curvature
from qpwash.scenario import load_scenario
from qpwash.sixdof import SixDofProblem, certify6, evaluate6
from qpwash.sqp import LEG_TOLERANCE_M, STEP_TOLERANCE_M, STOPS, Trial, exact_kkt, sequential_qp
from qpwash.workspace import exact_legs, trust_rows

from .test_workspace import c1722_head, scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "experiments" / "scenarios"

SMALL_HEXAPOD: dict[str, Any] = {"preset": "generic", "l_min": 0.285, "l_max": 0.31, "relinearise": 12}


def small(duration: float = 2.0, **hexapod: Any) -> SixDofProblem:
    """The random ride of tests/test_workspace.py on a short-stroke generic hexapod (N = 100 at 2 s)."""
    problem = reduce(scenario(duration, hexapod={**SMALL_HEXAPOD, **hexapod}))
    assert isinstance(problem, SixDofProblem)
    return problem


def random_poses(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=[0.01, 0.01, 0.01, 0.05, 0.05, 0.05], size=(n, 6))


@pytest.mark.parametrize("name", ["generic", "simona"])
def test_leg_hessians_are_the_jacobians_derivatives(name: str) -> None:
    geometry = hexapod_preset(name)
    poses = random_poses(4)
    h = 1e-6
    for leg in range(6):
        w = np.zeros(6)
        w[leg] = 1.0
        H = geometry.leg_hessian(poses, w)
        fd = np.empty_like(H)
        for j in range(6):
            e = np.zeros(6)
            e[j] = h
            fd[:, :, j] = (geometry.jacobian(poses + e)[:, leg] - geometry.jacobian(poses - e)[:, leg]) / (
                2 * h
            )
        np.testing.assert_allclose(H, fd, rtol=0, atol=1e-7 * np.max(np.abs(H)))
        np.testing.assert_array_equal(H, np.transpose(H, (0, 2, 1)))
    lam = np.random.default_rng(3).normal(size=(4, 6))  # the weighted sum is linear in the weights
    parts = sum(lam[:, i, None, None] * geometry.leg_hessian(poses, np.eye(6)[i]) for i in range(6))
    np.testing.assert_allclose(geometry.leg_hessian(poses, lam), parts, rtol=1e-12, atol=1e-12)
    # the length is convex in the translation: the translation block of one leg's Hessian is PSD
    for leg in range(6):
        block = geometry.leg_hessian(poses, np.eye(6)[leg])[:, :3, :3]
        assert np.min(np.linalg.eigvalsh(block)) > -1e-12


def test_leg_curvature_keeps_the_psd_part() -> None:
    geometry = hexapod_preset("generic")
    poses = random_poses(50)
    lam = np.random.default_rng(4).normal(scale=100.0, size=(50, 6))  # upper and lower legs active
    exact = geometry.leg_hessian(poses, lam)
    weight = leg_curvature(geometry, poses, lam)
    assert weight.convex and 0.0 < weight.clipped <= 1.0  # a lower leg is concave: something is removed
    scale = np.array([1.0] * 3 + [1.0 / geometry.platform_radius] * 3)  # joint-radius units
    exact_s = exact * scale[:, None] * scale[None, :]
    kept_s = weight.W * scale[:, None] * scale[None, :]
    values, vectors = np.linalg.eigh(exact_s)
    np.testing.assert_allclose(
        kept_s, np.einsum("nij,nj,nkj->nik", vectors, np.maximum(values, 0.0), vectors), atol=1e-9
    )
    assert np.min(np.linalg.eigvalsh(weight.W)) >= -1e-9 * np.max(np.abs(weight.W))
    assert np.min(np.linalg.eigvalsh(kept_s - exact_s)) >= -1e-9  # only negative curvature removed
    np.testing.assert_array_equal(weight.centre, poses)
    raw = leg_curvature(geometry, poses, lam, convexify=False)
    assert not raw.convex
    np.testing.assert_allclose(raw.W, exact, rtol=1e-10, atol=1e-10 * np.max(np.abs(exact)))


@pytest.mark.parametrize(
    ("W", "centre", "message"),
    [
        (np.zeros((2, 6, 6)), np.zeros((3, 6)), "centre"),
        (np.triu(np.ones((6, 6)))[None], np.zeros((1, 6)), "symmetric"),
        (-np.eye(6)[None], np.zeros((1, 6)), "positive semidefinite"),
        (np.full((1, 6, 6), np.nan), np.zeros((1, 6)), "finite"),
    ],
)
def test_bad_pose_weights(W: np.ndarray, centre: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PoseWeight(W=W, centre=centre)


def weighted(problem: SixDofProblem, convexify: bool = True) -> tuple[SixDofProblem, np.ndarray]:
    """The problem re-linearised about a Clarabel answer, with the legs' curvature of its multipliers."""
    outcome = _solve_once(problem, "clarabel", "lifted", "high")
    assert outcome.coupling_lam is not None and np.max(np.abs(outcome.coupling_lam[:, :6])) > 0
    assert problem.hexapod is not None
    pose = problem.pose(outcome.trajectory.u_s)
    weight = leg_curvature(problem.hexapod, pose, outcome.coupling_lam[:, :6], convexify=convexify)
    return problem.relinearised(pose, weight=weight), outcome.trajectory.u_s


def test_every_form_that_takes_the_pose_weight_minimises_j_plus_the_weight() -> None:
    problem, u = weighted(small(1.0))
    assert problem.pose_weight is not None
    rng = np.random.default_rng(5)
    trials = (u, u + 0.05 * rng.normal(size=u.shape))
    values: list[float] = []
    for trial in trials:
        expected = evaluate6(problem, trial).cost + problem.pose_weight.value(problem.pose(trial))
        for form, dense in (("condensed", False), ("condensed", True), ("lifted", False)):
            qp = build_form(problem, form, dense=dense)
            x = qp.from_inputs(trial)
            P, c = (qp.H, qp.c) if form == "condensed" else (qp.P, qp.q)
            value = 0.5 * x @ (P @ x) + c @ x + qp.constant
            assert value == pytest.approx(expected, rel=1e-9), (form, dense)
        values.append(expected)
    # The operator form (no constant): its standard view's quadratic, compared between the trials.
    view = standard_form(build_form(problem, "operator"))
    op = build_form(problem, "operator")
    quad = [0.5 * x @ (view.P @ x) + view.q @ x for x in (op.from_inputs(t) for t in trials)]
    assert quad[1] - quad[0] == pytest.approx(values[1] - values[0], rel=1e-9)
    with pytest.raises(FormError, match="takes a pose weight only with coupled rows"):
        build_form(dataclasses.replace(problem, coupling=None), "operator")


@pytest.mark.parametrize("convexify", [True, False])
def test_the_certificate_judges_the_qp_with_its_pose_weight(convexify: bool) -> None:
    problem, _ = weighted(small(1.0), convexify)
    assert problem.pose_weight is not None and problem.pose_weight.convex is convexify
    outcome = _solve_once(problem, "clarabel", "lifted", "high")
    assert outcome.status == "optimal", outcome.message
    cert = outcome.certificate
    assert cert is not None and cert.passes(1e-7)
    weight = problem.pose_weight.value(problem.pose(outcome.trajectory.u_s))
    assert weight != 0.0 and cert.cost == pytest.approx(outcome.trajectory.cost + weight, rel=1e-12)
    assert (weight > 0.0) or not convexify  # the exact curvature may be negative
    assert (cert.lower_bound > -np.inf) is convexify  # weak duality only for a convex QP
    # the same answer judged without the weight's gradient fails its stationarity
    bare = certify6(
        dataclasses.replace(problem, pose_weight=None),
        outcome.trajectory.u_s,
        outcome.limit_lam,
        outcome.coupling_lam,
    )
    assert bare.stationarity_rel > 1e3 * cert.stationarity_rel


def test_fftcg_with_the_pose_weight_equals_piqp_lifted_with_it() -> None:
    # The pose weight as a stage cost of fftcg's Riccati recursion (solvers/ipm/pose_cost.py): its
    # answer and PIQP's on the lifted form with the same weight are certified optima of one QP.
    problem, _ = weighted(small(1.0))
    assert problem.pose_weight is not None
    answers = {}
    for solver, form in (("fftcg", "operator"), ("piqp", "lifted")):
        out = _solve_once(problem, solver, form, "high")
        assert out.status == "optimal", (solver, out.message)
        cert = out.certificate
        assert cert is not None and cert.passes(1e-8), (solver, cert)
        weight = problem.pose_weight.value(problem.pose(out.trajectory.u_s))
        assert cert.cost == pytest.approx(out.trajectory.cost + weight, rel=1e-12)
        answers[solver] = (out, cert)
    (f, f_cert), (_, p_cert) = answers["fftcg"], answers["piqp"]
    assert abs(f_cert.cost - p_cert.cost) <= 1e-8 * abs(p_cert.cost)
    assert f_cert.cost >= p_cert.lower_bound and p_cert.cost >= f_cert.lower_bound
    # certify6 judges the operator form's stationarity with the weight's gradient: without it the
    # same answer is far from stationary.
    bare = certify6(
        dataclasses.replace(problem, pose_weight=None), f.trajectory.u_s, f.limit_lam, f.coupling_lam
    )
    assert bare.stationarity_rel > 1e3 * max(f_cert.stationarity_rel, 1e-12)


def trace(problem: SixDofProblem, solver: str, form: str) -> tuple[Any, list[Any]]:
    """The sequential QP of ``problem`` with every solve's outcome kept."""
    outcomes: list[Any] = []

    def once(p: SixDofProblem) -> Any:
        outcomes.append(_solve_once(p, solver, form, "mid"))
        return outcomes[-1]

    return sequential_qp(problem, once(problem), once), outcomes


def test_the_step_test_does_not_stop_where_the_legs_first_hold() -> None:
    # Regression (results/hexapod/sweep/seed1.txt, draw 6): the old stop ("legs hold", the region
    # inactive) took fftcg's first re-solve, 3.5e-7 in J above PIQP's answer. The step test re-solves
    # until a linearisation at the answer leaves it in place; fftcg (operator form) and Clarabel
    # (lifted), both with the legs' curvature, then agree on J within 1e-8 and both answers are KKT
    # points of the exact-leg problem.
    problem = reduce(load_scenario(SCENARIOS / "hexapod-sweep-seed1-draw6.toml"))
    assert isinstance(problem, SixDofProblem)
    costs = []
    for solver, form, curvature in (("fftcg", "operator", "auto"), ("clarabel", "lifted", "auto")):
        out, outcomes = trace(problem, solver, form)
        assert out.status == "optimal" and out.extras["sqp_stop"] == "step test", out.extras[
            "sqp_stop_detail"
        ]
        assert out.extras["curvature"] == curvature and out.extras["sqp_last_step_m"] <= STEP_TOLERANCE_M
        assert out.extras["legs"]["worst"] <= LEG_TOLERANCE_M and not out.extras["trust_active"]
        assert out.extras["kkt_exact"]["stationarity_rel"] <= 1e-5
        assert abs(out.extras["kkt_exact"]["complementarity_rel"]) <= 1e-8
        assert out.extras["sqp_iterations"] == len(outcomes) - 1 <= 8
        first_hold = next(o for o in outcomes[1:] if o.extras["legs"]["worst"] <= LEG_TOLERANCE_M)
        assert first_hold is not outcomes[-1]
        early = first_hold.trajectory.cost - out.trajectory.cost
        assert early > 1e-7 * out.trajectory.cost  # where the old stop would have ended
        costs.append(out.trajectory.cost)
    assert abs(costs[0] - costs[1]) <= 1e-8 * costs[1], costs


def test_the_exact_kkt_residual_is_small_at_an_answer_and_large_off_it() -> None:
    problem = small()
    out, _ = trace(problem, "clarabel", "lifted")
    assert out.extras["sqp_stop"] == "step test"
    kkt = exact_kkt(problem, out)
    assert kkt is not None and kkt == out.extras["kkt_exact"]
    assert kkt["stationarity_rel"] <= 1e-5 and abs(kkt["complementarity_rel"]) <= 1e-8
    assert kkt["excess_rel"] <= 1e-6
    u = out.trajectory.u_s
    moved = dataclasses.replace(out, trajectory=evaluate6(problem, u * 1.01))
    off = exact_kkt(problem, moved)
    assert off is not None and off["stationarity_rel"] > 100 * kkt["stationarity_rel"]
    scaled = dataclasses.replace(out, coupling_lam=1.2 * out.coupling_lam)
    assert exact_kkt(problem, scaled)["stationarity_rel"] > 100 * kkt["stationarity_rel"]
    assert exact_kkt(problem, dataclasses.replace(out, coupling_lam=None)) is None


def test_the_legs_curvature_converges_where_the_plain_sequential_qp_does_not(tmp_path: Path) -> None:
    # The first 30 s of the c1722 ride at 10 Hz (tests/test_workspace.py): without the legs' curvature
    # the answer drifts along directions the cost hardly sees and the trust region holds every step
    # (fftcg, curvature off); with it (PIQP, lifted; fftcg) the step test holds.
    # (Clarabel reports "Solved" on these weighted re-solves at a relative row excess of 3e-5 at mid,
    # 1.5e-6 at high: the judge downgrades it, so it is not the backend of this test.)
    problem = reduce(c1722_head(tmp_path))
    assert isinstance(problem, SixDofProblem) and problem.workspace is not None
    off = dataclasses.replace(problem, workspace=dataclasses.replace(problem.workspace, curvature="off"))
    plain, _ = trace(off, "fftcg", "operator")
    assert plain.extras["curvature"] == "off" and plain.extras["sqp_stop"] in ("no progress", "budget")
    assert plain.extras["trust_active"] and plain.extras["kkt_exact"]["stationarity_rel"] > 1e-6
    second, outcomes = trace(problem, "piqp", "lifted")
    assert second.extras["curvature"] == "auto" and second.extras["sqp_stop"] == "step test"
    assert second.extras["sqp_iterations"] <= 6 and second.extras["sqp_rejected"] == 0
    assert second.extras["kkt_exact"]["stationarity_rel"] <= 1e-6
    assert all(o.status == "optimal" for o in outcomes)
    assert "legs' curvature" in second.extras["qp_minimised"]
    assert second.extras["pose_weight_term"] >= 0.0
    assert second.trajectory.cost <= plain.trajectory.cost * (1 + 1e-7)
    third, outcomes = trace(problem, "fftcg", "operator")
    assert third.extras["curvature"] == "auto" and third.extras["sqp_stop"] == "step test"
    assert third.extras["sqp_iterations"] <= 6 and third.extras["kkt_exact"]["stationarity_rel"] <= 1e-6
    assert abs(third.trajectory.cost - second.trajectory.cost) <= 1e-8 * second.trajectory.cost


def test_every_stop_is_named() -> None:
    problem = small(relinearise=0)
    out = solve(problem, "clarabel", "lifted", "mid")
    assert out.extras["sqp_stop"] == "budget" and "relinearise = 0" in out.extras["sqp_stop_detail"]
    assert out.extras["kkt_exact"] is not None  # reported whatever the stop
    spent = solve(small(relinearise=1), "clarabel", "lifted", "mid")
    assert spent.extras["sqp_stop"] == "budget" and spent.extras["sqp_iterations"] == 1
    off = small(curvature="off")
    assert off.workspace is not None and off.workspace.curvature == "off"
    converged = solve(off, "clarabel", "lifted", "mid")
    assert converged.extras["sqp_stop"] == "step test" and converged.extras["curvature"] == "off"
    assert converged.extras["qp_minimised"].startswith("J (") and converged.extras["pose_weight_term"] is None
    for extras in (out.extras, spent.extras, converged.extras):
        assert extras["sqp_stop"] in STOPS


def test_auto_falls_back_to_the_psd_part_when_the_exact_curvature_fails() -> None:
    # curvature = "auto": a re-solve with the exact (indefinite) curvature that does not end optimal is
    # solved again about the same pose with its PSD part; here every exact one is spoiled.
    problem = small()
    kinds: list[str | None] = []

    def once(p: SixDofProblem) -> Any:
        outcome = _solve_once(p, "clarabel", "lifted", "mid")
        weight = p.pose_weight
        kinds.append(None if weight is None else ("psd" if weight.convex else "exact"))
        if weight is not None and not weight.convex:
            outcome.status = Status.MAX_ITER
        return outcome

    out = sequential_qp(problem, once(problem), once)
    assert out.extras["curvature"] == "auto" and out.extras["sqp_stop"] == "step test"
    assert kinds[0] is None and kinds[1:] == ["exact", "psd"] * out.extras["sqp_fallbacks"]
    assert out.extras["sqp_iterations"] == len(kinds) - 1 and out.extras["pose_weight"] == "psd"
    assert "positive semidefinite part" in out.extras["qp_minimised"]


def test_the_riccati_factor_flags_a_pivot_that_is_not_positive_definite() -> None:
    # The rows-shaped Riccati recursion (coupled pairs) stops at the first pivot G_k that is not
    # positive definite, from the back, and says which stage; the Newton matrix with positive input
    # weights is positive definite and factors as before.
    from qpwash.solvers.ipm.loop import stages_of
    from qpwash.solvers.ipm.riccati import Indefinite, RiccatiFactor, stage_model

    stages = stages_of(build_form(small(0.5), "operator"))
    model = stage_model(stages)
    assert not model.pattern.scalar
    n, m, nw = stages.n, stages.m, len(model.pattern.w)
    d_in, w_state = np.ones((n, m)), np.zeros((n, nw))
    r = np.random.default_rng(0).normal(size=(n, m))
    x = RiccatiFactor(model, d_in, w_state).solve(r)
    assert np.all(np.isfinite(x))
    for stage, value in ((7, -1e12), (n - 1, np.nan), (2, -np.inf)):
        bad = d_in.copy()
        bad[stage, 3] = value
        if value == -1e12:
            bad[stage + 5, 0] = -1e12  # a later stage fails first: the backward pass meets it first
            stage += 5
        with pytest.raises(Indefinite, match=f"stage {stage} ") as caught:
            RiccatiFactor(model, bad, w_state)
        assert caught.value.stage == stage
        with pytest.raises(Indefinite):
            RiccatiFactor(model, bad, w_state, segment=4, rhs=r)


def test_the_inertia_correction_follows_ipopts_rule() -> None:
    # delta = 0 first; then DELTA_0 times the weight's scale, grown by GROW until it reaches the delta
    # that makes every stage's weight PSD; after a success, SHRINK times the last delta first.
    from qpwash.solvers.ipm.newton import DELTA_0, GROW, SHRINK, Inertia

    class Weight:
        spectrum = (10.0, 0.5)  # (top, need)

    inertia = Inertia()
    ladder = list(inertia.trials(Weight()))  # type: ignore[arg-type]
    assert ladder[0] == 0.0 and ladder[1] == DELTA_0 * 10.0
    np.testing.assert_allclose(np.diff(np.log(ladder[1:])), np.log(GROW))
    assert ladder[-2] < 0.5 <= ladder[-1]
    inertia.last = 0.3
    assert list(inertia.trials(Weight()))[:2] == [0.0, SHRINK * 0.3]

    class Convex:
        spectrum = (10.0, 0.0)

    assert list(inertia.trials(Convex())) == [0.0]  # type: ignore[arg-type]


def _scaled_curvature(scale: float) -> SixDofProblem:
    """The 1 s small ride re-linearised at a Clarabel answer, with ``scale`` times the exact legs' curvature."""
    problem, _ = weighted(small(1.0), convexify=False)
    weight = problem.pose_weight
    assert weight is not None and not weight.convex
    return dataclasses.replace(problem, pose_weight=dataclasses.replace(weight, W=scale * weight.W))


def test_fftcg_solves_a_nonconvex_pose_weight_to_a_kkt_point() -> None:
    # 100 times the exact legs' curvature at a Clarabel answer: a QP so nonconvex that its Newton matrix
    # is indefinite on the way. Without the inertia correction the Riccati pivots' square roots went
    # NaN (the step broke down); with it and the barrier merit's line search fftcg ends at a point the
    # judge certifies as a KKT point of the QP with its weight (stationarity, complementarity, no
    # excess), with no lower bound. (Mehrotra's predictor-corrector, Settings(nonconvex="mehrotra"),
    # ended "no progress in 20 iterations" on this QP at 60 iterations; the barrier took 30.)
    problem = _scaled_curvature(100.0)
    out = _solve_once(problem, "fftcg", "operator", "high")
    assert out.status == "optimal", out.message
    assert "KKT point of a nonconvex QP" in out.message
    inertia = out.extras["inertia"]
    assert inertia["indefinite"] > 0 and inertia["steps"] > 0 and inertia["convex"] == 0.0
    assert "backtracks" in inertia and inertia["armijo_unmet"] == 0.0
    cert = out.certificate
    assert cert is not None and cert.passes(1e-8), cert
    assert cert.lower_bound == -np.inf
    # delta is measured in joint-radius units: the weight's metric reaches the stage structure
    from qpwash.solvers.ipm.loop import stages_of

    weight = problem.pose_weight
    assert problem.hexapod is not None and weight is not None
    r2 = problem.hexapod.platform_radius**2
    np.testing.assert_array_equal(weight.metric, [1.0, 1.0, 1.0, r2, r2, r2])
    stages = stages_of(build_form(problem, "operator"))
    read = [j for j, _, _, _ in stages.rows.pose]
    np.testing.assert_array_equal(stages.pose_metric, weight.metric[read])


@pytest.mark.parametrize("scale", [1.0, 30.0, 300.0])
def test_the_barrier_merit_falls_at_every_step_of_a_nonconvex_qp(scale: float) -> None:
    # The barrier globalisation (solvers/ipm/newton.py: Barrier): mu is fixed per subproblem and only
    # falls, every step lowers phi_mu (Armijo's condition, up to phi's rounding), and the answer is
    # a KKT point as the Mehrotra path's is when that one converges.
    from qpwash.solvers.ipm.loop import Settings, solve, stages_of

    problem = _scaled_curvature(scale)
    stages = stages_of(build_form(problem, "operator"))
    result = solve(stages, Settings(eps=1e-9))
    assert result.status == "optimal", result.message
    steps = [h for h in result.history if "alpha" in h]
    mus = [h["mu"] for h in steps]
    assert all(b <= a for a, b in itertools.pairwise(mus)) and mus[-1] < mus[0]
    for a, b in itertools.pairwise(steps):
        if b["mu"] == a["mu"]:  # the next step starts where this one ended, at the same mu
            assert b["merit"] <= a["merit"] + 1e-12 * abs(a["merit"]), (a, b)
    other = solve(stages, Settings(eps=1e-9, nonconvex="mehrotra"))
    if other.status == "optimal":  # where Mehrotra's path converges, to the same point here
        assert abs(result.history[-1]["cost"] - other.history[-1]["cost"]) <= 1e-6 * abs(
            other.history[-1]["cost"]
        )


def test_the_nonconvex_setting_is_checked() -> None:
    from qpwash.solvers.ipm.loop import Settings

    with pytest.raises(ValueError, match="nonconvex must be 'barrier' or 'mehrotra'"):
        Settings(nonconvex="newton")


def test_trust_rows_take_a_half_width_per_sample() -> None:
    # The per-sample region of qpwash.sqp: each sample's rows are |q_j(k) - c_j(k)| <= delta_k on a
    # translation and delta_k / radius on an angle, exactly.
    centre = random_poses(4)
    widths = np.array([1e-3, 2e-3, 5e-4, 1.0])
    radius = 0.18
    used = np.array([True, True, True, True, True, False])
    rows = trust_rows(centre, widths, radius, used)
    expected = widths[:, None] * np.array([1.0, 1.0, 1.0, 1 / radius, 1 / radius])
    np.testing.assert_allclose(0.5 * (rows.hi - rows.lo), expected, rtol=1e-12, atol=0)  # up to rounding
    np.testing.assert_allclose(0.5 * (rows.hi + rows.lo), centre[:, :5], rtol=0, atol=1e-15)
    # one width is every sample's
    np.testing.assert_array_equal(
        trust_rows(centre, 2e-3, radius, used).hi, trust_rows(centre, np.full(4, 2e-3), radius, used).hi
    )
    for bad in (
        np.array([1e-3, 0.0, 1e-3, 1e-3]),
        np.array([1e-3, 1e-3, -1e-3, 1e-3]),
        np.array([np.nan] * 4),
    ):
        with pytest.raises(ValueError, match=r"delta > 0 \(finite\)") as caught:
            trust_rows(centre, bad, radius, used)
        assert "\n" not in str(caught.value) and "at sample" in str(caught.value)
    with pytest.raises(ValueError, match="at sample 3 "):
        trust_rows(centre, np.array([1e-3, 1e-3, 1e-3, np.inf]), radius, used)
    with pytest.raises(ValueError, match="one per sample"):
        trust_rows(centre, widths[:3], radius, used)


def test_the_region_helpers_on_hand_made_samples() -> None:
    from types import SimpleNamespace

    from qpwash.sqp import SHRINK, _near, _sample_excess, _shrunk

    mask = np.zeros(10, dtype=bool)
    mask[[0, 5]] = True
    np.testing.assert_array_equal(np.flatnonzero(_near(mask, 1)), [0, 1, 4, 5, 6])
    np.testing.assert_array_equal(np.flatnonzero(_near(mask, 2)), [0, 1, 2, 3, 4, 5, 6, 7])
    assert not _near(np.zeros(10, dtype=bool), 3).any()
    # each sample's worst excess over both stroke ends, 0 within them
    lengths = np.array(
        [
            [0.30] * 6,
            [0.30, 0.32, 0.30, 0.30, 0.30, 0.30],  # 0.01 over l_max
            [0.30, 0.30, 0.30, 0.30, 0.28, 0.30],  # 0.005 under l_min
            [0.33, 0.30, 0.30, 0.27, 0.30, 0.30],  # both: the larger, 0.02
        ]
    )
    hexapod = SimpleNamespace(leg_lengths=lambda pose: lengths, l_min=0.285, l_max=0.31)
    excess = _sample_excess(SimpleNamespace(hexapod=hexapod), np.zeros((4, 6)))  # type: ignore[arg-type]
    np.testing.assert_allclose(excess, [0.0, 0.01, 0.005, 0.02], rtol=0, atol=1e-15)
    # on a real hexapod its largest value and where it is are the exact legs' worst
    problem = small(0.5)
    assert problem.hexapod is not None
    pose = 3.0 * random_poses(problem.rows, seed=4)
    legs = exact_legs(problem.hexapod, pose)
    excess = _sample_excess(problem, pose)
    assert legs.worst > 0 and excess.max() == legs.worst and int(np.argmax(excess)) == legs.worst_sample
    # the region after a failure on samples 4-6: SHRINK of the largest step within 1 sample (and at most
    # SHRINK of the region already there), elsewhere unchanged
    delta = np.full(10, np.inf)
    delta[6] = 1e-4
    steps = np.array([1, 1, 1, 1, 2, 9, 3, 1, 1, 1]) * 1e-3
    failed = _near(np.arange(10) == 5, 1)
    region = _shrunk(delta, failed, steps, 1)
    np.testing.assert_array_equal(np.isfinite(region), [False] * 4 + [True] * 3 + [False] * 3)
    np.testing.assert_allclose(region[4:7], SHRINK * np.array([9e-3, 9e-3, 1e-4]), rtol=1e-15)


def short_stroke_c1722(tmp_path: Path) -> SixDofProblem:
    """The c1722 head (30 s at 10 Hz) on the generic hexapod with its stroke scaled by 0.35 about the
    neutral leg: legs that fail near the end of the ride only."""
    preset = hexapod_preset("generic")
    neutral = 0.2974
    stroke = {name: neutral + 0.35 * (getattr(preset, name) - neutral) for name in ("l_min", "l_max")}
    problem = reduce(c1722_head(tmp_path, **stroke))
    assert isinstance(problem, SixDofProblem) and problem.hexapod is not None
    return problem


def region_widths(problem: SixDofProblem) -> np.ndarray | None:
    """The trust rows' half widths per sample [m] (the translations'), or None without trust rows."""
    assert problem.coupling is not None
    rows = [i for i, label in enumerate(problem.coupling.labels) if label == "trust x"]
    return problem.coupling.half_width(problem.n)[:, rows[0]] if rows else None


def spoiled_short_stroke(
    tmp_path: Path, status: Status = Status.MAX_ITER
) -> tuple[SixDofProblem, Any, list[Trial]]:
    """:func:`short_stroke_c1722`'s sequential QP (PIQP, lifted) with its second re-solve (an exact QP)
    spoiled to ``status``; with ``max_iter`` the region first sets a region there, and later trials are
    rejected by the merit."""
    problem = short_stroke_c1722(tmp_path)
    trials: list[Trial] = []
    calls: list[SixDofProblem] = []

    def once(p: SixDofProblem) -> Any:
        outcome = _solve_once(p, "piqp", "lifted", "mid")
        calls.append(p)
        if len(calls) == 3:  # the second re-solve
            assert p.pose_weight is not None and not p.pose_weight.convex
            outcome.status = status
        return outcome

    return problem, sequential_qp(problem, once(problem), once, callback=trials.append), trials


def test_a_rejected_trial_sets_the_region_where_the_merits_model_erred(tmp_path: Path) -> None:
    # The per-sample trust region: a trial the merit rejects gets a region on the samples that carry 90 %
    # of its model's error and those within SPREAD_S, SHRINK of the smaller of the rows there and the
    # trial's largest step within SPREAD_S; elsewhere the rows stay as they were.
    from qpwash.sqp import SHRINK, SPREAD_S

    problem, out, trials = spoiled_short_stroke(tmp_path)
    assert out.extras["sqp_stop"] == "step test" and out.extras["sqp_rejected"] >= 2
    r = next(i for i, t in enumerate(trials) if not t.accepted and t.merit is not None)
    rejected, after = trials[r], trials[r + 1]
    assert rejected.merit is not None and rejected.merit.actual < 1e-4 * rejected.merit.predicted
    before, widths = region_widths(rejected.problem), region_widths(after.problem)
    assert before is not None and widths is not None
    base = next(t.outcome for t in reversed(trials[:r]) if t.accepted)
    pose = problem.pose(base.trajectory.u_s)
    t_pose = problem.pose(rejected.outcome.trajectory.u_s)
    spread = 3  # SPREAD_S at 10 Hz, in whole samples rounded up
    assert SPREAD_S == 0.25 and problem.dt == pytest.approx(0.1)
    blamed = np.flatnonzero(rejected.merit.blame())
    k = np.arange(problem.rows)
    near = np.min(np.abs(k[:, None] - blamed[None, :]), axis=1) <= spread
    assert 0 < near.sum() < problem.rows // 2  # local, not the whole ride
    np.testing.assert_array_equal(widths[~near], before[~near])
    geometry = problem.hexapod
    assert geometry is not None
    scale = np.array([1.0] * 3 + [geometry.platform_radius] * 3)
    steps = np.max(np.abs(t_pose - pose) * scale, axis=1)
    largest = np.array([steps[max(0, i - spread) : i + spread + 1].max() for i in np.flatnonzero(near)])
    np.testing.assert_allclose(widths[near], SHRINK * np.minimum(before[near], largest), rtol=1e-12)
    # the blamed samples carry 90 % of the positive error, and no sample left out carries more
    error = np.maximum(rejected.merit.error, 0.0)
    assert error[blamed].sum() >= 0.9 * error.sum() - 1e-15
    assert error[blamed].min() >= np.delete(error, blamed).max(initial=0.0)


def test_the_merits_prediction_errs_by_the_legs_alone() -> None:
    # J is the same quadratic in the QP's model and in the merit: predicted - actual is the sum of the
    # per-sample errors, rho times the exact excess beyond the linearised one less the pose weight's
    # term, and a sample that does not move has none.
    from types import SimpleNamespace

    from qpwash.sqp import LEG_TOLERANCE_M, _leg_excess, _ratio

    problem = small(0.5)
    geometry = problem.hexapod
    assert geometry is not None
    pose = 2.5 * random_poses(problem.rows, seed=3)
    t_pose = pose + 0.5 * random_poses(problem.rows, seed=5)
    t_pose[:10] = pose[:10]
    lam = np.random.default_rng(0).normal(scale=50.0, size=(problem.rows, 6))
    weight = leg_curvature(geometry, pose, lam, convexify=False)
    trial_problem = problem.relinearised(pose, None, weight)

    def outcome(cost: float) -> Any:
        return SimpleNamespace(trajectory=SimpleNamespace(cost=cost), certificate=None)

    rho = 300.0
    ratio = _ratio(problem, trial_problem, outcome(10.0), outcome(9.5), pose, t_pose, rho)
    excess = _leg_excess(problem, geometry.leg_lengths(t_pose))
    excess_now = _leg_excess(problem, geometry.leg_lengths(pose))
    assert excess.sum() > 0 and excess_now.sum() > 0  # both over somewhere
    np.testing.assert_allclose(ratio.actual, 0.5 + rho * (excess_now.sum() - excess.sum()), rtol=1e-12)
    assert ratio.predicted - ratio.actual == pytest.approx(ratio.error.sum(), rel=1e-9, abs=1e-12)
    np.testing.assert_array_equal(ratio.error[:10], 0.0)
    term = 0.5 * np.einsum("ni,nij,nj->n", t_pose - pose, weight.W, t_pose - pose)
    linear = geometry.leg_lengths(pose) + np.einsum("nij,nj->ni", geometry.jacobian(pose), t_pose - pose)
    expected = rho * (excess - _leg_excess(problem, linear)) - term
    np.testing.assert_allclose(ratio.error, expected, rtol=1e-12, atol=1e-12)
    # an excess within the tolerance is not penalised
    lengths = np.full((1, 6), geometry.l_max)
    lengths[0, 0] += 0.5 * LEG_TOLERANCE_M
    lengths[0, 1] = geometry.l_min - 3.0 * LEG_TOLERANCE_M
    np.testing.assert_allclose(_leg_excess(problem, lengths), [2.0 * LEG_TOLERANCE_M], rtol=1e-6)


def test_the_merits_verdicts() -> None:
    from qpwash.sqp import ETA, Ratio

    error = np.array([0.0, 3.0, -1.0, 5.0, 1.0, 0.5])
    good = Ratio(actual=0.5, predicted=1.0, error=error, noise=1e-9)
    assert good.accepts() and good.value == 0.5 and not good.rounding
    assert not Ratio(0.5 * ETA, 1.0, error, 1e-9).accepts()
    assert Ratio(2 * ETA, 1.0, error, 1e-9).accepts()
    # a prediction within the noise: accepted if the merit rises by no more than it
    assert Ratio(-0.5e-9, 0.5e-9, error, 1e-9).accepts() and math.isnan(Ratio(0.0, 0.0, error, 1e-9).value)
    assert not Ratio(-2e-9, 0.5e-9, error, 1e-9).accepts()
    # the blame: the largest positive errors that carry 90 % of the positive total (9.5)
    np.testing.assert_array_equal(np.flatnonzero(good.blame()), [1, 3, 4])
    assert Ratio(0.0, 1.0, -np.ones(4), 0.0).blame().all()  # no positive error: everywhere


def test_an_exact_qp_that_is_not_optimal_sets_the_region_before_the_psd_part(tmp_path: Path) -> None:
    # Region first: the exact-curvature second re-solve, spoiled to max_iter. Its legs fail near the end,
    # so the region is set there and the exact QP solved again (no PSD fallback).
    problem, out, trials = spoiled_short_stroke(tmp_path)
    assert out.extras["sqp_stop"] == "step test" and out.extras["sqp_fallbacks"] == 0
    spoiled, after = trials[1], trials[2]
    assert spoiled.outcome.status == "max_iter" and not spoiled.accepted and spoiled.merit is None
    assert spoiled.legs_m > 0.9 * trials[0].legs_m  # its legs fail
    assert after.problem.pose_weight is not None and not after.problem.pose_weight.convex  # exact again
    before, widths = region_widths(spoiled.problem), region_widths(after.problem)
    assert before is not None and widths is not None
    assert 0 < int(np.sum(widths < before)) < problem.rows // 2


def test_a_re_solve_without_an_answer_within_the_rows_widens_them(tmp_path: Path) -> None:
    # Regression (results/hexapod/sqp4/trace-N1e5-fftcg-first.txt): fftcg found no strictly feasible
    # start inside a region narrower than the current excess and handed back its rest start with status
    # "error"; that was judged as an answer, and the PSD part met the same rows. Now the rows double (the
    # cap's here, no region being set) and the exact QP is solved again, no PSD attempt.
    _, out, trials = spoiled_short_stroke(tmp_path, Status.ERROR)  # the second re-solve: in the cap's rows
    assert out.extras["sqp_stop"] == "step test" and out.extras["sqp_fallbacks"] == 0
    failed, after = trials[1], trials[2]
    assert failed.outcome.status == "error" and not failed.accepted and failed.merit is None
    assert math.isnan(failed.legs_m) and math.isnan(failed.step_m)
    assert after.problem.pose_weight is not None and not after.problem.pose_weight.convex
    before, widths = region_widths(failed.problem), region_widths(after.problem)
    assert before is not None and widths is not None
    np.testing.assert_allclose(widths, 2.0 * before, rtol=1e-12)
