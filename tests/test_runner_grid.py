"""Grid files: bad grids give one-line errors, good grids the right jobs; the journal; Table 1 maths."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from qpwash.cli import main
from qpwash.forms import condensed_form
from qpwash.problem import build_problem
from qpwash.runner.grid import GridError, load_grid, scenario_at
from qpwash.runner.jobs import SolveJob, Table1Job, job_from_dict
from qpwash.runner.journal import Journal
from qpwash.runner.table1 import dense_F, dense_H, measure_table1

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "experiments" / "scenarios"
GOOD = f'scenarios = ["{SCEN / "pitch-surge.toml"}"]\nN = [100]\nsolvers = ["piqp:lifted"]\n'

BAD_GRIDS = [
    ("", "missing key 'scenarios'"),
    ("scenarios = [", "malformed TOML"),
    (GOOD + "repeat = 3\n", r"unknown key 'repeat' \(did you mean 'repeats'\?\)"),
    (GOOD + "durations_s = [4]\n", "has both 'durations_s' and 'N'; give at most one"),
    (GOOD.replace("N = [100]", "N = [1]"), r"N\[0\]: expected an integer >= 2, got 1"),
    (GOOD.replace("N = [100]", "N = [100.5]"), r"N\[0\]: expected an integer"),
    (GOOD.replace("N = [100]", "N = []"), "N: expected a non-empty list"),
    (GOOD.replace("N = [100]", "durations_s = [-4]"), r"durations_s\[0\]: expected a finite number > 0"),
    (GOOD.replace("N = [100]", "durations_s = [0.01]"), r"durations_s\[0\]: .*too short"),
    (
        GOOD.replace("piqp:lifted", "nosuch:lifted"),
        r"solvers\[0\]: unknown solver 'nosuch'.*installed solvers",
    ),
    (GOOD.replace("piqp:lifted", "piqp"), r"solvers\[0\]: expected 'SOLVER:FORM'"),
    (
        GOOD.replace("piqp:lifted", "daqp:lifted"),
        r"solvers\[0\]: solver 'daqp' does not take the 'lifted' form",
    ),
    (GOOD.replace("piqp:lifted", "piqp:flat"), r"solvers\[0\]: unknown form 'flat'"),
    (
        GOOD.replace('"piqp:lifted"', '"piqp:lifted", "piqp:lifted"'),
        r"solvers\[1\]: piqp:lifted is listed twice",
    ),
    (GOOD + 'accuracy = "ultra"\n', r"accuracy\[0\]: unknown accuracy profile 'ultra'"),
    (GOOD + "repeats = 0\n", "repeats: expected an integer >= 1, got 0"),
    (GOOD + 'repeats = "3"\n', "repeats: expected an integer, got str"),
    (GOOD + "time_limit_s = -1\n", "time_limit_s: expected a finite number > 0"),
    (GOOD + "memory_limit_gb = 0\n", "memory_limit_gb: expected a finite number > 0"),
    (GOOD + "grace_s = true\n", "grace_s: expected a number, got bool"),
    (GOOD + "threads = 0\n", "threads: expected an integer >= 1, got 0"),
    (GOOD.replace("pitch-surge.toml", "nope.toml"), r"scenarios\[0\]: .*nope.toml: scenario file not found"),
    ('kind = "tables"\n' + GOOD, "kind must be one of solvers, table1"),
    (GOOD + "[[runs]]\nsolver = []\n", r"runs\[0\]: unknown key 'solver'"),
    (GOOD + '[[excluded]]\nsolvers = ["highs:lifted"]\n', r"excluded\[0\]: needs 'solvers' and 'reason'"),
    ('kind = "table1"\nscenario = "x.toml"\n', "scenario: .*scenario file not found"),
    (
        f'kind = "table1"\nscenario = "{SCEN / "random-ride.toml"}"\n[methods.dense]\nN = [10]\n',
        r"methods.dense: unknown method 'dense'",
    ),
    (f'kind = "table1"\nscenario = "{SCEN / "random-ride.toml"}"\n', r"\[methods\] must be a table"),
]


@pytest.mark.parametrize(("text", "match"), BAD_GRIDS)
def test_bad_grid_is_a_one_line_error_naming_file_and_key(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(GridError, match=match) as info:
        load_grid(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message


@pytest.mark.parametrize(("text", "match"), BAD_GRIDS[:4])
def test_cli_bad_grid_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, match: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("qpwash: error: ")
    assert not out.exists()


def test_missing_grid_file(tmp_path: Path) -> None:
    with pytest.raises(GridError, match="grid file not found"):
        load_grid(tmp_path / "none.toml")


def test_csv_ride_gives_only_its_own_N(tmp_path: Path) -> None:
    t = np.arange(11) * 0.01
    (tmp_path / "ride.csv").write_text("t,theta_dot,a_x\n" + "".join(f"{x},0.1,0.2\n" for x in t))
    (tmp_path / "csv.toml").write_text('dt = 0.01\n[trajectory]\ncsv = "ride.csv"\n')
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["csv.toml"]\nN = [10]\nsolvers = ["piqp:lifted"]\n')
    assert [j.N for j in load_grid(grid).jobs] == [10]
    grid.write_text('scenarios = ["csv.toml"]\nN = [10, 20]\nsolvers = ["piqp:lifted"]\n')
    with pytest.raises(GridError, match="CSV ride with N = 10; it cannot give N = 20"):
        load_grid(grid)


def test_grid_expands_runs_blocks_paths_relative_to_the_grid(tmp_path: Path) -> None:
    sub = tmp_path / "exp"
    sub.mkdir()
    (sub / "s.toml").write_text((SCEN / "random-ride.toml").read_text())
    path = sub / "g.toml"
    path.write_text(
        'name = "demo"\nscenarios = ["s.toml"]\naccuracy = ["low", "high"]\nrepeats = 2\n'
        '[[runs]]\nsolvers = ["piqp:lifted", "daqp:condensed"]\ndurations_s = [1, 2]\n'
        '[[runs]]\nnote = "big"\nsolvers = ["clarabel:lifted"]\nN = [500]\nrepeats = 1\n'
        '[[excluded]]\nsolvers = ["highs:lifted"]\nreason = "too slow"\n'
    )
    grid = load_grid(path)
    assert grid.name == "demo" and grid.notes == ("big",) and grid.excluded[0].reason == "too slow"
    assert len(grid.jobs) == 2 * 2 * 2 * 2 + 2
    forms = {(j.solver, j.form) for j in grid.jobs if isinstance(j, SolveJob)}
    assert ("daqp", "condensed-dense") in forms  # 'condensed' resolved through the registry
    assert {j.N for j in grid.jobs} == {100, 200, 500}
    job = grid.jobs[0]
    assert job_from_dict(job.to_dict()) == job
    scenario = scenario_at(_ref(grid), 300)  # type: ignore[arg-type]
    assert scenario.N == 300 and scenario.ride.name == "random-0"


def _ref(grid: object) -> object:
    from qpwash.runner.grid import ScenarioRef

    job = grid.jobs[0]  # type: ignore[attr-defined]
    return ScenarioRef(job.scenario, job.scenario_path, job.scenario_text, job.dt, job.csv_N)


def test_builtin_ride_is_stretched_to_the_asked_N() -> None:
    grid_job = SolveJob(
        scenario="pitch-surge",
        scenario_path=str(SCEN / "pitch-surge.toml"),
        scenario_text=(SCEN / "pitch-surge.toml").read_text(),
        csv_N=None,
        dt=0.01,
        N=1000,
        repeat=0,
        time_limit_s=10,
        memory_limit_gb=1,
        grace_s=1,
        solver="piqp",
        form="lifted",
    )
    from qpwash.runner.child import scenario_at_job

    scenario = scenario_at_job(grid_job)
    assert scenario.N == 1000 and scenario.ride.name == "pitch-surge"
    assert scenario.ride.a_x[-1] == pytest.approx(1.0)  # the ramp holds at 1 m/s^2


def test_threads_reach_the_child_environment(tmp_path: Path) -> None:
    from qpwash.runner.sandbox import child_environment

    path = tmp_path / "t1.toml"
    path.write_text(
        f'kind = "table1"\nscenario = "{SCEN / "random-ride.toml"}"\nthreads = 1\n[methods.operator]\nN = [100]\n'
    )
    job = load_grid(path).jobs[0]
    env = child_environment(job)
    assert env["OPENBLAS_NUM_THREADS"] == env["OMP_NUM_THREADS"] == "1"
    assert env["MALLOC_MMAP_THRESHOLD_"] == "131072"
    plain = load_grid(_good(tmp_path)).jobs[0]
    assert plain.threads is None
    assert child_environment(plain).get("OMP_NUM_THREADS") == os.environ.get("OMP_NUM_THREADS")
    assert (
        child_environment(plain)["MALLOC_MMAP_THRESHOLD_"] == "131072"
    )  # every child: RSS without allocator caching


def _good(tmp_path: Path) -> Path:
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    return path


def test_journal_ignores_a_torn_line_and_repairs_it(tmp_path: Path) -> None:
    journal = Journal(tmp_path)
    journal.append({"key": "a", "rows": [{"x": 1}]})
    with open(journal.path, "ab") as fh:
        fh.write(b'{"key": "b", "ro')
    assert list(journal.records()) == ["a"]
    Journal(tmp_path).append({"key": "c", "rows": [{"x": float("nan")}]})
    assert list(Journal(tmp_path).records()) == ["a", "c"]
    assert journal.path.read_bytes().count(b"\n") == 2


def test_table1_dense_matrices_are_the_condensed_forms(small_problem: object) -> None:
    problem = small_problem
    qp = condensed_form(problem, dense=True)  # type: ignore[arg-type]
    h = problem.model.markov_parameters(problem.n)  # type: ignore[attr-defined]
    np.testing.assert_allclose(dense_H(problem, h), qp.H, rtol=1e-12, atol=1e-12)  # type: ignore[arg-type]
    np.testing.assert_array_equal(dense_F(problem), qp.F.toarray())  # type: ignore[arg-type]


@pytest.fixture
def small_problem() -> object:
    from tests.conftest import make_scenario

    return build_problem(make_scenario(trajectory={"duration": 0.5}))


@pytest.mark.parametrize("method", ["condensed-dense", "operator"])
def test_table1_measures_every_step(method: str) -> None:
    from tests.conftest import make_scenario

    scenario = make_scenario(trajectory={"duration": 1.0})
    job = Table1Job(
        scenario="s",
        scenario_path="-",
        scenario_text="",
        csv_N=None,
        dt=0.01,
        N=scenario.N,
        repeat=0,
        time_limit_s=10,
        memory_limit_gb=1,
        grace_s=1,
        method=method,
        min_time_s=0.01,
    )
    rows = measure_table1(job, scenario)
    assert [r["step"] for r in rows] == ["prestep", "H_product", "F_product"]
    for row in rows:
        assert row["status"] == "ok" and row["time_s"] > 0 and row["calls"] >= 1
        assert row["memory_mb"] >= 0 and row["storage_mb"] >= 0
    n = scenario.N + 1
    if method == "condensed-dense":
        assert rows[1]["storage_mb"] == pytest.approx((2 * n) ** 2 * 8 / 2**20)
        assert rows[2]["storage_mb"] == pytest.approx(20 * n * n * 8 / 2**20)
    else:
        assert rows[2]["storage_mb"] == 0.0
