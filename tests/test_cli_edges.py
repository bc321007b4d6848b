"""The rough edges of issue 10: default forms, the watchdog, pipes, output paths, exit statuses, JSON."""

from __future__ import annotations

import json
import math
import os
import re
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from qpwash.solvers import (
    AccuracyProfile,
    Backend,
    BackendResult,
    Status,
    all_backends,
    get_backend,
    installed_backends,
    preferred_form,
    resolve_form,
)

from qpwash import watchdog
from qpwash.cli import EXIT_PIPE, _clean, json_text, main, write_atomic
from qpwash.errors import InputError
from qpwash.runner.grid import load_grid

from .conftest import make_scenario
from .runner_fakes import backends as fake_backends

ROOT = Path(__file__).resolve().parents[1]
SHORT = """dt = 0.01
[trajectory]
builtin = "surge-ramp"
duration = 1.0
[vestibular]
preset = "telban-cardullo"
[simulator]
preset = "eclipse-ii"
[weights]
Q = [1.0, 1.0]
R = [1e-4, 1e-4]
"""


def _at_rest(form: Any, profile: AccuracyProfile) -> BackendResult:
    """A feasible but far from optimal answer (the simulator at rest), reported as max_iter."""
    return BackendResult(x=np.zeros(form.n_var), status=Status.MAX_ITER, native_status="fake: max iter")


def _raise(form: Any, profile: AccuracyProfile) -> BackendResult:
    raise RuntimeError("deliberate failure")


def _abort(form: Any, profile: AccuracyProfile) -> BackendResult:
    """Abort (SIGABRT) as a crashing native backend would; quietly: no faulthandler dump in the child."""
    import faulthandler

    faulthandler.disable()
    os.abort()


def _fake(name: str, solve: Any) -> Backend:
    return Backend(name, "test", ("condensed-dense",), True, "0", "(test only)", solve, "test backend")


@pytest.fixture
def fakes(monkeypatch) -> None:
    """The misbehaving backends, in the registry for this test only (forked children inherit it)."""
    registry = all_backends()
    for backend in [
        *fake_backends(),
        _fake("fake-rest", _at_rest),
        _fake("fake-raise-dense", _raise),
        _fake("fake-abort", _abort),
    ]:
        monkeypatch.setitem(registry, backend.name, backend)


@pytest.fixture
def scenario_file(tmp_path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return path


def _solve(scenario: Path, out: Path, *extra: str) -> int:
    return main(["solve", str(scenario), "-o", str(out), *extra])


# ------------------------------------------------------------ 1. preferred form
def test_preferred_form_is_lifted_then_operator_then_condensed() -> None:
    assert preferred_form(get_backend("piqp")) == "lifted"
    assert preferred_form(get_backend("fftcg")) == "operator"
    assert preferred_form(get_backend("daqp")) == "condensed"
    assert preferred_form(get_backend("quadprog")) == "condensed"
    for name in installed_backends():  # every backend accepts its preferred form
        backend = get_backend(name)
        resolve_form(backend, preferred_form(backend))


def test_solve_without_form_uses_the_preferred_form(tmp_path, scenario_file, capsys) -> None:
    out = tmp_path / "daqp.csv"
    assert _solve(scenario_file, out, "--solver", "daqp", "--accuracy", "high") == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["form"] == "condensed-dense" and summary["status"] == "optimal"
    out = tmp_path / "piqp.csv"
    assert _solve(scenario_file, out, "--solver", "piqp", "--accuracy", "high") == 0
    assert json.loads(out.with_suffix(".json").read_text())["form"] == "lifted"


# ------------------------------------------------------------ 2. watchdog
def test_watchdog_kills_a_backend_past_the_time_limit(fakes) -> None:
    scenario = make_scenario(trajectory={"duration": 1.0})
    outcome = watchdog.solve_with_watchdog(
        scenario, "fake-sleep", "lifted", "mid", time_limit_s=0.5, grace_s=0.5
    )
    assert outcome.status is Status.TIME_LIMIT and outcome.native_status == "watchdog"
    assert outcome.trajectory is None and outcome.N == 100
    seconds = float(re.search(r"killed by the watchdog after ([\d.]+) s", outcome.message).group(1))
    assert 1.0 <= seconds < 10.0


def test_watchdog_names_the_signal_of_a_crashed_child(fakes) -> None:
    scenario = make_scenario(trajectory={"duration": 1.0})
    outcome = watchdog.solve_with_watchdog(scenario, "fake-abort", "condensed", "mid", time_limit_s=60)
    assert outcome.status is Status.ERROR and outcome.trajectory is None
    assert "SIGABRT" in outcome.message


def test_watchdog_returns_the_childs_outcome_and_its_own_peak_rss() -> None:
    scenario = make_scenario(trajectory={"duration": 1.0})
    block = np.ones(40_000_000)  # 305 MiB, touched: the parent's peak RSS, gone before the fork
    block.fill(2.0)
    del block
    from qpwash._util import peak_rss_mb

    parent_peak = peak_rss_mb()
    outcome = watchdog.solve_with_watchdog(scenario, "piqp", "lifted", "high", time_limit_s=60)
    assert outcome.status is Status.OPTIMAL and outcome.trajectory is not None
    from qpwash.pipeline import solve

    assert outcome.trajectory.cost == pytest.approx(solve(scenario, "piqp", "lifted", "high").trajectory.cost)
    assert outcome.peak_rss_mb < parent_peak - 200


def test_watchdog_raises_what_solve_raised_in_the_child(monkeypatch) -> None:
    def broken(*args: Any, **kwargs: Any) -> Any:
        raise InputError("raised in the child")

    monkeypatch.setattr(watchdog, "solve", broken)
    with pytest.raises(InputError, match="raised in the child"):
        watchdog.solve_with_watchdog(make_scenario(), "piqp", "lifted", "mid", time_limit_s=60)


def test_solve_cli_honours_the_time_limit_of_every_backend(
    tmp_path, scenario_file, fakes, monkeypatch, capsys
) -> None:
    monkeypatch.setattr(watchdog, "DEFAULT_GRACE_S", 0.5)
    out = tmp_path / "sleep.csv"
    assert _solve(scenario_file, out, "--solver", "fake-sleep", "--time-limit", "0.5") == 1
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["status"] == "time_limit" and summary["native_status"] == "watchdog"
    assert "killed by the watchdog" in summary["message"]
    assert not out.exists()
    assert "no solution" in capsys.readouterr().err


def test_compare_cli_honours_the_time_limit(tmp_path, scenario_file, fakes, monkeypatch, capsys) -> None:
    monkeypatch.setattr(watchdog, "DEFAULT_GRACE_S", 0.5)
    out = tmp_path / "cmp"
    argv = ["compare", str(scenario_file), "-o", str(out), "--solver", "fake-sleep", "--time-limit", "0.5"]
    assert main(argv) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["qp_status"] == "time_limit" and summary["ratios_valid"] is False
    assert "killed by the watchdog" in summary["methods"]["qp"]["message"]
    assert summary["ratios"] == {"J_lqr/J_qp": None, "J_classical/J_qp": None}
    assert "returned no solution (watchdog)" in capsys.readouterr().err


# ------------------------------------------------------------ 3. pipes and output paths
@pytest.mark.parametrize(
    "argv",
    [
        ["solvers", "--markdown"],
        ["solvers"],
        ["recommend", "--N", "30000", "--results", str(ROOT / "results" / "solvers")],
    ],
)
def test_closed_stdout_exits_141_quietly(argv: list[str]) -> None:
    read_end, write_end = os.pipe()
    os.close(read_end)  # closed before anything is printed: every write is EPIPE
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "qpwash.cli", *argv], stdout=write_end, stderr=subprocess.PIPE, text=True
        )
    finally:
        os.close(write_end)
    assert proc.returncode == EXIT_PIPE == 141
    assert proc.stderr == ""


