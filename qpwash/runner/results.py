"""The tidy results table: one row per run, rebuilt from the journal, written as CSV and Parquet.

Solver grids give :data:`SOLVE_COLUMNS`, Table 1 grids :data:`TABLE1_COLUMNS`.
The columns derived here, from the table alone:

* ``success``, qpwash's verdict, one yardstick for every form
  (:mod:`qpwash.certificate`), derived here from the row's columns: the
  backend said optimal (``backend_status``), and the largest
  relative limit excess, the relative dual residual (``stationarity_rel``) and
  the relative duality gap (the smaller of ``gap_rel`` and the certified
  ``bound_gap_rel``), all computed in the physical variables whatever form
  the backend took, are at most ``eps_abs``. A row
  without multipliers (``has_multipliers`` false) is judged on its excess and
  on ``cost_gap_cert`` instead;
* ``best_lower_bound``: the largest certified lower bound on the optimum of
  the instance (scenario, N) over all its rows (each row's bound is valid
  whatever its status), and ``cost_gap_cert = (cost - best_lower_bound) /
  max(1, |cost|)``, a certified bound on the relative suboptimality of a
  feasible answer;
* ``success_qpbenchmark``, qpbenchmark's own rule, for comparison with
  published qpbenchmark results: the backend said found and the primal
  residual, dual residual and duality gap of the form it solved (absolute,
  qpsolvers' formulas, infinite bounds ignored) are all below ``eps_abs``;
* ``charged_time_s`` (qpwash: a run that did not succeed is charged the time
  limit) and ``charged_time_qpbenchmark_s`` (qpbenchmark: only a run whose
  backend did not say found is charged the time limit; a "found" that fails
  the residual test counts at its real time);
* ``cost_rel_gap``: ``(cost - best) / |best|`` where ``best`` is the lowest
  cost among the successful rows of the same scenario and N in the strictest
  profile that has a successful row there (``high`` before ``mid`` before
  ``low``): a low-accuracy answer may violate a limit by up to its tolerance
  and so undercut the optimum, and must not become the reference. The gap is
  negative for such an answer, and NaN where no row of that scenario and N
  succeeded.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..cli import write_atomic
from ..errors import InputError
from ..simulator import LIMIT_NAMES
from ..solvers import PROFILES

__all__ = [
    "MPC_COLUMNS",
    "SOLVE_COLUMNS",
    "TABLE1_COLUMNS",
    "assemble",
    "load_results",
    "table_kind",
    "write_results",
]

_RUN_INFO = (
    "time_limit_s",
    "memory_limit_gb",
    "threads",
    "versions",
    "cpu",
    "cpu_isa",
    "piqp_build",
    "n_cpus",
    "host",
    "load_avg_1m",
    "jobs",
    "executor",
    "git_revision",
    "started_at",
)

SOLVE_COLUMNS: tuple[str, ...] = (
    "grid",
    "scenario",
    "N",
    "dt",
    "solver",
    "form",
    "accuracy",
    "repeat",
    "status",
    "success",
    "success_qpbenchmark",
    "found",
    "native_status",
    "backend_status",
    "runner_event",
    "cost",
    "cost_rel_gap",
    "max_violation_rel",
    *(f"violation_{name}" for name in LIMIT_NAMES),
    "has_multipliers",
    "stationarity",
    "stationarity_rel",
    "complementarity",
    "gap",
    "gap_rel",
    "lower_bound",
    "bound_gap_rel",
    "best_lower_bound",
    "cost_gap_cert",
    "leg_excess_m",
    "leg_excess_rel",
    "sqp_iterations",
    "trust_active",
    "trust_samples",
    "sqp_last_step_m",
    "sqp_stop",
    "curvature",
    "kkt_stationarity_rel",
    "kkt_complementarity_rel",
    "primal_residual",
    "dual_residual",
    "duality_gap",
    "eps_abs",
    "iterations",
    "build_time_s",
    "compile_time_s",
    "setup_time_s",
    "solve_time_s",
    "total_time_s",
    "charged_time_s",
    "charged_time_qpbenchmark_s",
    "wall_time_s",
    "peak_rss_mb",
    "baseline_rss_mb",
    "n_var",
    "n_con",
    "nnz",
    "solver_version",
    *_RUN_INFO,
    "message",
)
"""Columns of a solver grid's table, in order."""

