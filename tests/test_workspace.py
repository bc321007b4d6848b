"""Hexapod legs and the cylinder as coupled rows of the six-DOF QP: the issue's identities."""

from __future__ import annotations

import copy
import dataclasses
import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from qpwash.solvers import Status

from qpwash.errors import ScenarioError
from qpwash.forms import build_form
from qpwash.pipeline import LEG_TOLERANCE_M, _solve_once, reduce, solve
from qpwash.scenario import scenario_from_dict
from qpwash.sixdof import SixDofProblem, certify6
from qpwash.sqp import sequential_qp
from qpwash.workspace import exact_legs, stack_rows, trust_rows

from .reference import certified_reference

RIDES = Path(__file__).resolve().parents[1] / "experiments" / "rides"

BASE: dict[str, Any] = {
    "dof": 6,
    "dt": 0.02,
    "trajectory": {"builtin": "random6", "duration": 2.0, "seed": 2, "rate_rms": 0.4, "acc_rms": 1.0},
    "vestibular": {"preset": "reid-nahon"},
    "simulator": {"preset": "eclipse-ii", "phi_max": 0.1, "theta_max": 0.1, "psi_max": 0.1},
}


def scenario(duration: float = 2.0, **simulator: Any) -> Any:
    data = copy.deepcopy(BASE)
    data["trajectory"]["duration"] = duration
    data["simulator"].update(simulator)
    return scenario_from_dict(data)


def cost(sc: Any, solver: str = "piqp", form: str = "lifted", accuracy: str = "high") -> float:
    outcome = solve(sc, solver, form, accuracy)
    assert outcome.certificate is not None and outcome.certificate.passes(1e-6), outcome.message
    return float(outcome.trajectory.cost)


def test_a_hexapod_that_never_binds_gives_the_box_answer() -> None:
    box = cost(scenario())
    big = scenario(hexapod="generic-1m")
    assert reduce(big).coupling is not None
    assert abs(cost(big) - box) <= 1e-9 * box


def test_shrinking_the_stroke_raises_the_cost_monotonically() -> None:
    neutral = 0.2974  # the generic preset's neutral leg is 0.29742 m
    costs = []
    for half in (0.033, 0.01, 0.004, 0.002):
        hexapod = {"preset": "generic", "l_min": neutral - half, "l_max": neutral + half}
        costs.append(cost(scenario(hexapod=hexapod)))
    assert all(b >= a * (1 - 1e-9) for a, b in itertools.pairwise(costs)), costs
    assert costs[-1] > 1.01 * costs[0]  # the stroke binds at the small end


@pytest.mark.parametrize(("solver", "form"), [("clarabel", "lifted"), ("daqp", "condensed")])
def test_backends_agree_on_a_hexapod_with_the_cylinder(solver: str, form: str) -> None:
    # 1 s at 50 Hz: the condensed rows of the coupling are dense lower triangles (O(N^2) nonzeros).
    hexapod = {"preset": "generic", "l_min": 0.29, "l_max": 0.305}
    sc = scenario(1.0, hexapod=hexapod, cylinder={"radius": 0.03})
    reference = cost(sc)
    assert abs(cost(sc, solver, form, "high") - reference) <= 1e-6 * reference


def test_the_certificate_sees_the_coupling_multipliers() -> None:
    sc = scenario(hexapod={"preset": "generic", "l_min": 0.29, "l_max": 0.305})
    problem = reduce(sc)
    assert isinstance(problem, SixDofProblem)
    form = build_form(problem, "lifted")
    outcome = solve(problem, "piqp", "lifted", "high")
    assert outcome.status == "optimal"
    # Re-solve to get the raw multipliers, then scramble the coupling ones: the certificate must fail.
    from qpwash.solvers import get_backend, get_profile

    result = get_backend("piqp").solve(form, get_profile("high"))  # type: ignore[misc]
    u = form.to_inputs(result.x)
    lams = form.limit_multipliers(result.y, result.z, result.z_box)
    lam_c = form.coupling_multipliers(result.z)
    assert lam_c is not None and np.max(np.abs(lam_c)) > 0  # the legs bind
    assert certify6(problem, u, lams, lam_c).passes(1e-7)
    assert not certify6(problem, u, lams, np.zeros_like(lam_c)).passes(1e-6)
    assert not certify6(problem, u, lams, 1.1 * lam_c).passes(1e-6)


