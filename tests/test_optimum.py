"""The washout optimum: reference values and agreement across forms and backends."""

import numpy as np
import pytest

from qpwash.pipeline import solve
from qpwash.ride import random_ride
from qpwash.scenario import scenario_from_dict
from qpwash.simulator import LIMIT_NAMES

from .conftest import make_scenario

# Independently computed optima (issue: core), Telban-Cardullo, Eclipse-II,
# Q = [1, 1], R = [1e-4, 1e-4], dt = 0.01, 4 s.
REFERENCE = {"doublet-pitch": 218.567, "surge-ramp": 0.199798, "pitch-surge": 220.674}


def assert_limits_met(outcome, abs_tol: float = 1e-6) -> None:
    for name in LIMIT_NAMES:
        assert outcome.trajectory.violation[name] <= abs_tol, name


@pytest.mark.parametrize("ride", sorted(REFERENCE))
@pytest.mark.parametrize(
    "solver, form",
    [
        ("piqp", "lifted"),
        ("clarabel", "lifted"),
        # The condensed form is dense in time (15-20 s a ride here): its agreement with the lifted
        # form is tests/test_forms.py's; these are the slow extra checks.
        pytest.param("piqp", "condensed", marks=pytest.mark.slow),
        pytest.param("clarabel", "condensed", marks=pytest.mark.slow),
    ],
)
def test_reference_optima(ride: str, solver: str, form: str) -> None:
    outcome = solve(make_scenario(trajectory={"builtin": ride}), solver, form, "high")
    assert outcome.status == "optimal", outcome.native_status
    # 1e-5 relative of the 6-digit reference (rounding of the reference itself is < 2.5e-6).
    assert outcome.trajectory.cost == pytest.approx(REFERENCE[ride], rel=1e-5)
    assert_limits_met(outcome)


OTHER_SCENARIOS = {
    "reid-nahon": {"vestibular": {"preset": "reid-nahon"}},
    "head-offset": {"simulator": {"head_offset": 1.0}},
    "weights": {"weights": {"Q": [2.0, 0.5], "R": [1e-3, 1e-2]}},
    "dt-0.02": {"dt": 0.02},
    "theta-limit": {"simulator": {"theta_max": 0.05}, "trajectory": {"builtin": "surge-ramp"}},
    "loose-d": {"simulator": {"d_max": 0.5, "v_max": "inf"}},
    "random": {"trajectory": {"builtin": "random", "duration": 6.0, "seed": 11}},
}


@pytest.mark.parametrize("name", sorted(OTHER_SCENARIOS))
def test_three_backends_agree(name: str) -> None:
    scenario = make_scenario(**OTHER_SCENARIOS[name])
    costs = {}
    for solver, form in (("piqp", "lifted"), ("clarabel", "lifted"), ("daqp", "condensed")):
        outcome = solve(scenario, solver, form, "high")
        # "inaccurate" here means: the backend said solved, but a recomputed limit
        # is off by more than 1e-9 relative (still far inside the 1e-6 asked here).
        assert outcome.status in ("optimal", "inaccurate"), (solver, outcome.native_status)
        assert outcome.backend_status == "optimal"
        assert_limits_met(outcome)
        costs[solver] = outcome.trajectory.cost
    ref = costs["daqp"]
    for solver, cost in costs.items():
        assert cost == pytest.approx(ref, rel=1e-6), (solver, costs)


def _csv_scenario(tmp_path, n_samples: int):
    ride = random_ride((n_samples - 1) * 0.01, 0.01, seed=n_samples)
    path = tmp_path / "ride.csv"
    t = np.arange(ride.N + 1) * 0.01
    np.savetxt(
        path,
        np.column_stack([t, ride.theta_dot, ride.a_x]),
        delimiter=",",
        header="t,theta_dot,a_x",
        comments="",
        fmt="%.17g",
    )
    return scenario_from_dict({"dt": 0.01, "trajectory": {"csv": str(path)}})


@pytest.mark.parametrize("n_samples", [1000, 10_000])
def test_csv_rides_agree_across_backends(tmp_path, n_samples: int) -> None:
    scenario = _csv_scenario(tmp_path, n_samples)
    assert scenario.N == n_samples - 1
    a = solve(scenario, "piqp", "lifted", "high")
    b = solve(scenario, "clarabel", "lifted", "high")
    for outcome in (a, b):
        assert outcome.backend_status == "optimal"
        assert_limits_met(outcome)
    assert a.trajectory.cost == pytest.approx(b.trajectory.cost, rel=1e-6)


@pytest.mark.slow
def test_csv_ride_1e5(tmp_path) -> None:
    scenario = _csv_scenario(tmp_path, 100_000)
    a = solve(scenario, "piqp", "lifted", "high")
    b = solve(scenario, "clarabel", "lifted", "high")
    assert a.backend_status == b.backend_status == "optimal"
    assert a.trajectory.cost == pytest.approx(b.trajectory.cost, rel=1e-6)