TABLE1_COLUMNS: tuple[str, ...] = (
    "grid",
    "scenario",
    "method",
    "step",
    "N",
    "dt",
    "repeat",
    "status",
    "runner_event",
    "time_s",
    "calls",
    "storage_mb",
    "data_rss_mb",
    "work_rss_mb",
    "memory_mb",
    "peak_rss_mb",
    "baseline_rss_mb",
    "wall_time_s",
    "paper_flops",
    "paper_storage",
    *_RUN_INFO,
    "message",
)
"""Columns of a Table 1 grid's table, in order."""

_NUMERIC_SOLVE = (
    "N",
    "dt",
    "repeat",
    "cost",
    "max_violation_rel",
    *(f"violation_{name}" for name in LIMIT_NAMES),
    "leg_excess_m",
    "leg_excess_rel",
    "sqp_iterations",
    "trust_active",
    "trust_samples",
    "sqp_last_step_m",
    "kkt_stationarity_rel",
    "kkt_complementarity_rel",
    "stationarity",
    "stationarity_rel",
    "complementarity",
    "gap",
    "gap_rel",
    "lower_bound",
    "bound_gap_rel",
    "primal_residual",
    "dual_residual",
    "duality_gap",
    "eps_abs",
    "iterations",
    "build_time_s",
    "compile_time_s",
    "setup_time_s",
    "solve_time_s",
    "wall_time_s",
    "peak_rss_mb",
    "baseline_rss_mb",
    "n_var",
    "n_con",
    "nnz",
    "time_limit_s",
    "memory_limit_gb",
    "threads",
)
_NUMERIC_TABLE1 = (
    "N",
    "dt",
    "repeat",
    "time_s",
    "calls",
    "storage_mb",
    "data_rss_mb",
    "work_rss_mb",
    "memory_mb",
    "peak_rss_mb",
    "baseline_rss_mb",
    "wall_time_s",
    "time_limit_s",
    "memory_limit_gb",
    "threads",
)


MPC_COLUMNS: tuple[str, ...] = (
    "grid",
    "scenario",
    "N",
    "dt",
    "solver",
    "form",
    "accuracy",
    "horizon_s",
    "every",
    "preview",
    "deadline_set_s",
    "relinearise",
    "repeat",
    "status",
    "runner_event",
    "window_samples",
    "steps",
    "fallbacks",
    "infeasible_steps",
    "warm_start_used",
    "certified_steps",
    "J_mpc",
    "J_offline",
    "offline_status",
    "J_ratio",
    "max_violation_rel",
    "max_window_excess_rel",
    "emitted_excess_rel",
    "leg_excess_m",
    "leg_excess_rel",
    "deadline_s",
    "budget_s",
    "deadline_misses",
    "deadline_miss_rate",
    "over_budget_steps",
    "fallback_reasons",
    "solve_latency_median_s",
    "solve_latency_p95_s",
    "solve_latency_p99_s",
    "solve_latency_max_s",
    "step_latency_median_s",
    "step_latency_p95_s",
    "step_latency_p99_s",
    "step_latency_max_s",
    "iterations_median",
    "iterations_max",
    "step_statuses",
    "step_latencies_s",
    "solve_latencies_s",
    "wall_time_s",
    "peak_rss_mb",
    "baseline_rss_mb",
    "solver_version",
    *_RUN_INFO,
    "message",
)
"""Columns of an mpc grid's table (the per-step latencies as JSON lists), in order."""

_NUMERIC_MPC = (
    "N",
    "dt",
    "horizon_s",
    "every",
    "repeat",
    "window_samples",
    "steps",
    "fallbacks",
    "infeasible_steps",
    "warm_start_used",
    "certified_steps",
    "J_mpc",
    "J_offline",
    "J_ratio",
    "max_violation_rel",
    "max_window_excess_rel",
    "emitted_excess_rel",
    "leg_excess_m",
    "relinearise",
    "deadline_set_s",
    "deadline_s",
    "budget_s",
    "deadline_misses",
    "deadline_miss_rate",
    "over_budget_steps",
    "solve_latency_median_s",
    "solve_latency_p95_s",
    "solve_latency_p99_s",
    "solve_latency_max_s",
    "step_latency_median_s",
    "step_latency_p95_s",
    "step_latency_p99_s",
    "step_latency_max_s",
    "iterations_median",
    "iterations_max",
    "wall_time_s",
    "peak_rss_mb",
    "baseline_rss_mb",
    "time_limit_s",
    "memory_limit_gb",
    "threads",
)