def test_sequential_qp_brings_the_exact_legs_within_their_stroke() -> None:
    hexapod = {"preset": "generic", "l_min": 0.285, "l_max": 0.31}
    once = solve(scenario(hexapod=hexapod), "piqp", "lifted", "mid")
    assert once.extras["sqp_iterations"] == 0
    assert once.extras["legs"]["worst"] > 1e-6  # the neutral linearisation is off
    assert once.extras["sqp_stop"] == "budget"
    assert once.extras["sqp_stop_detail"] == "re-linearisation off (relinearise = 0)"
    sqp = solve(scenario(hexapod={**hexapod, "relinearise": 6}), "piqp", "lifted", "mid")
    assert 1 <= sqp.extras["sqp_iterations"] <= 6
    assert sqp.extras["legs"]["worst"] <= 1e-6
    assert sqp.status == "optimal"


def c1722_head(tmp_path: Path, seconds: float = 30.0, every: int = 10, **hexapod: Any) -> Any:
    """The first ``seconds`` of the JSBSim c1722 ride at a tenth of its rate, on the generic hexapod
    (``hexapod``: entries of its table, such as a shorter stroke)."""
    ride = pd.read_csv(RIDES / "c1722.csv").iloc[::every].iloc[: int(seconds * 100 / every) + 1].copy()
    ride["t"] = np.arange(len(ride)) * 0.01 * every
    ride.to_csv(tmp_path / "ride.csv", index=False)
    data = {
        "dof": 6,
        "dt": 0.01 * every,
        "trajectory": {"csv": str(tmp_path / "ride.csv")},
        "vestibular": {"preset": "reid-nahon"},
        "simulator": {
            "preset": "eclipse-ii",
            "hexapod": {"preset": "generic", "relinearise": 20, **hexapod},
            "cylinder": {"radius": 0.0372, "sides": 16},
        },
        "weights": {"Q": [1.0] * 6, "R": [1e-4] * 6},
    }
    return scenario_from_dict(data)


def test_plain_relinearisation_drifts_on_the_c1722_head(tmp_path: Path) -> None:
    # Regression (the whole c1722 ride cycled 3.2 mm over a stroke): on its first 30 s at 10 Hz
    # re-linearising about each answer, with neither a trust region nor the legs' curvature, drifts
    # away (the excess grows to 8e-4 m in 20 re-solves). The sequential QP with the curvature converges
    # there by its step test (tests/test_sqp.py).
    sc = c1722_head(tmp_path)
    first = reduce(sc)
    assert isinstance(first, SixDofProblem) and first.hexapod is not None
    problem, worst = first, []
    for _ in range(13):
        outcome = solve(dataclasses.replace(problem, workspace=None), "fftcg", "operator", "mid")
        pose = first.pose(outcome.trajectory.u_s)
        worst.append(exact_legs(first.hexapod, pose).worst)
        problem = first.relinearised(pose)
    assert min(worst[4:]) > 1e-4, worst  # no convergence without the trust region


def spoiled_sqp(relinearise: int, spoil: Callable[[int, Any], None]) -> tuple[Any, list[str]]:
    """The sequential QP (PIQP, lifted) of a small hexapod problem with solve ``k`` (1-based) passed to
    ``spoil(k, outcome)`` before the loop sees it; returns the outcome and the true statuses."""
    hexapod = {"preset": "generic", "l_min": 0.285, "l_max": 0.31, "relinearise": relinearise}
    problem = reduce(scenario(hexapod=hexapod))
    assert isinstance(problem, SixDofProblem)
    calls: list[str] = []

    def once(p: SixDofProblem) -> Any:
        outcome = _solve_once(p, "piqp", "lifted", "mid")
        calls.append(outcome.status)
        spoil(len(calls), outcome)
        return outcome

    return sequential_qp(problem, once(problem), once), calls


def test_a_re_solve_that_is_not_optimal_does_not_end_the_sequential_qp() -> None:
    # Regression: PIQP hit max_iter on one re-solve of the random ride at N = 1e3 and the loop stopped
    # there with the legs 5.7e-5 m over; such an answer is a linearisation point like any other.
    def spoil(k: int, outcome: Any) -> None:
        if k == 2:  # the first re-solve: an answer, but not optimal
            outcome.status = Status.MAX_ITER

    out, calls = spoiled_sqp(6, spoil)
    assert calls[1] == "optimal" and len(calls) >= 3
    assert out.status == "optimal" and out.extras["legs"]["worst"] <= LEG_TOLERANCE_M
    assert out.extras["sqp_stop"] == "step test"


