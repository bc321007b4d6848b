"""The experiment runner end to end: isolation and limits, resume, Dask."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest
from qpwash.solvers import all_backends

from qpwash.cli import main
from qpwash.runner.execute import run_grid
from qpwash.runner.grid import load_grid
from qpwash.runner.journal import Journal

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "experiments" / "scenarios" / "pitch-surge.toml"


@pytest.fixture
def fakes(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Misbehaving backends visible to this process and to every child it starts."""
    monkeypatch.setenv("QPWASH_PLUGINS", "tests.runner_fakes")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    before = set(all_backends())
    yield
    for name in set(all_backends()) - before:
        del all_backends()[name]


def write_grid(tmp_path: Path, body: str, name: str = "grid.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'scenarios = ["{SCENARIO}"]\n' + body)
    return path


def table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "results.parquet")


def test_failing_backends_are_recorded_and_the_grid_goes_on(tmp_path: Path, fakes: None) -> None:
    grid = load_grid(
        write_grid(
            tmp_path,
            'N = [60]\nsolvers = ["fake-raise:lifted", "fake-sleep:lifted", "fake-hog:lifted", '
            '"fake-crash:lifted", "piqp:lifted"]\naccuracy = "mid"\n'
            # 0.3 GB: on this VM touching fresh pages runs at about 200 MB/s, so the hog must hit
            # its limit well inside the 3 s time limit.
            "time_limit_s = 3\ngrace_s = 1\nmemory_limit_gb = 0.3\n",
        )
    )
    t0 = time.perf_counter()
    summary = run_grid(grid, tmp_path / "out", jobs=2, progress=False)
    elapsed = time.perf_counter() - t0
    assert summary.ran == 5 and summary.lost == 0
    rows = table(tmp_path / "out").set_index("solver")
    assert len(rows) == 5

    raised = rows.loc["fake-raise"]
    assert (raised.status, raised.runner_event) == ("error", "")
    assert "deliberate failure" in raised.message and raised.native_status == "exception"

    slept = rows.loc["fake-sleep"]
    assert (slept.status, slept.runner_event) == ("time_limit", "timeout")
    assert 4.0 <= slept.wall_time_s < 30.0  # killed at time limit + grace (it sleeps 3600 s; slack for load)

    hog = rows.loc["fake-hog"]
    assert (hog.status, hog.runner_event) == ("error", "memory_limit")
    assert "MemoryError" in hog.message
    assert hog.peak_rss_mb - hog.baseline_rss_mb < 500  # stopped near 0.3 GB, far below 6 GB

    crash = rows.loc["fake-crash"]
    assert (crash.status, crash.runner_event) == ("error", "crash")
    assert "SIGABRT" in crash.message

    good = rows.loc["piqp"]
    assert good.status == "optimal" and bool(good.success)
    assert good.cost_rel_gap == 0.0 and good.cost > 0
    assert not rows.drop(index="piqp")["success"].any()
    assert elapsed < 60
    # every row carries where and how it was measured
    for column in ("cpu", "versions", "git_revision", "started_at", "solver_version", "peak_rss_mb"):
        assert rows[column].notna().all(), column