def _frame(rows: Sequence[dict[str, Any]], columns: Sequence[str], numeric: Sequence[str]) -> pd.DataFrame:
    frame = pd.DataFrame.from_records(list(rows))
    for column in columns:
        if column not in frame.columns:
            frame[column] = np.nan
    for column in numeric:
        frame[column] = pd.to_numeric(frame[column], errors="coerce").astype(float)
    text = [c for c in columns if c not in numeric and c not in _BOOLEAN]
    for column in text:
        frame[column] = frame[column].astype(object).where(frame[column].notna(), "").astype(str)
    return frame


_BOOLEAN = ("success", "success_qpbenchmark", "found", "has_multipliers")


def _flag(frame: pd.DataFrame, column: str) -> pd.Series:
    """A boolean column from JSON rows (missing -> False)."""
    values = frame[column]
    if values.dtype == bool:
        return values
    return values.map(lambda v: str(v).strip().lower() in ("true", "1", "1.0")).astype(bool)


def _solve_table(rows: Sequence[dict[str, Any]]) -> pd.DataFrame:
    frame = _frame(rows, SOLVE_COLUMNS, _NUMERIC_SOLVE)
    eps = frame["accuracy"].map({name: p.eps_abs for name, p in PROFILES.items()}).astype(float)
    frame["eps_abs"] = frame["eps_abs"].fillna(eps)
    frame["found"] = _flag(frame, "found")
    frame["has_multipliers"] = _flag(frame, "has_multipliers")
    groups = [frame["scenario"], frame["N"]]
    frame["best_lower_bound"] = frame["lower_bound"].groupby(groups).transform("max")
    frame["cost_gap_cert"] = (frame["cost"] - frame["best_lower_bound"]) / frame["cost"].abs().clip(lower=1.0)
    eps_abs = frame["eps_abs"]
    excess_ok = frame["max_violation_rel"] <= eps_abs
    gap = np.minimum(frame["gap_rel"], frame["bound_gap_rel"])  # Certificate.gap_measure
    dual_ok = (frame["stationarity_rel"] <= eps_abs) & (gap <= eps_abs)
    certified = frame["has_multipliers"] & dual_ok
    uncertified = ~frame["has_multipliers"] & (frame["cost_gap_cert"] <= eps_abs)
    # From the backend's claim and the certificate's columns, not from the stored judged status: the
    # verdict is the table's own, the same whichever qpwash version judged the run.
    frame["success"] = (frame["backend_status"] == "optimal") & excess_ok & (certified | uncertified)
    frame["success_qpbenchmark"] = (
        frame["found"]
        & (frame["primal_residual"] < eps_abs)
        & (frame["dual_residual"] < eps_abs)
        & (frame["duality_gap"] < eps_abs)
    )
    strictest = frame["eps_abs"].where(frame["success"]).groupby(groups).transform("min")
    reference = frame["success"] & (frame["eps_abs"] == strictest)
    best = frame["cost"].where(reference).groupby(groups).transform("min")
    frame["cost_rel_gap"] = (frame["cost"] - best) / best.abs().clip(lower=1e-300)
    parts = frame[["build_time_s", "setup_time_s", "solve_time_s"]]
    frame["total_time_s"] = parts.sum(axis=1, min_count=3)
    limit = frame["time_limit_s"]
    solve_time = frame["solve_time_s"].fillna(limit)
    frame["charged_time_s"] = solve_time.where(frame["success"], limit)
    frame["charged_time_qpbenchmark_s"] = solve_time.where(frame["found"], limit)
    frame["N"] = frame["N"].astype("int64")
    frame["repeat"] = frame["repeat"].astype("int64")
    frame = frame.sort_values(["scenario", "N", "solver", "form", "accuracy", "repeat"], kind="stable")
    return frame[list(SOLVE_COLUMNS)].reset_index(drop=True)


