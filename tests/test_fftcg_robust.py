"""fftcg on the rides that broke it (issue 11): stall rule, rounding floor, breakdowns."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from qpwash.solvers.ipm import loop as fftcg_module
from qpwash.solvers.ipm.loop import Settings
from qpwash.solvers.ipm.riccati import RiccatiFactor
from qpwash.solvers.ipm.rows import Rows
from qpwash.solvers.ipm.structure import Stages

from qpwash.forms import operator_form
from qpwash.pipeline import solve
from qpwash.problem import build_problem
from qpwash.scenario import Scenario, scenario_from_dict

from .reference import certified_reference


def fftcg(op: Any, settings: Settings) -> Any:
    """The in-house interior point on one 2-DOF operator form."""
    return fftcg_module.solve(Stages.of_pair(op), settings)


def attitude_scenario(
    seed: int,
    *,
    N: int = 2500,
    dt: float = 0.02,
    preset: str = "reid-nahon",
    head_offset: float = 1.5,
    theta_max: float = 0.3,
    d_max: float = 0.0372,
    theta_rms: float = 0.2,
    a_x_rms: float = 0.5,
) -> Scenario:
    """A bounded-attitude random ride on a tightened Eclipse-II (issue 11 (c))."""
    return scenario_from_dict(
        {
            "dt": dt,
            "trajectory": {
                "builtin": "random-attitude",
                "duration": N * dt,
                "seed": seed,
                "theta_rms": theta_rms,
                "a_x_rms": a_x_rms,
            },
            "vestibular": {"preset": preset},
            "simulator": {
                "preset": "eclipse-ii",
                "head_offset": head_offset,
                "theta_max": theta_max,
                "d_max": d_max,
            },
            "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
        }
    )


def assert_agrees_with_reference(scenario: Scenario, accuracy: str, solvers: tuple[str, ...]) -> None:
    """Each of ``solvers`` is optimal and within 1e-6 of the certified reference (``tests/reference.py``)."""
    reference = certified_reference(scenario, "high", rel=1e-6)
    for name in solvers:
        outcome = solve(scenario, name, "operator", accuracy)
        assert outcome.status == "optimal", (name, outcome.native_status, outcome.message)
        assert outcome.trajectory is not None
        reference.assert_matches(outcome.trajectory.cost, outcome.certificate, 1e-6, name)
        assert outcome.trajectory.max_violation_rel <= 1e-12, name


# Before the fix: 'inaccurate' after 6 iterations, J = 16945 and 6054 (PIQP: 1064.69, 1580.77).
# The complementarity grew for the first iterations while the dual residual fell by decades, and
# the stall rule, which judged max(dual / tol, s'z / eps), read that as no progress.
@pytest.mark.parametrize("seed", [1, 2])
def test_bounded_attitude_rides_no_longer_stall(seed: int) -> None:
    scenario = attitude_scenario(seed, preset="telban-cardullo")
    assert_agrees_with_reference(scenario, "mid", ("fftcg", "fftcg_stored"))


# Before the fix at high accuracy: "box" stopped 'inaccurate' after 6 iterations (J = 127016 vs
# 8661.71, the stall rule); "d" and "theta" raised ZeroDivisionError in the barrier weights
# (issue 11 (b) at small N): slacks reached the spacing of the doubles at their limit and a
# recomputed slack came out exactly 0. With the stall rule alone they still ended 'inaccurate'
# (steps cut to nothing, or a dual residual grown 10x). Now no slack is aimed below its
# channel's rounding level and the absolute targets are met.
HIGH_CASES = {
    "box": dict(
        seed=268, N=2000, preset="telban-cardullo", theta_max=0.3, d_max=math.inf, theta_rms=0.3, a_x_rms=0.3
    ),
    "d": dict(
        seed=876,
        N=2000,
        dt=0.01,
        preset="telban-cardullo",
        head_offset=0.0,
        theta_max=math.inf,
        theta_rms=0.3,
        a_x_rms=1.0,
    ),
    "theta": dict(seed=62, N=4000, head_offset=0.0, d_max=0.1, theta_rms=0.3, a_x_rms=0.3),
}


@pytest.mark.parametrize("case", sorted(HIGH_CASES))
def test_high_accuracy_near_the_rounding_of_the_limits(case: str) -> None:
    scenario = attitude_scenario(**HIGH_CASES[case])  # type: ignore[arg-type]
    op = operator_form(build_problem(scenario))
    result = fftcg(op, Settings(eps=1e-9))
    # The absolute targets themselves are met, not only the rounding-floor rule.
    assert result.status == "optimal" and result.message == ""
    assert result.complementarity <= 1e-9
    assert_agrees_with_reference(scenario, "high", ("fftcg", "fftcg_stored"))


def small_problem() -> Any:
    return operator_form(build_problem(attitude_scenario(3, N=400, head_offset=1.0)))


def test_a_non_finite_step_becomes_a_status_with_the_last_iterate(monkeypatch: pytest.MonkeyPatch) -> None:
    op = small_problem()
    calls = [0]
    original = RiccatiFactor.first_solution

    def poisoned(self: RiccatiFactor) -> np.ndarray:
        calls[0] += 1
        out = original(self)
        if calls[0] >= 4:
            out[7, 1] = np.nan
        return out

    monkeypatch.setattr(RiccatiFactor, "first_solution", poisoned)
    result = fftcg(op, Settings(eps=1e-9))
    assert result.status == "inaccurate" and "not finite" in result.message
    assert result.iterations == 3 and np.isfinite(result.x).all()
    assert result.history[-1]["min_slack"] > 0  # the returned iterate is strictly feasible


def broken_weights(*args: Any) -> Any:
    """Barrier weights whose kernel divides by zero."""

    def weights(k0: int, k1: int) -> Any:
        raise ZeroDivisionError("division by zero")

    return weights


def test_a_division_by_zero_becomes_a_status(monkeypatch: pytest.MonkeyPatch) -> None:
    op = small_problem()
    monkeypatch.setattr(Rows, "barrier_weights", broken_weights)
    result = fftcg(op, Settings(eps=1e-6))
    assert result.status == "inaccurate"
    assert "ZeroDivisionError" in result.message and result.iterations == 0
    np.testing.assert_array_equal(result.x, 0.0)


def test_the_backend_maps_a_breakdown_and_its_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Rows, "barrier_weights", broken_weights)
    outcome = solve(attitude_scenario(3, N=400, head_offset=1.0), "fftcg_stored", "operator", "high")
    assert outcome.status == "inaccurate" and outcome.native_status == "inaccurate"
    assert "ZeroDivisionError" in outcome.message and outcome.trajectory is not None


def test_stall_rule_judges_each_measure_apart() -> None:
    progress = fftcg_module._Progress()
    # The dual residual falls by decades while s'z grows: progress, never a stall.
    for k in range(1, 30):
        assert not progress.stalled(k, 1e8 * 0.5**k, 1e6 * 1.05**k)
    # Neither measure falls by 10 %: a stall after _STALL iterations.
    flat = fftcg_module._Progress()
    verdicts = [flat.stalled(k, 50.0 * (1 - 1e-3 * k), 7.0) for k in range(1, 12)]
    assert verdicts.index(True) == fftcg_module._STALL
    # A measure already below its tolerance does not count as progress.
    done = fftcg_module._Progress()
    verdicts = [done.stalled(k, 0.5 * 0.5**k, 7.0) for k in range(1, 12)]
    assert verdicts.index(True) == fftcg_module._STALL


def test_inputs_are_snapped_strictly_inside_their_limits() -> None:
    op = small_problem()
    lims = Rows(Stages.of_pair(op))
    u = np.zeros((op.n_samples, 2))
    u[3] = [op.lim[0], -op.lim[1] * (1 + 1e-16)]
    u[4] = [0.5, 0.25]
    lims.snap_inputs(u)
    assert op.lim[0] - u[3, 0] > 0 and u[3, 1] + op.lim[1] > 0
    assert op.lim[0] - u[3, 0] <= np.spacing(op.lim[0])
    np.testing.assert_array_equal(u[4], [0.5, 0.25])
    lims.set_floor(u)
    assert np.all(lims.floor > 0) and np.all(lims.floor < 1e-10 * lims.lim)


# Issue 11 (a) and (b): a 1e5-sample random ride with a 1 m head offset.
ISSUE_A = {
    "dt": 0.01,
    "trajectory": {
        "builtin": "random",
        "duration": 1000.0,
        "seed": 1,
        "theta_dot_rms": 0.8,
        "a_x_rms": 1.5,
        "bandwidth_hz": 0.5,
    },
    "vestibular": {"preset": "telban-cardullo"},
    "simulator": {"preset": "eclipse-ii", "head_offset": 1.0},
    "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
}
PIQP_ISSUE_A = 10170.174  # PIQP lifted mid, as measured in the issue (25 s)


@pytest.mark.slow
@pytest.mark.parametrize("accuracy", ["mid", "high"])
def test_issue_ride_with_head_offset_at_N_1e5(accuracy: str) -> None:
    # Before: mid stopped 'inaccurate' after 6 iterations (J = 9325424.9); high raised
    # ZeroDivisionError in the barrier weights (a slack of exactly 0).
    outcome = solve(scenario_from_dict(ISSUE_A), "fftcg_stored", "operator", accuracy)
    assert outcome.status == "optimal", outcome.message
    assert outcome.trajectory is not None
    assert outcome.trajectory.cost == pytest.approx(PIQP_ISSUE_A, rel=1e-7)
    assert outcome.trajectory.max_violation_rel <= 1e-12