def test_re_solves_that_never_end_optimal_stop_the_loop_cleanly() -> None:
    # Regression (experiments/hexapod/hexapod_sweep.py, seed 1, draw 6): with the legs holding, PIQP ended
    # every re-solve max_iter at a slightly higher J; each was refused, the region shrank to 2e-18 m
    # and its rows became empty (lo == hi): ValueError. A refusal for the status alone now stops.
    def spoil(k: int, outcome: Any) -> None:
        if k >= 2:  # every re-solve: an answer, not optimal, and dearer from the third on
            outcome.status = Status.MAX_ITER
            if k >= 3:
                assert outcome.trajectory is not None
                outcome.trajectory = dataclasses.replace(
                    outcome.trajectory, cost=outcome.trajectory.cost + 1.0
                )

    out, calls = spoiled_sqp(20, spoil)
    assert out.extras["sqp_stop"] == "not optimal"
    assert out.extras["sqp_stop_detail"] == "legs hold, but the re-solves end max_iter, not optimal"
    assert out.extras["legs"]["worst"] <= LEG_TOLERANCE_M and out.status == "max_iter"
    assert len(calls) < 20


def test_trust_rows_bound_the_pose_about_a_centre() -> None:
    centre = np.array([[0.01, -0.02, 0.0, 0.05, -0.1, 0.2], [0.0, 0.0, 0.03, 0.0, 0.0, 0.0]])
    rows = trust_rows(centre, 0.002, 0.2, np.array([True] * 5 + [False]))
    assert rows.labels == ("trust x", "trust y", "trust z", "trust phi", "trust theta")
    np.testing.assert_allclose(rows.hi - rows.lo, np.tile([0.004] * 3 + [0.02] * 2, (2, 1)))
    np.testing.assert_allclose(0.5 * (rows.hi + rows.lo), centre[:, :5])
    assert rows.excess_rel(centre) == 0.0 and rows.excess_rel(centre + np.array([0.003, 0, 0, 0, 0, 0])) > 0.0
    with pytest.raises(ValueError, match="delta > 0"):
        trust_rows(centre, 0.0, 0.2, np.ones(6, dtype=bool))


def test_fftcg_coupled_needs_a_start_when_rest_is_outside_the_trust_region() -> None:
    sc = scenario(hexapod={"preset": "generic", "l_min": 0.285, "l_max": 0.31})
    first = reduce(sc)
    assert isinstance(first, SixDofProblem)
    outcome = solve(dataclasses.replace(first, workspace=None), "piqp", "lifted", "high")
    u = outcome.trajectory.u_s
    pose = first.pose(u)
    assert np.max(np.abs(pose)) > 0.01  # rest lies outside a 1 mm region about the answer
    assert first.coupling is not None and first.hexapod is not None
    rows = trust_rows(pose, 0.001, first.hexapod.platform_radius, np.ones(6, dtype=bool))
    trusted = dataclasses.replace(first, coupling=stack_rows(first.coupling, rows, first.n), workspace=None)
    assert solve(trusted, "fftcg", "operator", "mid").native_status == "error"  # no start
    started = solve(dataclasses.replace(trusted, start=u), "fftcg", "operator", "mid")
    assert started.status == "optimal" and "scaled by" in started.message
    reference = certified_reference(trusted, "high", rel=1e-6)
    reference.assert_matches(started.trajectory.cost, started.certificate, 1e-6)
    with pytest.raises(ValueError, match="start must have"):
        dataclasses.replace(trusted, start=u[:-1])


def test_operator_form_takes_coupled_rows() -> None:
    # Issue 13: the operator form applies the coupled rows in O(N) (tests/test_fftcg_coupled.py).
    sc = scenario(cylinder={"radius": 0.03})
    form = build_form(reduce(sc), "operator")
    assert form.coupling_operator.shape == (8 * reduce(sc).n, form.n_var)


@pytest.mark.parametrize(
    ("simulator", "message"),
    [
        ({"hexapod": "generc"}, "did you mean 'generic'"),
        ({"hexapod": {"preset": "generic", "l_max": 0.2}}, "[simulator.hexapod]"),
        ({"hexapod": {"preset": "generic", "relinearise": -1}}, "relinearise"),
        ({"hexapod": {"preset": "generic", "curvature": "exakt"}}, "did you mean 'exact'"),
        ({"cylinder": {"radius": 0.03, "sides": 7}}, "even integer"),
        ({"cylinder": {"sides": 8}}, "missing key 'radius'"),
    ],
)
def test_bad_workspace_tables(simulator: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario(**simulator)
    assert message in str(info.value) and "\n" not in str(info.value)