def _table1_table(rows: Sequence[dict[str, Any]]) -> pd.DataFrame:
    frame = _frame(rows, TABLE1_COLUMNS, _NUMERIC_TABLE1)
    frame["step"] = frame["step"].replace("", "all")
    frame["N"] = frame["N"].astype("int64")
    frame["repeat"] = frame["repeat"].astype("int64")
    frame = frame.sort_values(["scenario", "method", "step", "N", "repeat"], kind="stable")
    return frame[list(TABLE1_COLUMNS)].reset_index(drop=True)


def assemble(rows: Sequence[dict[str, Any]], kind: str) -> pd.DataFrame:
    """Build the tidy table of a ``solvers`` or ``table1`` grid from its rows (one DataFrame build)."""
    if kind == "solvers":
        return _solve_table(rows)
    if kind == "table1":
        return _table1_table(rows)
    if kind == "mpc":
        frame = _frame(rows, MPC_COLUMNS, _NUMERIC_MPC)
        frame = frame.sort_values(["scenario", "N", "solver", "form", "horizon_s", "preview", "repeat"])
        return frame[list(MPC_COLUMNS)].reset_index(drop=True)
    raise InputError(f"unknown table kind {kind!r}; expected 'solvers', 'table1' or 'mpc'")


def write_results(frame: pd.DataFrame, directory: str | Path) -> tuple[Path, Path]:
    """Write ``results.csv`` and ``results.parquet`` into ``directory``, each atomically."""
    directory = Path(directory)
    csv_path, parquet_path = directory / "results.csv", directory / "results.parquet"
    write_atomic(csv_path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.10g"))
    write_atomic(parquet_path, lambda tmp: frame.to_parquet(tmp, index=False, engine="pyarrow"))
    return csv_path, parquet_path


def table_kind(frame: pd.DataFrame) -> str:
    """``table1`` or ``mpc`` when the table has their columns, else ``solvers``."""
    if "method" in frame.columns and "step" in frame.columns:
        return "table1"
    return "mpc" if "horizon_s" in frame.columns else "solvers"


_REQUIRED = {
    "solvers": ("grid", "scenario", "N", "solver", "form", "accuracy", "status"),
    "table1": ("grid", "scenario", "method", "step", "N"),
    "mpc": ("grid", "scenario", "solver", "form", "accuracy", "horizon_s"),
}
"""The columns without which a table is not one of qpwash's (by :func:`table_kind`)."""


def _checked(frame: pd.DataFrame, path: Path) -> pd.DataFrame:
    """``frame`` if it has the columns of its kind, else :class:`InputError` naming the missing ones."""
    missing = [c for c in _REQUIRED[table_kind(frame)] if c not in frame.columns]
    if missing:
        raise InputError(f"{path}: not a qpwash results table (no column {', '.join(missing)})")
    return frame


def load_results(directory: str | Path) -> pd.DataFrame:
    """Read a run's table: ``results.parquet``, else ``results.csv``, else the journal.

    When ``journal.jsonl`` is newer than the tables (a run was killed after the
    last table was written), the table is rebuilt from the journal instead.

    Raises
    ------
    InputError
        If ``directory`` holds none of them, or a table without the columns of
        a qpwash results table.
    """
    from .journal import JOURNAL_NAME, Journal

    directory = Path(directory)
    parquet_path, csv_path = directory / "results.parquet", directory / "results.csv"
    journal_path = directory / JOURNAL_NAME
    tables = [p for p in (parquet_path, csv_path) if p.is_file()]
    stale = journal_path.is_file() and (
        not tables or journal_path.stat().st_mtime > max(p.stat().st_mtime for p in tables)
    )
    if not stale and parquet_path.is_file():
        return _checked(pd.read_parquet(parquet_path), parquet_path)
    if not stale and csv_path.is_file():
        frame = pd.read_csv(csv_path, keep_default_na=False, na_values=[""])
        for column in _BOOLEAN:
            if column in frame.columns:
                frame[column] = frame[column].astype(str).str.lower() == "true"
        return _checked(frame, csv_path)
    rows = Journal(directory).rows()
    if rows:
        kind = "table1" if "method" in rows[0] else "mpc" if "horizon_s" in rows[0] else "solvers"
        return assemble(rows, kind)
    if not directory.is_dir():
        raise InputError(f"{directory}: results directory not found")
    raise InputError(f"{directory}: no results.parquet, results.csv or journal.jsonl in it")
