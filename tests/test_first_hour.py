"""A newcomer's first hour (issue 20): every rough edge they met, each a test that failed before the fix."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qpwash._util import did_you_mean
from qpwash.cli import main
from qpwash.pipeline import solve
from qpwash.scenario import load_scenario

from .conftest import make_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "experiments" / "scenarios"
SHORT = """dt = 0.01
[trajectory]
builtin = "doublet-pitch"
duration = 2.0
[vestibular]
preset = "telban-cardullo"
[simulator]
preset = "eclipse-ii"
"""


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(SHORT)
    return path


def grid_file(tmp_path: Path, scenario: Path, name: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\nscenarios = ["{scenario}"]\nsolvers = ["piqp:lifted"]\nN = [40]\n')
    return path


def one_line_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("qpwash: error:") and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _no_probe(*args: object, **kwargs: object) -> None:
    raise PermissionError(13, "Permission denied")


# ---------------------------------------------------------------- output paths: one line, exit 2
def test_run_out_below_a_file(
    tmp_path: Path, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "FILE").write_text("x")
    grid = grid_file(tmp_path, scenario_file, "a")
    assert main(["run", str(grid), "--out", str(tmp_path / "FILE" / "grid"), "--no-progress"]) == 2
    one_line_error(capsys, "--out", "not a directory")


def test_run_out_in_a_folder_no_file_can_be_created_in(
    tmp_path: Path, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = grid_file(tmp_path, scenario_file, "a")
    assert main(["run", str(grid), "--out", "/proc/grid", "--no-progress"]) == 2
    one_line_error(capsys, "--out", "/proc")


def test_run_out_in_an_unwritable_folder(
    tmp_path: Path, scenario_file: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # Permissions do not stop root (the tests may run as root): the probe file is refused instead.
    grid = grid_file(tmp_path, scenario_file, "a")
    monkeypatch.setattr(tempfile, "mkstemp", _no_probe)
    assert main(["run", str(grid), "--out", str(tmp_path / "ro" / "grid"), "--no-progress"]) == 2
    one_line_error(capsys, "--out", "Permission denied")
    assert not (tmp_path / "ro").exists()


def test_report_into_an_unwritable_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    results = tmp_path / "res"
    results.mkdir()
    for name in ("results.csv", "grid.json"):
        (results / name).write_bytes((ROOT / "results" / "main" / name).read_bytes())
    monkeypatch.setattr(tempfile, "mkstemp", _no_probe)
    assert main(["report", str(results)]) == 2
    one_line_error(capsys, "Permission denied")


def test_an_error_writing_a_file_is_one_line(
    tmp_path: Path, scenario_file: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # Whatever the check before the work misses, an OSError is one line naming the path, not a traceback.
    def refuse(self: Path, *args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied", str(self))

    grid = grid_file(tmp_path, scenario_file, "a")
    monkeypatch.setattr(Path, "mkdir", refuse)
    assert main(["run", str(grid), "--out", str(tmp_path / "new"), "--no-progress"]) == 2
    one_line_error(capsys, "Permission denied", str(tmp_path / "new"))


def test_recommend_results_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "FILE").write_text("x")
    assert main(["recommend", "--N", "1000", "--results", str(tmp_path / "FILE")]) == 2
    one_line_error(capsys, "--results", "not a results directory")


@pytest.mark.parametrize("command", [["report"], ["recommend", "--N", "1000", "--results"]])
def test_a_folder_of_foreign_results(
    tmp_path: Path, command: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    pd.DataFrame({"x": [1, 2], "y": [3, 4]}).to_csv(foreign / "results.csv", index=False)
    assert main([*command, str(foreign)]) == 2
    one_line_error(capsys, "not a qpwash results table", "grid")


# ---------------------------------------------------------------- one grid per folder
def test_a_grid_refuses_another_grids_folder_unless_forced(
    tmp_path: Path, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert (
        main(["run", str(grid_file(tmp_path, scenario_file, "a")), "--out", str(out), "--no-progress"]) == 0
    )
    capsys.readouterr()
    b = grid_file(tmp_path, scenario_file, "b")
    assert main(["run", str(b), "--out", str(out), "--no-progress"]) == 2
    one_line_error(capsys, "grid 'a'", "--force")
    assert json.loads((out / "grid.json").read_text())["name"] == "a"  # not overwritten
    assert main(["run", str(b), "--out", str(out), "--no-progress", "--force"]) == 0
    assert json.loads((out / "grid.json").read_text())["name"] == "b"


def test_the_same_grid_resumes_in_its_folder(
    tmp_path: Path, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid, out = grid_file(tmp_path, scenario_file, "a"), tmp_path / "out"
    assert main(["run", str(grid), "--out", str(out), "--no-progress"]) == 0
    assert main(["run", str(grid), "--out", str(out), "--no-progress"]) == 0
    assert "0 run(s)" in capsys.readouterr().out.splitlines()[-2]  # the second run: all already done


# ---------------------------------------------------------------- one default form, closest name
def test_the_api_and_the_cli_take_the_same_default_form() -> None:
    outcome = solve(make_scenario(trajectory={"builtin": "doublet-pitch", "duration": 1.0}), "fftcg")
    assert outcome.form == "operator" and outcome.status == "optimal"
    assert (
        solve(make_scenario(trajectory={"builtin": "doublet-pitch", "duration": 1.0}), "piqp").form
        == "lifted"
    )


@pytest.mark.parametrize(
    ("typed", "meant"),
    [
        ("piqp_multistag", "piqp_multistage"),
        ("fftcg_store", "fftcg_stored"),
        ("piqq", "piqp"),
        ("clarabl", "clarabel"),
    ],
)
def test_the_suggestion_is_the_closest_name(typed: str, meant: str) -> None:
    from qpwash.solvers import all_backends

    assert did_you_mean(typed, all_backends()).startswith(f" (did you mean {meant!r}?)")


# ---------------------------------------------------------------- plots
@pytest.mark.parametrize(
    ("pair", "labels"),
    [
        ("roll-sway", ("phi_dot", "a_y", "p_hat", "f_y_hat")),
        ("yaw-heave", ("psi_dot", "a_z", "r_hat", "f_z_hat")),
        ("pitch-surge", ("theta_dot", "a_x", "q_hat", "a_hat")),
    ],
)
def test_the_comparison_figure_is_labelled_per_pair(
    tmp_path: Path, pair: str, labels: tuple[str, ...]
) -> None:
    from qpwash.baselines.figure import comparison_figure
    from qpwash.problem import build_problem
    from qpwash.trajectory import evaluate

    scenario = make_scenario(trajectory={"builtin": "doublet-pitch", "duration": 1.0})
    problem = build_problem(scenario)
    trajectory = evaluate(problem, np.zeros_like(problem.u_a))
    fig = comparison_figure({"qp": trajectory}, scenario.limits, tmp_path / "f.png", pair=pair)
    ylabels = [ax.get_ylabel().split(" ")[0] for ax in fig.axes]
    assert tuple(ylabels) == labels


def test_the_latency_axis_labels_only_its_major_ticks() -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from qpwash.runner.report_mpc import _log_ms_ticks

    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.semilogx([3.1, 4.0, 7.5, 18.0], [0.1, 0.4, 0.8, 1.0])  # less than a decade: minor labels overlapped
    _log_ms_ticks(ax.xaxis)
    fig.canvas.draw()
    minor = [t.get_text() for t in ax.xaxis.get_minorticklabels() if t.get_text()]
    major = [t.get_text() for t in ax.xaxis.get_majorticklabels() if t.get_text()]
    assert minor == [] and {"5", "10"} <= set(major), (major, minor)


def test_coinciding_price_lines_stay_apart(tmp_path: Path) -> None:
    from qpwash.runner import report_mpc

    frame = pd.DataFrame(
        {
            "scenario": ["r"] * 4,
            "backend": ["a", "a", "b", "b"],
            "preview": ["perfect"] * 4,
            "horizon_s": [1.0, 2.0, 1.0, 2.0],
            "J_ratio": [1.5, 1.1, 1.5, 1.1],  # the same closed loop
        }
    )
    fig = report_mpc._plot_price(frame, tmp_path / "price.png")
    lines = [
        line for line in fig.axes[0].get_lines() if line.get_label() in ("r, a, perfect", "r, b, perfect")
    ]
    assert len(lines) == 2
    (m1, s1, z1), (m2, s2, z2) = ((ln.get_marker(), ln.get_linestyle(), ln.get_markersize()) for ln in lines)
    assert m1 != m2 and s1 != s2 and z1 > z2  # the later line's markers sit inside the earlier one's


# ---------------------------------------------------------------- compare: exit status, interruption
def test_compare_exits_1_when_the_qp_is_not_optimal(
    tmp_path: Path, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # paper-cg goes through the limits ('converged, limits violated'): J_qp is not the optimum.
    out = tmp_path / "cmp"
    assert main(["compare", str(scenario_file), "--solver", "paper-cg", "-o", str(out)]) == 1
    assert json.loads((out / "summary.json").read_text())["ratios_valid"] is False
    assert "exit status 1" in capsys.readouterr().err


def test_an_interrupted_compare_leaves_nothing(
    tmp_path: Path, scenario_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from qpwash.baselines import figure

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(figure, "comparison_figure", interrupted)
    out = tmp_path / "new" / "cmp"
    assert main(["compare", str(scenario_file), "--solver", "fftcg", "-o", str(out)]) == 130
    assert not out.exists()
    kept = tmp_path / "kept"  # an existing folder keeps what it had, and loses only this run's files
    kept.mkdir()
    (kept / "notes.txt").write_text("mine")
    assert main(["compare", str(scenario_file), "--solver", "fftcg", "-o", str(kept)]) == 130
    assert sorted(p.name for p in kept.iterdir()) == ["notes.txt"]


# ---------------------------------------------------------------- --duration
@pytest.mark.parametrize("command", ["solve", "compare", "mpc"])
def test_duration_runs_the_first_seconds_of_a_ride(tmp_path: Path, command: str) -> None:
    scenario = SCENARIOS / "jsbsim6-c1722.toml"
    assert load_scenario(scenario).N > 1000
    if command == "solve":
        out = tmp_path / "o.csv"
        assert main(["solve", str(scenario), "--solver", "fftcg", "--duration", "0.5", "-o", str(out)]) == 0
        assert json.loads(out.with_suffix(".json").read_text())["N"] == 50
    elif command == "compare":
        out = tmp_path / "cmp"
        assert main(["compare", str(scenario), "--solver", "fftcg", "--duration", "0.5", "-o", str(out)]) == 0
        assert len(pd.read_csv(out / "qp.csv")) == 51
    else:
        out = tmp_path / "m.csv"
        args = [
            "mpc",
            str(scenario),
            "--solver",
            "fftcg",
            "--horizon",
            "0.2",
            "--duration",
            "0.5",
            "--deadline",
            "none",
            "-o",
            str(out),
        ]
        assert main(args) == 0
        assert len(pd.read_csv(out)) == 51


@pytest.mark.parametrize("value", ["1e6", "0.0", "nan"])
def test_a_duration_outside_the_ride_is_one_line(
    tmp_path: Path, scenario_file: Path, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [
        "solve",
        str(scenario_file),
        "--solver",
        "piqp",
        "--duration",
        value,
        "-o",
        str(tmp_path / "o.csv"),
    ]
    assert main(args) == 2
    one_line_error(capsys, "--duration")
    assert not (tmp_path / "o.csv").exists()


# ---------------------------------------------------------------- what qpwash says it is, and how fast
def test_the_help_says_what_qpwash_is(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "six degrees of freedom" in text and "hexapod" in text and "receding horizon" in text


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["solvers"], ["run", "--help"]])
def test_commands_that_do_not_solve_load_no_solver_stack(argv: list[str]) -> None:
    code = (
        "import sys\nfrom qpwash.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
        "heavy = ('scipy', 'numba', 'cvxpy', 'qpsolvers', 'piqp', 'clarabel', 'osqp')\n"
        "print(','.join(m for m in heavy if m in sys.modules), file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip().splitlines()[-1:] in ([], [""]), out.stderr
