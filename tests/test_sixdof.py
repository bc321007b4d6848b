"""Six DOF: scenario format, reduction to pairs, and the identities the issue asks for."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from qpwash.errors import ScenarioError
from qpwash.forms import build_form
from qpwash.pipeline import reduce, solve
from qpwash.problem import build_problem
from qpwash.scenario import Scenario, scenario_from_dict
from qpwash.scenario6 import Scenario6
from qpwash.sixdof import PAIRS, build_problem6

from .reference import machine

BASE6: dict[str, Any] = {
    "dof": 6,
    "dt": 0.01,
    "trajectory": {"builtin": "random6", "duration": 2.0, "seed": 3, "rate_rms": 0.6, "acc_rms": 0.8},
    "vestibular": {"preset": "reid-nahon"},
    "simulator": {"preset": "eclipse-ii", "head_offset": 0.8, "phi_max": 0.05, "psi_max": 0.08},
}
# Backends and forms that solve 6-DOF problems at N = 200 in well under a second each.
BACKENDS = [
    ("piqp", "lifted"),
    ("piqp_multistage", "lifted"),
    ("clarabel", "lifted"),
    ("piqp", "condensed"),
    ("fftcg", "operator"),
    ("fftcg_stored", "operator"),
]


def six(**changes: Any) -> Scenario6:
    data = {**BASE6, **changes}
    scenario = scenario_from_dict(data)
    assert isinstance(scenario, Scenario6)
    return scenario


def with_channels(scenario: Scenario6, keep: tuple[int, ...]) -> Scenario6:
    """The scenario with every ride channel outside ``keep`` set to zero."""
    u = np.zeros_like(scenario.ride.u)
    u[:, list(keep)] = scenario.ride.u[:, list(keep)]
    return scenario.with_ride(dataclasses.replace(scenario.ride, u=u))


# ----------------------------------------------------------------- format
def test_two_dof_files_stay_two_dof() -> None:
    data = {k: v for k, v in BASE6.items() if k != "dof"}
    data["trajectory"] = {"builtin": "pitch-surge", "duration": 1.0}
    data["simulator"] = {"preset": "eclipse-ii", "a_max": 0.5}
    assert isinstance(scenario_from_dict(data), Scenario)
    data["simulator"] = {"preset": "eclipse-ii", "a_y_max": 0.5}
    assert isinstance(scenario_from_dict(data), Scenario6)


def test_aliases_weights_and_axes() -> None:
    sc = six(
        simulator={"preset": "eclipse-ii", "a_max": 0.5, "d_max": 0.02, "v_y_max": 0.1},
        weights={"Q": [2.0, 3.0], "R": [1e-3] * 6},
        vestibular={"preset": "telban-cardullo", "roll": {"tau_1": 6.1}},
    )
    assert sc.limits.a_x_max == 0.5 and sc.limits.x_max == 0.02 and sc.limits.v_y_max == 0.1
    assert sc.Q.tolist() == [1.0, 2.0, 1.0, 3.0, 1.0, 1.0]  # two values: the pitch-surge pair
    assert sc.R.tolist() == [1e-3] * 6
    assert sc.vestibular.roll.tau_1 == 6.1 and sc.vestibular.pitch.tau_1 != 6.1


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"dof": 3}, "dof must be 2 or 6"),
        ({"simulator": {"a_max": 1.0, "a_x_max": 1.0}}, "set the same limit"),
        ({"simulator": {"a_y_maxx": 1.0}}, "did you mean 'a_y_max'"),
        ({"simulator": {"z_max": 0.0}}, "must be > 0"),
        ({"weights": {"Q": [1.0] * 5}}, "expected a list of 6 numbers"),
        ({"weights": {"R": [1.0] * 5 + [-1.0]}}, "must be >= 0"),
        ({"vestibular": {"roll": {"tau_9": 1.0}}}, "unknown key [vestibular.roll] 'tau_9'"),
        ({"vestibular": {"preset": "reid"}}, "unknown preset 'reid'"),
        ({"trajectory": {"builtin": "random6", "duration": 1.0, "theta_dot_rms": 1.0}}, "unknown key"),
    ],
)
def test_bad_six_dof_scenarios(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError, match=r"^<scenario>: ") as info:
        six(**changes)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_csv_channels_aliases_and_errors(tmp_path: Path) -> None:
    t = np.arange(5) * 0.01
    path = tmp_path / "ride.csv"
    pd.DataFrame({"t": t, "p": np.ones(5), "a_z": 2 * np.ones(5)}).to_csv(path, index=False)
    sc = six(trajectory={"csv": str(path)})
    assert sc.ride.u[:, 0].tolist() == [1.0] * 5 and sc.ride.u[:, 5].tolist() == [2.0] * 5
    assert not np.any(sc.ride.u[:, 1:5])  # missing channels are zero
    assert build_problem6(sc).pairs == ("roll-sway", "yaw-heave")
    pd.DataFrame({"t": t, "q": t, "theta_dot": t}).to_csv(path, index=False)
    with pytest.raises(ScenarioError, match="'q' and 'theta_dot' are both theta_dot"):
        six(trajectory={"csv": str(path)})
    pd.DataFrame({"t": t, "a_yy": t}).to_csv(path, index=False)
    with pytest.raises(ScenarioError, match="unknown column 'a_yy'"):
        six(trajectory={"csv": str(path)})


# ----------------------------------------------------------------- identities
def test_pitch_surge_only_is_the_two_dof_problem_array_for_array() -> None:
    two = {
        "dt": 0.01,
        "trajectory": {"builtin": "pitch-surge", "duration": 1.0},
        "vestibular": {"preset": "reid-nahon"},
        "simulator": {"preset": "eclipse-ii", "head_offset": 0.5, "theta_max": 0.1},
        "weights": {"Q": [1.0, 2.0], "R": [1e-4, 3e-4]},
    }
    p2 = build_problem(scenario_from_dict(two))  # type: ignore[arg-type]
    p6 = reduce(scenario_from_dict({**two, "dof": 6}))
    assert p6.pairs == ("pitch-surge",)  # type: ignore[union-attr]
    (p,) = p6.problems  # type: ignore[union-attr]
    for name in ("A", "B", "C", "D"):
        assert np.array_equal(getattr(p.model, name), getattr(p2.model, name))
    assert np.array_equal(p.u_a, p2.u_a) and np.array_equal(p.Q, p2.Q) and np.array_equal(p.R, p2.R)
    assert p.limits == p2.limits
    for form, names in (("condensed", ("H", "c", "G", "h", "lb", "ub")), ("lifted", ("P", "q", "A", "b"))):
        f2, f6 = build_form(p2, form), build_form(p6, form)
        for name in names:
            a, b = getattr(f2, name), getattr(f6, name)
            a = a.toarray() if hasattr(a, "toarray") else a
            b = b.toarray() if hasattr(b, "toarray") else b
            assert np.array_equal(a, b), (form, name)
    o2, o6 = solve(p2, "piqp", "lifted", "high"), solve(p6, "piqp", "lifted", "high")
    assert o2.certificate == o6.certificate
    assert o6.trajectory.cost == o2.trajectory.cost


@pytest.mark.parametrize(("solver", "form"), BACKENDS)
def test_box_six_dof_costs_the_sum_of_its_planes(solver: str, form: str) -> None:
    sc = six()
    whole = solve(sc, solver, form, "high")
    assert reduce(sc).pairs == PAIRS  # type: ignore[union-attr]
    planes = {"pitch-surge": (1, 3), "roll-sway": (0, 4), "yaw": (2,), "heave": (5,)}
    parts = {name: solve(with_channels(sc, keep), solver, form, "high") for name, keep in planes.items()}
    outcomes = [whole, *parts.values()]
    for o in outcomes:
        assert o.trajectory is not None and o.certificate is not None, (o.status, o.message)
    # The optimum of the whole is the sum of the planes': a feasible answer on one side costs at least
    # the other side's certified lower bound (valid for any answer), whatever the statuses.
    feasible = {id(o): o.trajectory.max_violation_rel <= 1e-12 for o in outcomes}
    total = sum(o.trajectory.cost for o in parts.values())
    if feasible[id(whole)]:
        assert whole.trajectory.cost >= sum(o.certificate.lower_bound for o in parts.values()) - 1e-9 * total
    if all(feasible[id(o)] for o in parts.values()):
        assert total >= whole.certificate.lower_bound - 1e-9 * total
    if any(o.status != "optimal" for o in outcomes):
        # A backend's own miss, which depends on its build (PIQP's AVX2 build ends one plane max_iter).
        assert {str(o.status) for o in outcomes} <= {"optimal", "max_iter", "inaccurate"}
        pytest.skip(f"{solver} not optimal on every plane ({machine()})")
    assert abs(whole.trajectory.cost - total) <= 1e-8 * total
    assert whole.certificate.passes(1e-9)


def test_mirrored_roll_sway_costs_what_pitch_surge_costs() -> None:
    base = {
        **BASE6,
        "trajectory": {"builtin": "random6", "duration": 2.0, "seed": 5},
        "vestibular": {"preset": "reid-nahon", "roll": dataclasses.asdict(six().vestibular.pitch)},
        "simulator": {
            "preset": "eclipse-ii",
            "head_offset": 1.0,
            "theta_max": 0.07,
            "phi_max": 0.07,
            "x_max": 0.03,
            "y_max": 0.03,
        },
    }
    sc = six(**base)
    assert sc.vestibular.roll == sc.vestibular.pitch
    u = sc.ride.u
    ps = np.zeros_like(u)
    ps[:, [1, 3]] = u[:, [1, 3]]
    rs = np.zeros_like(u)
    rs[:, 0], rs[:, 4] = -u[:, 1], u[:, 3]  # (phi_dot, a_y) = (-theta_dot, a_x)
    costs = []
    for ride in (ps, rs):
        outcome = solve(sc.with_ride(dataclasses.replace(sc.ride, u=ride)), "fftcg", "operator", "high")
        assert outcome.status == "optimal"
        costs.append(outcome.trajectory.cost)
    assert abs(costs[0] - costs[1]) <= 1e-10 * costs[0]
    # ... and the head offset matters with the mirrored sign: the unmirrored ride costs something else.
    wrong = np.zeros_like(u)
    wrong[:, 0], wrong[:, 4] = u[:, 1], u[:, 3]
    outcome = solve(sc.with_ride(dataclasses.replace(sc.ride, u=wrong)), "fftcg", "operator", "high")
    assert abs(outcome.trajectory.cost - costs[0]) > 1e-3 * costs[0]


def test_cli_solve_writes_the_six_dof_columns(tmp_path: Path) -> None:
    scenario = tmp_path / "six.toml"
    scenario.write_text(
        'dof = 6\ndt = 0.01\n[trajectory]\nbuiltin = "random6"\nduration = 1.0\n'
        '[simulator]\npreset = "eclipse-ii"\n'
    )
    out = tmp_path / "out.csv"
    cmd = [sys.executable, "-m", "qpwash.cli", "solve", str(scenario), "--solver", "fftcg", "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    frame = pd.read_csv(out)
    for column in (
        "theta_dot_s",
        "d_s",
        "phi_dot_s",
        "a_y_s",
        "phi_s",
        "v_y_s",
        "y_s",
        "psi_s",
        "z_s",
        "f_z_hat_s",
    ):
        assert column in frame.columns
    assert np.max(np.abs(frame["y_s"])) <= 0.0372 * (1 + 1e-6)


def test_compare_runs_the_baselines_per_pair_on_the_same_yardstick(tmp_path: Path) -> None:
    from qpwash.baselines.compare6 import compare6
    from qpwash.sixdof import evaluate6

    sc = six(trajectory={"builtin": "random6", "duration": 4.0, "seed": 1})
    result = compare6(sc, solver="fftcg", form="operator", accuracy="mid")
    assert result.ratios_valid
    summary = result.summary()
    assert summary["pairs"] == list(PAIRS)
    # Each baseline's six-DOF cost is the sum of its pairs' costs, recomputed by the same evaluation.
    for name in ("lqr", "classical"):
        traj = result.trajectories()[name]
        again = evaluate6(result.problem, traj.u_s)
        assert again.cost == traj.cost
        assert abs(sum(summary["cost_per_pair"][name].values()) - traj.cost) <= 1e-9 * traj.cost
        assert traj.max_violation_rel <= 1e-6  # tuned to the limits
        assert summary["ratios"][f"J_{name}/J_qp"] >= 1.0 - 1e-9  # the QP is optimal


def test_compare_with_a_hexapod_retunes_the_baselines_until_the_exact_legs_hold() -> None:
    from qpwash.baselines.compare6 import _fits, _quadratic, compare6, workspace_scale
    from qpwash.sixdof import evaluate6
    from qpwash.workspace import exact_legs

    hexapod = {"preset": "generic", "l_min": 0.285, "l_max": 0.31, "relinearise": 6}
    simulator = {"preset": "eclipse-ii", "phi_max": 0.1, "theta_max": 0.1, "psi_max": 0.1, "hexapod": hexapod}
    sc = six(
        trajectory={"builtin": "random6", "duration": 2.0, "seed": 2, "acc_rms": 1.0}, simulator=simulator
    )
    result = compare6(sc, solver="piqp", form="lifted", accuracy="mid")
    assert result.qp.status == "optimal" and result.qp.extras["legs"]["worst"] <= 1e-6
    problem = result.problem
    assert problem.hexapod is not None
    j_qp = result.qp.trajectory.cost
    washouts = {"lqr": result.lqr, "classical": result.classical}
    for name in ("lqr", "classical"):
        u = problem.join([np.asarray(w.trajectory.u_s) for w in washouts[name]])
        # Stage 1: the command scaled as a whole; a little more and a leg is over its stroke.
        scale = result.workspace_scales[name]
        assert 0.0 < scale < 1.0 and scale == workspace_scale(problem, u)
        assert not _fits(problem, min(1.0, scale * 1.01) * u)
        # Stage 2: per-channel gains, which fit, never cost more, and are judged like the QP.
        tuning = result.workspace_tunings[name]
        traj = result.trajectories()[name]
        np.testing.assert_array_equal(traj.u_s, tuning.gains * u)
        assert np.all((tuning.gains >= 0.0) & (tuning.gains <= 1.0))
        assert exact_legs(problem.hexapod, problem.pose(traj.u_s)).worst <= 1e-6
        assert tuning.cost == traj.cost <= tuning.cost_uniform * (1 + 1e-12)
        assert traj.cost >= j_qp * (1 - 1e-9)
        # J is an exact quadratic in the gains: the model matches the judge at random gains.
        channels = [i for i in range(6) if np.any(u[:, i] != 0.0)]
        g, A = _quadratic(problem, u, channels)
        j0 = evaluate6(problem, 0.0 * u).cost
        rng = np.random.default_rng(0)
        for _ in range(3):
            gains = np.zeros(6)
            gains[channels] = rng.uniform(0.0, 1.0, len(channels))
            s = gains[channels]
            assert abs(j0 + g @ s + s @ A @ s - evaluate6(problem, gains * u).cost) <= 1e-9 * j0
        # Locally tuned: moving one gain by 1 % either breaks the workspace or does not lower J.
        for c in channels:
            for step in (0.99, 1.01):
                trial = tuning.gains.copy()
                trial[c] = min(1.0, trial[c] * step)
                if trial[c] != tuning.gains[c] and _fits(problem, trial * u):
                    assert evaluate6(problem, trial * u).cost >= tuning.cost * (1 - 1e-7)
    summary = result.summary()["methods"]["lqr"]["workspace_tuning"]
    assert set(summary) == {"gains", "cost_uniform_scale", "cost", "steps"}


@pytest.mark.parametrize("method", ["condensed-dense", "operator"])
def test_table1_of_a_six_dof_ride_sums_its_pairs(method: str) -> None:
    from qpwash.runner.jobs import Table1Job
    from qpwash.runner.table1 import measure_table1

    sc = six(trajectory={"builtin": "random6", "duration": 1.0, "seed": 0})
    job = Table1Job(
        scenario="s",
        scenario_path="-",
        scenario_text="",
        csv_N=None,
        dt=0.01,
        N=sc.N,
        repeat=0,
        time_limit_s=10,
        memory_limit_gb=1,
        grace_s=1,
        method=method,
        min_time_s=0.01,
    )
    rows = measure_table1(job, sc)
    assert [r["step"] for r in rows] == ["prestep", "H_product", "F_product"]
    assert all(r["status"] == "ok" and r["time_s"] > 0 for r in rows)
    if method == "condensed-dense":  # three pairs' dense H, each (2n)^2 doubles
        assert rows[1]["storage_mb"] == pytest.approx(3 * (2 * (sc.N + 1)) ** 2 * 8 / 2**20)
