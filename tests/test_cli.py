"""``qpwash solve`` end to end, and every kind of bad input as a table."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qpwash.cli import main
from qpwash.trajectory import CSV_COLUMNS

GOOD = """dt = 0.01
[trajectory]
builtin = "doublet-pitch"
duration = 4.0
[vestibular]
preset = "telban-cardullo"
[simulator]
preset = "eclipse-ii"
[weights]
Q = [1.0, 1.0]
R = [1e-4, 1e-4]
"""


def run(tmp_path: Path, text: str, *extra: str, csv: str | None = None):
    scenario = tmp_path / "s.toml"
    scenario.write_text(text)
    if csv is not None:
        (tmp_path / "ride.csv").write_text(csv)
    out = tmp_path / "out" / "run.csv"
    args = ["solve", str(scenario), "--solver", "piqp", "-o", str(out), *extra]
    return main(args), out


def test_solve_writes_csv_and_json(tmp_path, capsys) -> None:
    code, out = run(tmp_path, GOOD, "--accuracy", "high")
    assert code == 0
    frame = pd.read_csv(out)
    assert list(frame.columns) == list(CSV_COLUMNS)
    assert len(frame) == 401
    summary = json.loads(out.with_suffix(".json").read_text())
    for key in (
        "N",
        "dt",
        "solver",
        "form",
        "status",
        "cost",
        "violation",
        "build_time_s",
        "solve_time_s",
        "iterations",
        "peak_rss_mb",
    ):
        assert key in summary
    assert summary["N"] == 400 and summary["solver"] == "piqp" and summary["form"] == "lifted"
    assert summary["cost"] == pytest.approx(218.567, rel=1e-5)
    assert set(summary["violation"]) == {"theta_dot", "a_x", "theta", "v", "d"}
    assert all(v >= 0 for v in summary["violation"].values())
    # The CSV is self-consistent: recompute J from its sensed columns.
    e_q = frame.q_hat_s - frame.q_hat_a
    e_a = frame.a_hat_s - frame.a_hat_a
    J = np.sum(e_q**2 + e_a**2) + 1e-4 * np.sum(frame.theta_dot_s**2 + frame.a_x_s**2)
    assert J == pytest.approx(summary["cost"], rel=1e-9)
    assert "J = 218.5" in capsys.readouterr().out


def test_condensed_form_through_cli(tmp_path) -> None:
    # "condensed" picks the backend's sparse variant when it has one.
    code, out = run(tmp_path, GOOD, "--form", "condensed", "--accuracy", "high")
    assert code == 0
    assert json.loads(out.with_suffix(".json").read_text())["form"] == "condensed-sparse"
    code, out = run(tmp_path, GOOD, "--form", "condensed-dense", "--accuracy", "high")
    summary = json.loads(out.with_suffix(".json").read_text())
    assert code == 0 and summary["form"] == "condensed-dense"
    assert summary["cost"] == pytest.approx(218.567, rel=1e-5)


def replace(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


CSV_OK = "t,theta_dot,a_x\n0,0,0\n0.01,0,0.1\n0.02,0,0.2\n0.03,0,0.1\n"
BAD = {
    "malformed TOML": (GOOD + "[weights\n", None, (), r"malformed TOML"),
    "unknown key": (replace("dt = 0.01", "dt = 0.01\ndtt = 3"), None, (), r"unknown key 'dtt'"),
    "unknown section key": (
        replace("duration = 4.0", "duraton = 4.0"),
        None,
        (),
        r"unknown key \[trajectory\] 'duraton' \(did you mean 'duration'\?\)",
    ),
    "unknown vestibular preset": (
        replace('"telban-cardullo"', '"telban"'),
        None,
        (),
        r"unknown vestibular preset 'telban' \(did you mean 'telban-cardullo'\?\)",
    ),
    "unknown simulator preset": (
        replace('"eclipse-ii"', '"eclipse-2"'),
        None,
        (),
        r"unknown simulator preset 'eclipse-2' \(did you mean 'eclipse-ii'\?\)",
    ),
    "unknown builtin": (replace('"doublet-pitch"', '"doublet"'), None, (), r"unknown builtin ride 'doublet'"),
    "wrong type": (replace("dt = 0.01", 'dt = "fast"'), None, (), r"dt: expected a number, got str"),
    "wrong type weights": (replace("Q = [1.0, 1.0]", "Q = 1.0"), None, (), r"\[weights\] Q: expected a list"),
    "dt zero": (replace("dt = 0.01", "dt = 0.0"), None, (), r"dt must be > 0"),
    "dt negative": (replace("dt = 0.01", "dt = -0.01"), None, (), r"dt must be > 0"),
    "dt nan": (replace("dt = 0.01", "dt = nan"), None, (), r"dt: expected a finite number"),
    "dt inf": (replace("dt = 0.01", "dt = inf"), None, (), r"dt: expected a finite number"),
    "duration too short": (replace("duration = 4.0", "duration = 0.01"), None, (), r"too short"),
    "negative limit": (
        replace('preset = "eclipse-ii"', 'preset = "eclipse-ii"\nd_max = -1.0'),
        None,
        (),
        r"\[simulator\].*'d_max' must be > 0",
    ),
    "zero limit": (
        replace('preset = "eclipse-ii"', 'preset = "eclipse-ii"\nv_max = 0'),
        None,
        (),
        r"'v_max' must be > 0",
    ),
    "negative weight": (replace("R = [1e-4, 1e-4]", "R = [1e-4, -1.0]"), None, (), r"weights must be >= 0"),
    "csv missing column": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "ride.csv"'),
        "t,theta_dot\n0,0\n0.01,0\n0.02,0\n",
        (),
        r"ride.csv: missing column 'a_x'",
    ),
    "csv non-monotonic": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "ride.csv"'),
        "t,theta_dot,a_x\n0,0,0\n0.01,0,0\n0.005,0,0\n",
        (),
        r"ride.csv:4: t is not increasing",
    ),
    "csv non-uniform": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "ride.csv"'),
        "t,theta_dot,a_x\n0,0,0\n0.01,0,0\n0.025,0,0\n0.03,0,0\n",
        (),
        r"ride.csv:4: t is not uniform",
    ),
    "csv step differs": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "ride.csv"'),
        "t,theta_dot,a_x\n0,0,0\n0.02,0,0\n0.04,0,0\n",
        (),
        r"step of t is 0.02 s",
    ),
    "csv nan sample": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "ride.csv"'),
        "t,theta_dot,a_x\n0,0,0\n0.01,NaN,0\n0.02,0,0\n",
        (),
        r"ride.csv:3: column 'theta_dot'",
    ),
    "csv inf sample": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "ride.csv"'),
        "t,theta_dot,a_x\n0,0,0\n0.01,0,-inf\n0.02,0,0\n",
        (),
        r"ride.csv:3: column 'a_x'",
    ),
    "csv missing file": (
        replace('builtin = "doublet-pitch"\nduration = 4.0', 'csv = "nope.csv"'),
        None,
        (),
        r"nope.csv: ride file not found",
    ),
    "csv and builtin": (
        replace('builtin = "doublet-pitch"', 'builtin = "doublet-pitch"\ncsv = "ride.csv"'),
        CSV_OK,
        (),
        r"exactly one of 'builtin' or 'csv'",
    ),
    "unknown solver": (
        GOOD,
        None,
        ("--solver", "piqq"),
        r"unknown solver 'piqq' \(did you mean 'piqp'\?\); installed solvers: ",
    ),
    "unknown form": (GOOD, None, ("--form", "sparse"), r"unknown form 'sparse'"),
    "form not accepted": (
        GOOD,
        None,
        ("--solver", "daqp", "--form", "lifted"),
        r"'daqp' does not take the 'lifted' form",
    ),
    "unknown accuracy": (GOOD, None, ("--accuracy", "ultra"), r"unknown accuracy profile 'ultra'"),
    "bad output suffix": (GOOD, None, ("-o", "x.txt"), r"must end in .csv"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, case: str) -> None:
    text, csv, extra, match = BAD[case]
    code, out = run(tmp_path, text, *extra, csv=csv)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("qpwash: error: ")
    assert "Traceback" not in err
    import re

    assert re.search(match, lines[0]), lines[0]
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_missing_and_unreadable_scenario(tmp_path, capsys) -> None:
    out = tmp_path / "o.csv"
    assert main(["solve", str(tmp_path / "none.toml"), "--solver", "piqp", "-o", str(out)]) == 2
    assert "scenario file not found" in capsys.readouterr().err
    d = tmp_path / "dir.toml"
    d.mkdir()
    assert main(["solve", str(d), "--solver", "piqp", "-o", str(out)]) == 2
    assert "cannot read scenario file" in capsys.readouterr().err
    assert not out.exists()


def test_argparse_errors_are_one_line_exit_2() -> None:
    proc = subprocess.run([sys.executable, "-m", "qpwash.cli", "solve"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "required" in proc.stderr


def test_help_explains_commands() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "qpwash.cli", "solve", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0
    for word in ("--solver", "--form", "--accuracy", "OUT.json", "q_hat_a"):
        assert word in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "qpwash.cli", "--help"], capture_output=True, text=True)
    assert "solve" in proc.stdout and "solvers" in proc.stdout


HEXAPOD = """dof = 6
dt = 0.02
[trajectory]
builtin = "random6"
duration = 2.0
seed = 2
rate_rms = 0.4
acc_rms = 1.0
[vestibular]
preset = "reid-nahon"
[simulator]
preset = "eclipse-ii"
phi_max = 0.1
theta_max = 0.1
psi_max = 0.1
[simulator.hexapod]
preset = "generic"
l_min = 0.285
l_max = 0.31
relinearise = 6
"""


def test_solve_reports_the_exact_legs_of_a_hexapod(tmp_path, capsys) -> None:
    code, out = run(tmp_path, HEXAPOD)
    assert code == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["legs"]["worst"] <= 1e-6 and summary["sqp_iterations"] >= 1
    assert summary["sqp_stop"] == "step test" and summary["trust_active"] is False
    assert summary["trust_samples"] == 0 and summary["trust_region_m"] is None  # no region was needed
    kkt = summary["kkt_exact"]
    assert kkt["stationarity_rel"] <= 1e-5 and summary["qp_minimised"] and "curvature" in summary
    line = [text for text in capsys.readouterr().out.splitlines() if text.startswith("exact legs:")]
    assert len(line) == 1 and f"after {summary['sqp_iterations']} re-solve(s)" in line[0], line
    assert "stop: step test" in line[0] and f"stationarity {kkt['stationarity_rel']:.1e} relative" in line[0]


def test_solvers_lists_backends(capsys) -> None:
    assert main(["solvers"]) == 0
    out = capsys.readouterr().out
    for name in ("piqp", "clarabel", "osqp", "daqp", "piqp_multistage"):
        assert name in out
