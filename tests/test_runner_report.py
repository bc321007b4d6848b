"""Reports and the recommendation, built from small synthetic tables with known answers."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qpwash.cli import main
from qpwash.errors import InputError
from qpwash.runner.aggregate import comparison_set, instance_table, shgeom_table
from qpwash.runner.recommend import recommend
from qpwash.runner.report import write_report
from qpwash.runner.results import assemble, load_results, write_results
from qpwash.runner.stats import fit_slope, reference_slope, shgeom

RUN_INFO = {
    "cpu": "Test CPU (2 cores)",
    "n_cpus": 2,
    "host": "h",
    "versions": "python 3",
    "git_revision": "abc",
    "jobs": 1,
    "executor": "local",
    "load_avg_1m": 0.2,
    "started_at": "2026-01-01T00:00:00+00:00",
    "time_limit_s": 100.0,
    "memory_limit_gb": 8.0,
    "baseline_rss_mb": 100.0,
}


def solve_row(
    solver: str, form: str, N: int, accuracy: str = "mid", repeat: int = 0, **kw: Any
) -> dict[str, Any]:
    row = {
        "grid": "synthetic",
        "scenario": "s",
        "N": N,
        "dt": 0.01,
        "solver": solver,
        "form": form,
        "accuracy": accuracy,
        "repeat": repeat,
        "status": "optimal",
        "native_status": "solved",
        "backend_status": "optimal",
        "runner_event": "",
        "cost": 100.0,
        "max_violation_rel": 0.0,
        "primal_residual": 1e-12,
        "dual_residual": 1e-12,
        "duality_gap": 1e-12,
        "found": True,
        "has_multipliers": True,
        "stationarity_rel": 1e-12,
        "gap_rel": 1e-12,
        "bound_gap_rel": 1e-12,
        "lower_bound": 100.0 - 1e-9,
        "iterations": 10,
        "build_time_s": 0.0,
        "setup_time_s": 0.0,
        "n_var": 2 * N,
        "n_con": 4 * N,
        "nnz": 10 * N,
        "message": "",
        **RUN_INFO,
    }
    row.update(kw)
    if "status" in kw and "backend_status" not in kw:  # a failed run: the backend said so
        row["backend_status"] = kw["status"]
    return row


def synthetic_rows() -> list[dict[str, Any]]:
    """'fast' takes 1e-6 N^2 s, 'slow' 1e-4 N s (fails at N = 4000), at mid; both succeed."""
    rows = []
    for N in (1000, 2000, 4000):
        for repeat in range(3):
            rows.append(
                solve_row(
                    "fast", "lifted", N, repeat=repeat, solve_time_s=1e-6 * N**2, peak_rss_mb=100 + 1e-3 * N
                )
            )
            ok = N < 4000
            rows.append(
                solve_row(
                    "slow",
                    "condensed-dense",
                    N,
                    repeat=repeat,
                    solve_time_s=1e-4 * N if ok else 100.0,
                    status="optimal" if ok else "time_limit",
                    cost=100.0 * (1 + 1e-3) if ok else math.nan,
                    peak_rss_mb=100 + 1e-5 * N**2,
                )
            )
    return rows


def test_shgeom_matches_the_definition_and_is_accurate_for_tiny_values() -> None:
    v = np.array([0.5, 3.0, 40.0])
    assert shgeom(v) == pytest.approx(np.exp(np.mean(np.log(v + 10))) - 10, rel=1e-12)
    assert shgeom([1e-12, 3e-12]) == pytest.approx(2e-12, rel=1e-6)  # no cancellation
    with pytest.raises(InputError, match="values >= 0"):
        shgeom([-1.0])


def test_fit_slope_recovers_a_power_law_and_reference_slopes() -> None:
    N = np.array([100, 200, 400, 800])
    fit = fit_slope(N, 3e-9 * N**3)
    assert fit.slope == pytest.approx(3.0) and fit.stderr == pytest.approx(0.0, abs=1e-9)
    assert fit.predict(1600) == pytest.approx(3e-9 * 1600**3)
    assert math.isnan(fit_slope([10], [1.0]).slope)
    assert 1.05 < reference_slope("O(N log N)", [1e3, 1e6]) < 1.2
    assert reference_slope("O(N^2)", N) == pytest.approx(2.0)


def test_table_derives_success_and_cost_gap() -> None:
    frame = assemble(synthetic_rows(), "solvers")
    assert len(frame) == 18
    fast = frame[frame["solver"] == "fast"]
    slow = frame[frame["solver"] == "slow"]
    assert fast["success"].all() and (fast["cost_rel_gap"] == 0).all()
    assert slow[slow["N"] < 4000]["cost_rel_gap"].to_numpy() == pytest.approx(1e-3)
    assert not slow[slow["N"] == 4000]["success"].any()
    # a low-accuracy answer that undercuts the optimum is not the reference
    rows = [*synthetic_rows(), solve_row("fast", "lifted", 1000, accuracy="low", cost=99.9, solve_time_s=0.5)]
    gaps = assemble(rows, "solvers").set_index(["solver", "accuracy", "N", "repeat"])["cost_rel_gap"]
    assert gaps.loc[("fast", "low", 1000, 0)] == pytest.approx(-1e-3)
    assert gaps.loc[("fast", "mid", 1000, 0)] == 0.0
    # a form residual above the tolerance fails qpbenchmark's rule, not qpwash's yardstick
    form = assemble([solve_row("x", "lifted", 10, dual_residual=1e-5, solve_time_s=1.0)], "solvers")
    assert form["success"].iloc[0] and not form["success_qpbenchmark"].iloc[0]
    assert form["eps_abs"].iloc[0] == 1e-6
    # a relative dual residual or gap above the tolerance fails the yardstick
    for columns in (["stationarity_rel"], ["gap_rel", "bound_gap_rel"], ["max_violation_rel"]):
        bad = assemble(
            [solve_row("x", "lifted", 10, solve_time_s=1.0, **dict.fromkeys(columns, 2e-6))], "solvers"
        )
        assert not bad["success"].iloc[0], columns
    # one of the two gaps small is enough (qpsolvers' gap is loose when u is large)
    one = assemble([solve_row("x", "lifted", 10, solve_time_s=1.0, gap_rel=6e-7)], "solvers")
    assert one["success"].iloc[0]
    # without multipliers: judged on the cost against the best certified lower bound
    rows = [
        solve_row("cert", "lifted", 10, solve_time_s=1.0),
        solve_row("nomult", "operator", 10, has_multipliers=False, cost=100.0 + 1e-3, lower_bound=np.nan),
        solve_row("nomult2", "operator", 10, has_multipliers=False, cost=100.0, lower_bound=np.nan),
    ]
    judged = assemble(rows, "solvers").set_index("solver")
    assert not judged.loc["nomult", "success"] and judged.loc["nomult2", "success"]
    assert judged.loc["nomult", "cost_gap_cert"] == pytest.approx(1e-5, rel=1e-3)


def test_shgeom_table_charges_failures_the_time_limit() -> None:
    partial = [solve_row("partial", "lifted", 1000, solve_time_s=0.01)]
    instances = instance_table(assemble(synthetic_rows() + partial, "solvers"))
    table, n_common = shgeom_table(instances, "mid")
    assert n_common == 3 and "partial (lifted)" not in table.index  # it ran 1 of the 3 instances
    assert comparison_set(instances, "mid")[2] == ["partial (lifted)"]
    fast = shgeom([1.0, 4.0, 16.0])
    slow = shgeom([0.1, 0.2, 100.0])  # the failure at N = 4000 is charged the 100 s limit
    assert table.loc["fast (lifted)", "runtime_s"] == pytest.approx(fast)
    assert table.loc["slow (condensed-dense)", "runtime_s"] == pytest.approx(slow)
    assert table.loc["slow (condensed-dense)", "success_pct"] == pytest.approx(200 / 3)
    assert table["runtime_rel"].min() == pytest.approx(1.0)


def test_report_from_a_small_table(tmp_path: Path) -> None:
    write_results(assemble(synthetic_rows(), "solvers"), tmp_path)
    path = write_report(tmp_path)
    text = path.read_text()
    assert "| fast (lifted) | 1000-4000 | 3 | 2.00 ± 0.00 |" in text  # time slope of 1e-6 N^2
    assert "| slow (condensed-dense) | 1000-2000 | 2 | 1.00 |" in text
    assert "time_limit" in text and "66.7" in text  # failures and success rate
    assert (tmp_path / "scaling_mid.png").stat().st_size > 1000
    assert "The machine was shared" not in text  # load 0.2 on 2 cores
    assert main(["report", str(tmp_path)]) == 0


def table1_rows() -> list[dict[str, Any]]:
    rows = []
    law = {
        ("condensed-dense", "prestep"): (1e-10, 3, 1e-5, 2),
        ("condensed-dense", "H_product"): (1e-9, 2, 1e-5, 2),
        ("condensed-dense", "F_product"): (5e-9, 2, 5e-5, 2),
        ("operator", "prestep"): (1e-7, 1, 1e-4, 1),
        ("operator", "H_product"): (1e-7, 1, 1e-4, 1),
        ("operator", "F_product"): (1e-8, 1, 1e-5, 1),
    }
    for (method, step), (a, p, b, q) in law.items():
        sizes = (500, 1000, 2000) if method == "condensed-dense" else (1000, 10000, 100000)
        for N in sizes:
            for repeat in range(2):
                rows.append(
                    {
                        "grid": "t1",
                        "scenario": "s",
                        "method": method,
                        "step": step,
                        "N": N,
                        "dt": 0.01,
                        "repeat": repeat,
                        "status": "ok",
                        "runner_event": "",
                        "time_s": a * N**p,
                        "calls": 3,
                        "storage_mb": b * N**q,
                        "data_rss_mb": 0.0,
                        "work_rss_mb": b * N**q,
                        "memory_mb": b * N**q,
                        "peak_rss_mb": 200.0,
                        "paper_flops": "",
                        "paper_storage": "",
                        "message": "",
                        **RUN_INFO,
                    }
                )
    return rows


def test_table1_report_from_a_small_table(tmp_path: Path) -> None:
    write_results(assemble(table1_rows(), "table1"), tmp_path)
    assert load_results(tmp_path)["method"].nunique() == 2
    text = write_report(tmp_path).read_text()
    assert "| pre-step (form H) | existing (Sec. 3.1, dense H) | O(N^3) | 3.00 ± 0.00" in text
    assert "| product with H (steps 2, 3, 5, 6) | proposed (Sec. 3.2, FFT) | O(N log N) (slope" in text
    assert (tmp_path / "table1_time.png").stat().st_size > 1000
    assert "At N = 1000, the largest size both methods ran" in text


def test_recommend_measured_interpolated_extrapolated_and_rejected(tmp_path: Path) -> None:
    write_results(assemble(synthetic_rows(), "solvers"), tmp_path)
    at = recommend([tmp_path], N=2000, accuracy="mid")
    assert at.best is not None and at.best.solver == "slow" and at.best.basis == "measured"
    assert at.best.time_s == pytest.approx(0.2)
    between = recommend([tmp_path], N=1500, accuracy="mid")
    assert between.best is not None and between.best.basis == "interpolated"
    fast = next(c for c in between.candidates if c.solver == "fast")
    assert fast.time_s == pytest.approx(1e-6 * 1500**2, rel=1e-9)  # exact on a power law
    beyond = recommend([tmp_path], N=8000, accuracy="mid")
    assert beyond.best is not None and beyond.best.solver == "fast" and beyond.best.basis == "extrapolated"
    assert beyond.best.time_s == pytest.approx(1e-6 * 8000**2, rel=1e-6)
    rejected = {c.solver: c.reason for c in beyond.rejected}
    assert "0/3 runs succeeded at N = 4000 (time_limit 3): status time_limit at N = 4000" in rejected["slow"]
    far = recommend([tmp_path], N=10**6, accuracy="mid")
    assert far.best is None
    assert far.best is None and "not measured near" in far.rejected[0].reason
    with pytest.raises(InputError, match="no run at accuracy 'high'"):
        recommend([tmp_path], N=1000, accuracy="high")


def test_recommend_prefers_a_measured_backend_to_a_faster_extrapolated_one(tmp_path: Path) -> None:
    quick = [
        solve_row("quick", "operator", N, repeat=r, solve_time_s=1e-3) for N in (1000, 2000) for r in range(3)
    ]
    write_results(assemble([*synthetic_rows(), *quick], "solvers"), tmp_path)
    answer = recommend([tmp_path], N=4000, accuracy="mid")
    assert answer.best is not None and (answer.best.solver, answer.best.basis) == ("fast", "measured")
    other = next(c for c in answer.candidates if c.solver == "quick")
    assert other.basis == "extrapolated" and other.time_s < answer.best.time_s
    assert recommend([tmp_path], N=2000, accuracy="mid").best.solver == "quick"  # type: ignore[union-attr]


def test_recommend_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_results(assemble(synthetic_rows(), "solvers"), tmp_path)
    assert main(["recommend", "--N", "2000", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Recommended for N = 2000, accuracy mid: slow (form condensed-dense)" in out
    assert "measured at N = 2000 (3/3 runs succeeded)" in out
    assert main(["recommend", "--N", "1000000", "--results", str(tmp_path)]) == 1
    assert main(["recommend", "--N", "1000", "--results", str(tmp_path / "none")]) == 2
    assert main(["recommend", "--N", "1", "--results", str(tmp_path)]) == 2


def test_recommend_answers_out_of_the_box() -> None:
    from qpwash.runner.recommend import default_results_dirs

    dirs = default_results_dirs()
    assert dirs, "qpwash ships solver results in results/"
    answer = recommend(dirs, N=30000, accuracy="mid")
    assert answer.best is not None and answer.best.basis in ("measured", "interpolated")


def test_a_journal_newer_than_the_table_wins(tmp_path: Path) -> None:
    import os

    from qpwash.runner.journal import Journal

    rows = synthetic_rows()
    write_results(assemble(rows[:4], "solvers"), tmp_path)
    assert len(load_results(tmp_path)) == 4
    journal = Journal(tmp_path)
    for i, row in enumerate(rows):
        journal.append({"key": str(i), "rows": [row]})
    later = (tmp_path / "results.parquet").stat().st_mtime + 5
    os.utime(journal.path, (later, later))
    assert len(load_results(tmp_path)) == len(rows)


def test_disagreeing_claims_are_flagged_and_the_bound_decides(tmp_path: Path) -> None:
    from qpwash.runner.verdict import disagreements, return_code_table

    rows = [
        solve_row("right", "lifted", 1000, cost=880.153, lower_bound=880.1529995, solve_time_s=1.0),
        # says optimal, its own certificate passes, but its cost is 1.6e-5 above a certified bound
        solve_row("wrong", "operator", 1000, cost=880.167, lower_bound=880.10, solve_time_s=0.5),
    ]
    frame = assemble(rows, "solvers")
    flagged = disagreements(frame)
    assert len(flagged) == 1 and flagged[0]["N"] == 1000
    text = " ".join(flagged[0]["claims"])
    assert "right (lifted, mid) J = 880.153: confirmed" in text
    assert "wrong (operator, mid) J = 880.167: shown wrong" in text
    codes = return_code_table(frame).set_index("backend")
    assert codes.loc["wrong (operator)", "found"] == 1
    write_results(frame, tmp_path)
    report = write_report(tmp_path).read_text()
    assert "## Claims of optimality that disagree" in report and "shown wrong" in report
    assert report.index("## Which backend?") < report.index("## How a run is judged")


def test_rank_at_compares_on_common_instances_and_explains(tmp_path: Path) -> None:
    from qpwash.runner.verdict import rank_at

    rows = [
        solve_row("a", "lifted", 100, scenario="s1", solve_time_s=1.0),
        solve_row(
            "a", "lifted", 100, scenario="s2", solve_time_s=1.0, status="max_iter", backend_status="max_iter"
        ),
        solve_row("b", "lifted", 100, scenario="s1", solve_time_s=2.0),
        solve_row("c", "lifted", 100, scenario="s1", solve_time_s=0.5, stationarity_rel=3e-6),
    ]
    ranking = rank_at(assemble(rows, "solvers"), "mid", 100)
    assert ranking.common == ("s1",)  # s2 was run by 'a' only: left out for everybody
    assert [r.backend for r in ranking.winners] == ["a (lifted)", "b (lifted)"]
    (c,) = ranking.rejected
    assert "relative dual residual 3.0e-06 > 1e-06 at N = 100" in c.reason
    assert ranking.left_out == {"b (lifted)": ("s2",), "c (lifted)": ("s2",)}
    assert "**a (lifted)**" in ranking.line() and "b (lifted) 2x slower" in ranking.line()


def test_memory_is_reported_above_the_baseline_everywhere_and_both_panels_have_a_legend(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib.figure

    from qpwash.runner import report

    figures: list[Any] = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda self, *a, **k: figures.append(self))
    write_results(assemble(synthetic_rows(), "solvers"), tmp_path)
    text = report.write_report(tmp_path).read_text()
    assert "peak RSS above baseline at largest N [MiB]" in text and "peak RSS at largest N [MiB]" in text
    assert "peak RSS above its RSS after imports" in text  # the text says what the table and plot show
    (fig,) = figures
    assert all(ax.get_legend() is not None for ax in fig.axes)
    assert "above the import baseline" in fig.axes[1].get_ylabel()