@pytest.mark.parametrize("output", ["/proc/x.csv", "{tmp}/file.txt/x.csv"])
def test_unwritable_output_is_one_line_exit_2(tmp_path, scenario_file, capsys, output: str) -> None:
    (tmp_path / "file.txt").write_text("a file, not a folder")
    out = Path(output.format(tmp=tmp_path))
    assert _solve(scenario_file, out, "--solver", "piqp") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("qpwash: error: -o/--output: ")
    assert re.search(r"cannot (write in|create) folder|is not a directory", err[0])
    assert not out.exists()


def test_missing_output_folder_is_created_and_said(tmp_path, scenario_file, capsys) -> None:
    out = tmp_path / "new" / "deeper" / "run.csv"
    assert _solve(scenario_file, out, "--solver", "piqp") == 0
    assert out.exists() and out.with_suffix(".json").exists()
    assert f"(created folder {out.parent}{os.sep})" in capsys.readouterr().out
    assert _solve(scenario_file, out, "--solver", "piqp") == 0
    assert "created folder" not in capsys.readouterr().out
    # Bad input creates nothing, not even the folder.
    out = tmp_path / "never" / "run.csv"
    assert _solve(scenario_file, out, "--solver", "piqp", "--accuracy", "ultra") == 2
    assert not out.parent.exists()


# ------------------------------------------------------------ 4. exit status when not optimal
def test_solve_exits_1_when_not_optimal_and_still_writes(tmp_path, scenario_file, fakes, capsys) -> None:
    out = tmp_path / "rest.csv"
    assert _solve(scenario_file, out, "--solver", "fake-rest") == 1
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["status"] == "max_iter" and summary["cost"] > 0
    assert len(pd.read_csv(out)) == summary["N"] + 1
    captured = capsys.readouterr()
    assert "wrote" in captured.out and "nan" not in captured.out
    assert "not optimal" in captured.err and len(captured.err.strip().splitlines()) == 1


def test_solve_help_documents_the_exit_statuses() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "qpwash.cli", "solve", "--help"], capture_output=True, text=True
    )
    text = " ".join(proc.stdout.split())
    assert "Exit status: 0 when the judged status is optimal; 1 when it is not" in text
    assert "2 for bad input" in text
    assert f"{watchdog.DEFAULT_GRACE_S:g} s after the limit" in text
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "exit status 1" in readme and "preferred form" in readme


