"""The washout online (issue 22): a hard deadline, nothing emitted beyond a limit, which backend meets it."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from qpwash.solvers import Backend, BackendResult, get_backend, register_backend

from qpwash.cli import main
from qpwash.mpc import MPCSettings, run_mpc
from qpwash.problem import build_problem
from qpwash.scenario import load_scenario
from qpwash.simulator import platform_states

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "experiments" / "scenarios"


def short(name: str = "surge-ramp", seconds: float = 1.0) -> Any:
    return load_scenario(SCENARIOS / f"{name}.toml").shortened(seconds)


class Scripted:
    """A backend that answers as PIQP does, but sleeps on chosen calls and can spoil its answer."""

    def __init__(self, name: str, sleep_on: set[int] = frozenset(), scale: float = 1.0) -> None:  # type: ignore[assignment]
        self.calls = 0
        self.sleep_on, self.scale = sleep_on, scale
        self.plans: list[np.ndarray] = []
        self.backend = Backend(
            name=name,
            family="test",
            forms=("lifted",),
            installed=True,
            version="0",
            install="(test only)",
            solve=self.solve,
            description="PIQP, delayed or spoiled on purpose",
        )
        register_backend(self.backend)

    def solve(self, qp: Any, profile: Any, **_: Any) -> BackendResult:
        self.calls += 1
        result = get_backend("piqp").solve(qp, profile)  # type: ignore[misc]
        if self.scale != 1.0 and result.x is not None:
            result.x = result.x * self.scale
        if result.x is not None:
            self.plans.append(qp.to_inputs(result.x))
        if self.calls in self.sleep_on:
            time.sleep(1.0)
        return result


def test_a_late_step_applies_the_previous_plans_next_input() -> None:
    fake = Scripted("late-piqp", sleep_on={3})  # call 1: warm-up, 2: the step at k = 0, 3: k = 1
    settings = MPCSettings(
        horizon_s=0.3, every=1, deadline_s=0.6
    )  # a step here takes ~10 ms, the late one 1 s
    result = run_mpc(short(), fake.backend.name, "lifted", "mid", settings, offline=False)
    u = np.asarray(result.trajectory.u_s)
    assert result.statuses[1] == "deadline" and result.misses >= 1
    # the plan of step k = 0 (call 2), its second input: what a real loop sends when the solve is late
    np.testing.assert_array_equal(u[1], fake.plans[1][1])
    assert result.emitted_excess_rel == 0.0 and result.trajectory.max_violation_rel == 0.0


def test_every_step_late_emits_rest() -> None:
    fake = Scripted("always-late", sleep_on=set(range(2, 1000)))
    settings = MPCSettings(horizon_s=0.05, every=1, deadline_s=0.6)
    result = run_mpc(short(seconds=0.05), fake.backend.name, "lifted", "mid", settings, offline=False)
    assert result.misses == result.steps and set(result.statuses) == {"deadline"}
    np.testing.assert_array_equal(np.asarray(result.trajectory.u_s), 0.0)  # never a plan in time: at rest


def test_deadline_none_waits_for_every_solve() -> None:
    fake = Scripted("slow-piqp", sleep_on={3})
    settings = MPCSettings(horizon_s=0.3, every=1, deadline_s=math.inf)
    result = run_mpc(short(), fake.backend.name, "lifted", "mid", settings, offline=False)
    assert result.misses == 0 and "deadline" not in result.statuses
    assert result.summary()["over_budget_steps"] >= 1  # counted, not enforced


def test_a_plan_beyond_a_limit_is_not_emitted() -> None:
    # Every answer 1e-3 beyond PIQP's: the plan would exceed a limit where PIQP's binds.
    fake = Scripted("spoiled-piqp", scale=1.0 + 1e-3)
    settings = MPCSettings(horizon_s=0.5, every=1, deadline_s=math.inf)
    result = run_mpc(short("pitch-surge", 3.0), fake.backend.name, "lifted", "mid", settings, offline=False)
    reasons = result.summary()["fallback_reasons"]
    assert result.fallbacks >= 1 and reasons.get("the plan exceeds a limit", 0) >= 1
    assert result.emitted_excess_rel == 0.0 and result.trajectory.max_violation_rel == 0.0


@pytest.mark.parametrize("solver", ["piqp", "clarabel", "fftcg"])
def test_what_is_emitted_is_within_every_limit_exactly(solver: str) -> None:
    # Issue 22: PIQP at H = 1 s emitted a displacement 8e-10 m beyond d_max (exit status 0). Here the
    # rate, acceleration, velocity and displacement limits all bind (to 1e-4 or closer).
    scenario = short("pitch-surge", 3.0)
    result = run_mpc(
        scenario, solver, None, "mid", MPCSettings(horizon_s=1.0, deadline_s=math.inf), offline=False
    )
    u = np.asarray(result.trajectory.u_s)
    theta, v, d = platform_states(u, scenario.dt)
    lim = build_problem(scenario).limit_vector()
    y = np.column_stack([u, theta, v, d])
    assert np.all(np.abs(y) <= lim), np.max(np.abs(y) / lim)
    assert result.emitted_excess_rel == 0.0
    binds = np.max(np.abs(y), axis=0) / lim  # the check is not vacuous: the limits are reached
    assert binds[0] > 1 - 1e-5 and binds[1] > 1 - 1e-5 and binds[4] > 1 - 1e-3, binds


def test_a_window_longer_than_the_ride_is_the_offline_optimum() -> None:
    scenario = short("doublet-pitch", 2.0)
    result = run_mpc(scenario, "fftcg", None, "mid", MPCSettings(horizon_s=5.0, every=1, deadline_s=math.inf))
    assert result.fallbacks == 0 and result.emitted_excess_rel == 0.0
    assert result.J_offline == pytest.approx(result.trajectory.cost, rel=1e-6)
    assert result.trajectory.cost >= result.J_offline * (1 - 1e-9)  # never below the optimum


def test_the_cli_deadline_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = str(SCENARIOS / "surge-ramp.toml")
    out = tmp_path / "m.csv"
    base = ["mpc", scenario, "--solver", "fftcg", "--horizon", "0.2", "--duration", "0.3", "-o", str(out)]
    assert main([*base, "--deadline", "soon"]) == 2
    assert main([*base, "--deadline", "-1"]) == 2
    assert "--deadline" in capsys.readouterr().err
    assert main([*base, "--deadline", "1e-9"]) == 1  # every step late: exit status 1, said
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["deadline_misses"] == summary["steps"] and summary["deadline_s"] == 1e-9
    assert "missed the deadline" in capsys.readouterr().err
    assert main([*base, "--deadline", "none"]) == 0
    assert json.loads(out.with_suffix(".json").read_text())["deadline_misses"] == 0


# ---------------------------------------------------------------- which backend meets the deadline
def _mpc_row(solver: str, latencies_ms: list[float], **kw: Any) -> dict[str, Any]:
    times = [t * 1e-3 for t in latencies_ms]
    row = {
        "grid": "g",
        "scenario": "ride",
        "N": len(times),
        "dt": 0.01,
        "solver": solver,
        "form": "lifted",
        "accuracy": "mid",
        "horizon_s": 1.0,
        "every": 1,
        "preview": "perfect",
        "repeat": 0,
        "status": "optimal",
        "steps": len(times),
        "fallbacks": 0,
        "deadline_misses": 0,
        "emitted_excess_rel": 0.0,
        "infeasible_steps": 0,
        "warm_start_used": 0,
        "J_mpc": 1.1,
        "J_offline": 1.0,
        "J_ratio": 1.1,
        "max_violation_rel": 0.0,
        "deadline_s": 0.01,
        "budget_s": 0.01,
        "iterations_median": 10,
        "step_latencies_s": json.dumps(times),
        "cpu": "test CPU",
        "cpu_isa": "avx2+fma",
    }
    for which in ("solve", "step"):
        for stat, q in (("median", 50), ("p95", 95), ("p99", 99), ("max", 100)):
            row[f"{which}_latency_{stat}_s"] = float(np.percentile(times, q))
    return {**row, **kw}


def _mpc_results(tmp_path: Path, rows: list[dict[str, Any]], name: str = "mpcres") -> Path:
    from qpwash.runner.results import assemble, write_results

    folder = tmp_path / name
    folder.mkdir()
    write_results(assemble(rows, "mpc"), folder)
    (folder / "grid.json").write_text(json.dumps({"name": "g", "kind": "mpc"}))
    return folder


def test_recommend_online_names_the_backend_whose_every_step_met_the_deadline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [
        _mpc_row("steady", [4.0] * 99 + [6.0]),
        _mpc_row("fast-tail", [1.0] * 99 + [30.0]),  # faster median, one step over 10 ms
        _mpc_row("fell-back", [0.5] * 100, fallbacks=2),
        _mpc_row("beyond", [0.5] * 100, emitted_excess_rel=1e-9),
    ]
    folder = _mpc_results(tmp_path, rows)
    args = ["recommend", "--online", "--horizon", "1", "--deadline", "0.01", "--results", str(folder)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert text.startswith("Meets a 10 ms deadline at H = 1 s: steady")
    assert "fell-back (lifted, mid): 2 step(s) fell back" in text and "beyond (lifted, mid): emitted" in text
    assert main([*args[:-4], "--deadline", "0.005", "--results", str(folder)]) == 1  # nobody meets 5 ms
    assert "No backend met a 5 ms deadline" in capsys.readouterr().out
    assert main(["recommend", "--online", "--horizon", "1", "--results", str(folder)]) == 2


def test_recommend_online_sets_aside_runs_without_the_exact_check_or_on_another_machine(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [
        _mpc_row("steady", [4.0] * 100, started_at="2026-12-25T01:00:00+00:00"),
        _mpc_row("old", [0.5] * 100, emitted_excess_rel=None),  # before the exact check: not evidence
        _mpc_row("elsewhere", [0.5] * 100, cpu="other CPU", started_at="2026-12-01T00:00:00+00:00"),
    ]
    folder = _mpc_results(tmp_path, rows)
    args = ["recommend", "--online", "--horizon", "1", "--deadline", "0.01", "--results", str(folder)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert text.startswith("Meets a 10 ms deadline at H = 1 s: steady")
    assert (
        "1 run(s) that predate the exact check" in text and "1 run(s) on another machine (other CPU" in text
    )
    assert "old (" not in text and "elsewhere (" not in text  # set aside, neither ranked nor rejected


def test_recommend_online_judges_on_a_ride_asked_and_says_when_no_ride_is_common(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [
        _mpc_row("a", [4.0] * 100, scenario="ride-1"),
        _mpc_row("b", [2.0] * 100, scenario="ride-2"),
        _mpc_row("a", [3.0] * 100, scenario="ride-2"),
    ]
    folder = _mpc_results(tmp_path, rows)
    base = ["recommend", "--online", "--horizon", "1", "--deadline", "0.01", "--results", str(folder)]
    assert main(base) == 0  # ride-2 is the ride both ran
    assert capsys.readouterr().out.startswith("Meets a 10 ms deadline at H = 1 s: b")
    assert main([*base, "--ride", "ride-1"]) == 0  # only a ran it
    assert capsys.readouterr().out.startswith("Meets a 10 ms deadline at H = 1 s: a")
    assert main([*base, "--ride", "ride-3"]) == 2
    assert "no mpc run at H = 1 s on ride-3" in capsys.readouterr().err
    only = _mpc_results(tmp_path, rows[:2], "disjoint")
    assert main([*base[:-1], str(only)]) == 2
    err = capsys.readouterr().err
    assert "no ride at H = 1 s was run by every backend; choose with --ride" in err and "ride-1: a" in err


def test_the_mpc_report_has_a_table_per_ride_and_horizon(tmp_path: Path) -> None:
    from qpwash.runner.report import write_report

    rows = [
        _mpc_row("a", [4.0] * 100),
        _mpc_row("b", [5.0] * 100, fallbacks=1),
        _mpc_row("a", [8.0] * 100, horizon_s=2.0),
    ]
    folder = _mpc_results(tmp_path, rows)
    text = write_report(folder).read_text()
    assert text.count("### H = ") == 2 and "### H = 2 s, every 1 sample(s), perfect preview" in text
    header = next(line for line in text.splitlines() if line.startswith("| backend |"))
    for column in ("misses", "fallbacks", "step p50", "step p99", "step max", "J_mpc/J_offline", "legs"):
        assert column in header
    assert (
        "H = 1 s, every 1 sample(s), perfect preview: fastest clean run" in text
        and "**a (lifted, mid)**" in text
    )


def test_mpc_grids_take_a_deadline(tmp_path: Path) -> None:
    from qpwash.runner.grid import load_grid

    scenario = SCENARIOS / "surge-ramp.toml"
    for value, expected in (("0.005", 0.005), ('"none"', math.inf)):
        grid = tmp_path / "g.toml"
        grid.write_text(
            f'kind = "mpc"\nscenarios = ["{scenario}"]\nsolvers = ["piqp:lifted"]\nhorizons_s = [1.0]\n'
            f"deadline_s = {value}\n"
        )
        job = load_grid(grid).jobs[0]
        assert job.deadline_s == expected and "|D=" in job.key  # type: ignore[union-attr]
    frame = pd.DataFrame([_mpc_row("x", [1.0])])
    assert "emitted_excess_rel" in frame.columns
