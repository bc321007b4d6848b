"""The receding horizon: windows from a state, never infeasible, and the principle of optimality."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from qpwash.certificate import certify
from qpwash.cli import main
from qpwash.errors import InputError
from qpwash.forms import build_form
from qpwash.mpc import MPCSettings, run_mpc
from qpwash.pipeline import solve
from qpwash.problem import build_problem

from .conftest import make_scenario

DT = 0.02  # N = 200 for the 4 s builtins: short tests


def builtin(name: str):
    return make_scenario(dt=DT, trajectory={"builtin": name, "duration": 4.0})


@pytest.mark.parametrize("ride", ["doublet-pitch", "surge-ramp", "pitch-surge"])
@pytest.mark.parametrize("solver, form", [("piqp", "lifted"), ("clarabel", "lifted"), ("daqp", "condensed")])
def test_a_horizon_as_long_as_the_ride_gives_the_offline_optimum(ride: str, solver: str, form: str) -> None:
    # Principle of optimality: every window is the tail of the offline problem from the current state.
    result = run_mpc(
        builtin(ride), solver, form, "high", MPCSettings(horizon_s=4.0, every=20, deadline_s=math.inf)
    )
    assert result.offline_status == "optimal"
    assert result.trajectory.cost == pytest.approx(result.J_offline, rel=1e-6)
    assert result.fallbacks == 0 and result.steps == 11


@pytest.mark.parametrize("ride", ["doublet-pitch", "surge-ramp", "pitch-surge", "random"])
def test_short_horizons_are_never_infeasible_and_cost_more_when_shorter(ride: str) -> None:
    sections = {"trajectory": {"builtin": ride, "duration": 4.0 if ride != "random" else 10.0, "seed": 5}}
    if ride != "random":
        sections["trajectory"].pop("seed")
    scenario = make_scenario(dt=DT, **sections)
    ratios = []
    for horizon in (0.5, 1.0, 2.0, 4.0):
        result = run_mpc(
            scenario, "piqp", "lifted", "high", MPCSettings(horizon_s=horizon, every=5, deadline_s=math.inf)
        )
        summary = result.summary()
        assert summary["infeasible_steps"] == 0, (horizon, summary["step_statuses"])
        # a plan 2e-9 over a limit at `high` is not applied: the shifted previous plan is (rare)
        assert result.fallbacks <= result.steps // 10, (horizon, summary["step_statuses"])
        assert result.trajectory.max_violation_rel <= 1e-9, horizon
        ratios.append(summary["J_ratio"])
    assert all(r >= 1 - 1e-6 for r in ratios)
    assert all(a >= b * (1 - 1e-6) for a, b in itertools.pairwise(ratios)), ratios


def test_a_window_from_a_state_is_the_same_problem_in_every_form() -> None:
    problem = build_problem(
        make_scenario(dt=DT, trajectory={"builtin": "random", "duration": 3.0, "seed": 2})
    )
    rng = np.random.default_rng(0)
    window = problem.window(
        np.ascontiguousarray(problem.u_a[20:120]),
        x0=0.1 * rng.standard_normal(8),
        p0=np.array([0.05, 0.02, 0.01]),
        terminal=True,
    )
    costs = {}
    for solver, kind in [("piqp", "lifted"), ("piqp", "condensed-dense"), ("clarabel", "condensed-sparse")]:
        qp = build_form(window, kind.split("-")[0], dense=kind == "condensed-dense")
        from qpwash.solvers import get_backend, get_profile

        result = get_backend(solver).solve(qp, get_profile("high"))  # type: ignore[misc]
        u = qp.to_inputs(result.x)
        cert = certify(window, u, qp.limit_multipliers(result.y, result.z, result.z_box))
        assert cert.passes(1e-8), (solver, kind, cert)
        costs[kind] = cert.cost
        # the terminal condition: at rest in velocity after the last input
        from qpwash.certificate import limit_quantities

        assert abs(limit_quantities(window, u)[-1, 3]) <= 1e-9
    # the operator form takes the window too (fftcg solves it: tests/test_fftcg_windows.py)
    qp = build_form(window, "operator")
    from qpwash.solvers import get_backend, get_profile

    result = get_backend("fftcg").solve(qp, get_profile("high"))  # type: ignore[misc]
    cert = certify(window, qp.to_inputs(result.x), qp.limit_multipliers(result.y, result.z, result.z_box))
    assert cert.passes(1e-8), cert
    costs["operator"] = cert.cost
    assert max(costs.values()) - min(costs.values()) <= 1e-7 * max(costs.values())


def test_settings_and_cli_errors(tmp_path) -> None:
    for bad in ({"horizon_s": 0.0}, {"horizon_s": 1.0, "every": 0}, {"horizon_s": 1.0, "preview": "psychic"}):
        with pytest.raises(InputError):
            MPCSettings(**bad)  # type: ignore[arg-type]
    scenario = "experiments/scenarios/doublet-pitch.toml"
    out = tmp_path / "m.csv"
    assert main(["mpc", scenario, "--solver", "paper-cg", "--horizon", "1", "-o", str(out)]) == 2
    assert main(["mpc", scenario, "--solver", "piqp", "--horizon", "-1", "-o", str(out)]) == 2
    assert not out.exists()
    args = ["mpc", scenario, "--solver", "piqp", "--horizon", "4", "--every", "50", "--deadline", "none"]
    assert main([*args, "-o", str(out)]) == 0
    import json

    summary = json.loads(out.with_suffix(".json").read_text())
    # PIQP solves each window within the limits less its tolerance (1e-6 absolute at mid), so that
    # what it emits is within the limits exactly: J_mpc is the optimum of those limits, a little above.
    assert 1 - 1e-9 <= summary["J_ratio"] <= 1 + 1e-4 and summary["steps"] == 9
    assert summary["emitted_excess_rel"] == 0.0
    for key in ("solve_latency_s", "step_latency_s", "deadline_misses", "warm_start_used", "iterations"):
        assert key in summary


def test_the_offline_pipeline_refuses_a_window() -> None:
    problem = build_problem(builtin("doublet-pitch"))
    window = problem.window(np.ascontiguousarray(problem.u_a[:50]), p0=np.array([0.0, 0.01, 0.0]))
    with pytest.raises(ValueError, match="window"):
        solve(window, "piqp", "lifted")


@pytest.mark.slow
def test_a_60_s_random_ride_at_four_horizons() -> None:
    scenario = make_scenario(dt=0.01, trajectory={"builtin": "random", "duration": 60.0, "seed": 0})
    ratios = []
    for horizon in (0.5, 1.0, 2.0, 4.0):
        result = run_mpc(
            scenario, "piqp", "lifted", "high", MPCSettings(horizon_s=horizon, every=5, deadline_s=math.inf)
        )
        assert result.summary()["infeasible_steps"] == 0
        assert result.trajectory.max_violation_rel <= 1e-9
        ratios.append(result.summary()["J_ratio"])
    assert all(a >= b * (1 - 1e-6) for a, b in itertools.pairwise(ratios)), ratios


def test_a_control_period_longer_than_the_window_keeps_the_states_aligned() -> None:
    # K > window: the inputs past the plan are 0 (the platform is at rest by the terminal row)
    scenario = builtin("pitch-surge")
    result = run_mpc(
        scenario,
        "piqp",
        "lifted",
        "high",
        MPCSettings(horizon_s=DT, every=5, deadline_s=math.inf),
        offline=False,
    )
    from qpwash.trajectory import evaluate

    u = result.trajectory.u_s
    steps = u[:200].reshape(-1, 5, 2)  # N + 1 = 201 samples: 40 full steps, then the last sample
    assert np.all(steps[:, 2:] == 0.0)  # a window of 2 samples, then 3 zeros per step
    problem = build_problem(scenario)
    assert evaluate(problem, u).cost == pytest.approx(result.trajectory.cost, rel=1e-12)


def test_the_mpc_report_names_the_fastest_by_p99_and_the_budget(tmp_path) -> None:
    import json

    from qpwash.runner.report import write_report
    from qpwash.runner.results import assemble, write_results

    def row(solver: str, latency_ms: float, **kw) -> dict:
        times = [latency_ms * 1e-3] * 99 + [2 * latency_ms * 1e-3]
        base = {
            "grid": "g",
            "scenario": "s",
            "N": 100,
            "dt": 0.01,
            "solver": solver,
            "form": "lifted",
            "accuracy": "mid",
            "horizon_s": 1.0,
            "every": 1,
            "preview": "perfect",
            "repeat": 0,
            "status": "optimal",
            "steps": 100,
            "fallbacks": 0,
            "infeasible_steps": 0,
            "warm_start_used": 0,
            "J_mpc": 1.1,
            "J_offline": 1.0,
            "J_ratio": 1.1,
            "max_violation_rel": 0.0,
            "deadline_s": 0.01,
            "budget_s": 0.01,
            "deadline_misses": 0,
            "deadline_miss_rate": 0.0,
            "emitted_excess_rel": 0.0,
            "iterations_median": 10,
            "step_latencies_s": json.dumps(times),
            "started_at": "2026-01-01T00:00:00+00:00",
        }
        for which in ("solve", "step"):
            for stat, q in (("median", 50), ("p95", 95), ("p99", 99), ("max", 100)):
                base[f"{which}_latency_{stat}_s"] = float(np.percentile(times, q))
        return {**base, **kw}

    rows = [
        row("fast", 4.0),
        row("slow", 30.0, deadline_misses=100, deadline_miss_rate=1.0),
        row("broken", 1.0, emitted_excess_rel=1e-9),
    ]
    write_results(assemble(rows, "mpc"), tmp_path)
    text = write_report(tmp_path).read_text()
    assert "**fast (lifted, mid)**" in text and "its every step meets the 10 ms deadline" in text
    assert (tmp_path / "latency_s.png").stat().st_size > 1000 and (tmp_path / "price.png").exists()


# ------------------------------------------------------------------ six DOF
def _six(**changes):
    from qpwash.scenario import scenario_from_dict

    data = {
        "dof": 6,
        "dt": 0.02,
        "trajectory": {"builtin": "random6", "duration": 4.0, "seed": 3, "rate_rms": 0.6, "acc_rms": 0.8},
        "vestibular": {"preset": "reid-nahon"},
        "simulator": {"preset": "eclipse-ii", "head_offset": 0.8, "phi_max": 0.05, "psi_max": 0.08},
        **changes,
    }
    return scenario_from_dict(data)


@pytest.mark.parametrize("solver, form", [("piqp", "lifted"), ("fftcg", "operator")])
def test_six_dof_mpc_runs_each_pair_and_never_beats_the_offline_optimum(solver: str, form: str) -> None:
    from qpwash.mpc import run_mpc6
    from qpwash.sixdof import build_problem6, evaluate6

    problem = build_problem6(_six())
    assert problem.pairs == ("pitch-surge", "roll-sway", "yaw-heave")
    settings = MPCSettings(horizon_s=1.0, every=5, deadline_s=math.inf)
    result = run_mpc6(problem, solver, form, "high", settings)
    summary = result.summary()
    assert result.offline_status == "optimal"
    # A few roll-sway windows have no interior wider than eps / 10 (a plan braking at exactly the
    # acceleration limit next to the travel limit): fftcg refuses them (status error, no limit is
    # widened) and the loop applies the previous plan there, and says why; what is emitted is
    # within every limit exactly.
    refused = [s for s in result.statuses if s != "optimal"]
    assert result.fallbacks == len(refused) == sum(summary["fallback_reasons"].values())
    if solver == "fftcg":  # its refusal of a window without an interior (PIQP's path is CPU-dependent)
        assert set(refused) <= {"error"}
    assert result.fallbacks <= (2 if solver == "piqp" else 6)
    assert result.emitted_excess_rel == 0.0 and result.trajectory.max_violation_rel == 0.0
    # The closed loop is feasible for the whole ride, so it costs at least the offline optimum.
    assert summary["J_ratio"] >= 1 - 1e-6
    # It is the three pairs' receding horizons joined, judged on the six-DOF problem.
    parts = [run_mpc(p, solver, form, "high", settings, offline=False) for p in problem.problems]
    joined = problem.join([np.asarray(r.trajectory.u_s) for r in parts])
    np.testing.assert_allclose(result.trajectory.u_s, joined, rtol=0, atol=1e-12)
    assert result.trajectory.cost == pytest.approx(evaluate6(problem, joined).cost, rel=1e-12)
    assert result.trajectory.cost == pytest.approx(sum(r.trajectory.cost for r in parts), rel=1e-9)
    # One control step solves the three windows: its solve time is their sum at that step.
    assert result.steps == parts[0].steps == len(result.step_time_s)
    assert set(summary["pairs"]) == set(problem.pairs)
    for pair in problem.pairs:
        for stat in ("median", "p99", "max"):
            assert summary["solve_latency_s"][stat] >= summary["pairs"][pair]["solve_latency_s"][stat]


def test_six_dof_mpc_of_a_pitch_surge_ride_is_the_two_dof_mpc() -> None:
    from qpwash.mpc import run_mpc6

    two = builtin("pitch-surge")
    six = make_scenario(dt=DT, trajectory={"builtin": "pitch-surge", "duration": 4.0}, dof=6)
    assert type(six).__name__ == "Scenario6"
    settings = MPCSettings(horizon_s=1.0, every=10, deadline_s=math.inf)
    a = run_mpc(two, "piqp", "lifted", "high", settings, offline=False)
    b = run_mpc6(six, "piqp", "lifted", "high", settings, offline=False)
    assert b.trajectory.pairs == ("pitch-surge",)
    assert b.trajectory.cost == pytest.approx(a.trajectory.cost, rel=1e-9)


def test_six_dof_mpc_writes_six_dof_columns(tmp_path) -> None:
    # A coupled workspace (hexapod, cylinder) is taken too: tests/test_mpc_hexapod.py.
    import json

    import pandas as pd

    toml = tmp_path / "six.toml"
    toml.write_text(
        'dof = 6\ndt = 0.02\n[trajectory]\nbuiltin = "random6"\nduration = 2.0\nseed = 1\n'
        '[simulator]\npreset = "eclipse-ii"\n'
    )
    out = tmp_path / "m.csv"
    assert (
        main(
            [
                "mpc",
                str(toml),
                "--solver",
                "piqp",
                "--horizon",
                "0.5",
                "--every",
                "5",
                "--deadline",
                "none",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    frame = pd.read_csv(out)
    for column in ("theta_dot_s", "a_x_s", "phi_dot_s", "a_y_s", "psi_dot_s", "a_z_s", "y_s", "z_s"):
        assert column in frame.columns
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["J_ratio"] >= 1 - 1e-6 and summary["fallbacks"] == 0