# ------------------------------------------------------------ 5. file modes
def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def umask_022() -> Any:
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_write_atomic_follows_the_umask(tmp_path, umask_022) -> None:
    path = tmp_path / "a.txt"
    write_atomic(path, lambda tmp: tmp.write_text("x"))
    assert _mode(path) == 0o644
    os.umask(0o077)
    write_atomic(tmp_path / "b.txt", lambda tmp: tmp.write_text("x"))
    assert _mode(tmp_path / "b.txt") == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]  # no temporary left


def test_solve_outputs_are_readable_by_others(tmp_path, scenario_file, umask_022) -> None:
    out = tmp_path / "run.csv"
    assert _solve(scenario_file, out, "--solver", "piqp") == 0
    assert _mode(out) == 0o644 and _mode(out.with_suffix(".json")) == 0o644


# ------------------------------------------------------------ 6. qpwash solvers
def test_solvers_table_has_a_header_and_an_installed_column(capsys) -> None:
    assert main(["solvers"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["backend", "family", "installed", "forms", "version"]
    rows = {line.split()[0]: line.split() for line in lines[1:]}
    assert set(rows) == set(all_backends())
    for name, backend in all_backends().items():
        assert rows[name][2] == ("yes" if backend.installed else "no")
    assert main(["solvers", "--markdown"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[:3] == ["backend", "family", "installed"]
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == len(header) and cells[2] in ("yes", "no")


# ------------------------------------------------------------ 7. JSON
def test_clean_writes_missing_and_infinite_numbers_as_null() -> None:
    data = {
        "nan": math.nan,
        "inf": math.inf,
        "list": [1.0, -math.inf],
        "np": np.float32("nan"),
        "array": np.array([1.0, np.nan]),
        "ok": 2.5,
    }
    assert _clean(data) == {
        "nan": None,
        "inf": None,
        "list": [1.0, None],
        "np": None,
        "array": [1.0, None],
        "ok": 2.5,
    }
    assert json.loads(json_text(data))["array"] == [1.0, None]


def test_failed_solve_json_has_null_not_nan(tmp_path, scenario_file, fakes) -> None:
    out = tmp_path / "raise.csv"
    assert _solve(scenario_file, out, "--solver", "fake-raise-dense") == 1
    text = out.with_suffix(".json").read_text()
    summary = json.loads(text)
    assert summary["status"] == "error" and summary["setup_time_s"] is None
    assert summary["solve_time_s"] is None
    assert not re.search(r"\bnan\b|NaN|Infinity", text, re.IGNORECASE)


# ------------------------------------------------------------ 8. compare marks invalid ratios
def test_compare_marks_ratios_of_a_qp_run_that_is_not_optimal(tmp_path, scenario_file, fakes, capsys) -> None:
    out = tmp_path / "cmp"
    # Exit status 1, as qpwash solve gives for a run that is not optimal (issue 20); outputs written.
    assert main(["compare", str(scenario_file), "-o", str(out), "--solver", "fake-rest"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["qp_status"] == "max_iter" and summary["ratios_valid"] is False
    assert summary["limits"]["theta_max"] is None  # unbounded: null, not "inf"
    captured = capsys.readouterr()
    assert re.search(r"J_lqr/J_qp = [\d.]+\*, J_classical/J_qp = [\d.]+\*", captured.out)
    assert "* the QP run (fake-rest, condensed-dense, high) is max_iter, not optimal" in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("qpwash: warning: the QP run is max_iter")
    # An optimal QP run (daqp in its preferred, condensed form): no mark, no warning.
    assert main(["compare", str(scenario_file), "-o", str(out), "--solver", "daqp"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["qp_status"] == "optimal" and summary["ratios_valid"] is True
    assert summary["methods"]["qp"]["form"] == "condensed-dense"
    captured = capsys.readouterr()
    assert "*" not in captured.out and captured.err == ""


# ------------------------------------------------------------ 9. grids without sizes
def test_grid_without_sizes_runs_each_scenario_as_written(tmp_path, scenario_file, umask_022) -> None:
    odd = tmp_path / "odd.toml"  # 1.234 s: N = round(1.234 / 0.01) = 123
    odd.write_text(SHORT.replace("duration = 1.0", "duration = 1.234").replace("surge-ramp", "pitch-surge"))
    grid = tmp_path / "grid.toml"
    grid.write_text(f'scenarios = ["{scenario_file.name}", "{odd.name}"]\nsolvers = ["piqp:lifted"]\n')
    jobs = load_grid(grid).jobs
    assert sorted((j.scenario, j.N) for j in jobs) == [("odd", 123), ("short", 100)]
    # The run itself, and its files readable by others.
    out = tmp_path / "results"
    assert main(["run", str(grid), "--out", str(out), "--no-progress"]) == 0
    table = pd.read_csv(out / "results.csv")
    assert sorted(zip(table.scenario, table.N, strict=True)) == [("odd", 123), ("short", 100)]
    for name in ("results.csv", "results.parquet", "grid.json", "journal.jsonl"):
        assert _mode(out / name) == 0o644, name