def test_a_kill_loses_only_the_runs_in_flight_and_a_rerun_resumes(tmp_path: Path, fakes: None) -> None:
    grid_path = write_grid(
        tmp_path,
        "N = [60]\nrepeats = 3\ntime_limit_s = 4\ngrace_s = 0.5\n"
        '[[runs]]\nsolvers = ["piqp:lifted"]\n[[runs]]\nsolvers = ["fake-sleep:lifted"]\nrepeats = 1\n',
    )
    out = tmp_path / "out"
    (tmp_path / "tmp").mkdir()
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}  # the killed run's job folder stays in here
    proc = subprocess.Popen(
        [sys.executable, "-m", "qpwash.cli", "run", str(grid_path), "--out", str(out), "--no-progress"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    journal = out / "journal.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if journal.exists() and journal.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.05)
    assert journal.read_bytes().count(b"\n") == 3  # the piqp runs; fake-sleep is in flight
    import psutil

    children = psutil.Process(proc.pid).children(recursive=True)
    assert len(children) == 1
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # the run in flight lives in its own session; it notices that its runner is gone and exits
    _, alive = psutil.wait_procs(children, timeout=30)  # it polls every 0.5 s; slack for a loaded machine
    assert not alive
    assert not (out / "results.csv").exists()  # killed before the table was written
    with open(journal, "ab") as fh:  # as if the kill had torn a line
        fh.write(b'{"key": "pitch-surge|N=60|fake-sleep|lifted|mid|0", "rows": [{"sta')

    summary = run_grid(load_grid(grid_path), out, progress=False)
    assert (summary.skipped, summary.ran) == (3, 1)
    rows = table(out)
    assert len(rows) == 4 and rows[["solver", "repeat"]].drop_duplicates().shape[0] == 4
    assert sorted(rows["status"]) == ["optimal", "optimal", "optimal", "time_limit"]
    lines = journal.read_bytes().split(b"\n")
    assert lines[-1] == b"" and all(json.loads(line) for line in lines[:-1])  # torn line cut off
    assert len(Journal(out).records()) == 4

    again = run_grid(load_grid(grid_path), out, progress=False)
    assert (again.skipped, again.ran) == (4, 0)


def test_sigterm_kills_the_runs_in_flight_and_writes_the_table(tmp_path: Path, fakes: None) -> None:
    import psutil

    grid_path = write_grid(tmp_path, 'N = [60]\nsolvers = ["fake-sleep:lifted"]\ntime_limit_s = 60\n')
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "qpwash.cli", "run", str(grid_path), "--out", str(out), "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 30
    children: list[psutil.Process] = []
    while time.monotonic() < deadline and not children:
        children = psutil.Process(proc.pid).children()
        time.sleep(0.05)
    assert children
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 130
    assert proc.stderr is not None and "interrupted" in proc.stderr.read().decode()
    _, alive = psutil.wait_procs(children, timeout=30)  # it polls every 0.5 s; slack for a loaded machine
    assert not alive
    assert not (out / "journal.jsonl").exists()  # nothing finished, nothing recorded


def test_dask_path_gives_the_same_table_limits_and_resume(tmp_path: Path, fakes: None) -> None:
    distributed = pytest.importorskip("distributed")
    grid = load_grid(
        write_grid(
            tmp_path,
            'N = [60]\nsolvers = ["piqp:lifted", "fake-raise:lifted", "fake-sleep:lifted"]\n'
            "time_limit_s = 2\ngrace_s = 0.5\n",
        )
    )
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None
    ) as cluster:
        summary = run_grid(grid, tmp_path / "out", dask=cluster.scheduler_address, progress=False)
        assert (summary.ran, summary.lost) == (3, 0)
        rows = table(tmp_path / "out").set_index("solver")
        assert rows.loc["piqp", "status"] == "optimal" and bool(rows.loc["piqp", "success"])
        assert rows.loc["fake-raise", "status"] == "error"
        assert rows.loc["fake-sleep", "runner_event"] == "timeout"
        assert rows["executor"].str.startswith("dask tcp://").all()
        again = run_grid(grid, tmp_path / "out", dask=cluster.scheduler_address, progress=False)
        assert (again.skipped, again.ran) == (3, 0)
    local = run_grid(grid, tmp_path / "local", progress=False)
    assert local.ran == 3
    local_rows = table(tmp_path / "local")
    dask_rows = table(tmp_path / "out")
    assert list(local_rows.columns) == list(dask_rows.columns)
    assert list(local_rows["status"]) == list(dask_rows["status"])
    assert local_rows["cost"].equals(dask_rows["cost"])


def test_cli_run_report_and_dask_address_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import qpwash.runner.execute as execute

    monkeypatch.setattr(execute, "CONNECT_TIMEOUT_S", 2.0)
    grid = write_grid(tmp_path, 'N = [60, 120]\nsolvers = ["piqp:lifted"]\n')
    out = tmp_path / "out"
    assert main(["run", str(grid), "--out", str(out), "--no-progress"]) == 0
    assert "2 run(s)" in capsys.readouterr().out
    assert main(["run", str(grid), "--out", str(out), "--no-progress"]) == 0
    assert "0 run(s)" in capsys.readouterr().out
    assert main(["run", str(grid), "--out", str(out), "--no-progress", "--rerun", "piqp:lifted"]) == 0
    assert "2 run(s)" in capsys.readouterr().out
    assert (out / "journal.jsonl").read_bytes().count(b"\n") == 4 and len(Journal(out).records()) == 2
    assert main(["run", str(grid), "--out", str(out), "--rerun", "daqp"]) == 2
    assert "--rerun 'daqp': the grid has no such backend" in capsys.readouterr().err
    assert main(["report", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "piqp (lifted)" in text and (out / "scaling_mid.png").stat().st_size > 1000
    code = main(
        ["run", str(grid), "--out", str(tmp_path / "o2"), "--dask", "tcp://127.0.0.1:9", "--no-progress"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cannot connect to the Dask scheduler" in err[0]
