"""qpbenchmark's aggregation over a solver table: instances, the test set, shifted geometric means."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .stats import shgeom

__all__ = ["comparison_set", "instance_table", "shgeom_table"]


def instance_table(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (backend, accuracy, scenario, N): medians over repeats.

    ``success`` is true when every repeat succeeded; times, residuals and
    memory are medians over the repeats.
    """
    data = frame.assign(backend=frame["solver"] + " (" + frame["form"] + ")")
    data["memory_mb"] = data["peak_rss_mb"] - data["baseline_rss_mb"]
    grouped = data.groupby(["backend", "solver", "form", "accuracy", "scenario", "N"], sort=True)
    out = grouped.agg(
        success=("success", "all"),
        success_qpbenchmark=("success_qpbenchmark", "all"),
        found=("found", "all"),
        repeats=("success", "size"),
        solve_time_s=("solve_time_s", "median"),
        total_time_s=("total_time_s", "median"),
        primal_residual=("primal_residual", "median"),
        dual_residual=("dual_residual", "median"),
        duality_gap=("duality_gap", "median"),
        peak_rss_mb=("peak_rss_mb", "median"),
        memory_mb=("memory_mb", "median"),
        time_limit_s=("time_limit_s", "max"),
        eps_abs=("eps_abs", "max"),
    )
    return out.reset_index()


def comparison_set(
    instances: pd.DataFrame, accuracy: str
) -> tuple[set[tuple[str, int]], list[str], list[str]]:
    """The instances a profile's backends are compared on, as qpbenchmark's test set.

    Grids give backends different sizes, so the set is chosen among the
    backends' own instance sets (scenario, N): the one that maximises
    (instances in it) x (backends that ran all of it); ties go to more
    backends. Returns ``(instances, backends in the table, backends left out)``.
    """
    data = instances[instances["accuracy"] == accuracy]
    sets = {
        str(b): frozenset(zip(g["scenario"].astype(str), g["N"].astype(int), strict=True))
        for b, g in data.groupby("backend")
    }
    best: tuple[int, int, frozenset[tuple[str, int]]] = (0, 0, frozenset())
    for candidate in set(sets.values()):
        covering = sum(1 for members in sets.values() if candidate <= members)
        best = max(best, (len(candidate) * covering, covering, candidate), key=lambda t: (t[0], t[1]))
    common = set(best[2])
    inside = sorted(b for b, members in sets.items() if common and common <= members)
    return common, inside, sorted(set(sets) - set(inside))


def shgeom_table(instances: pd.DataFrame, accuracy: str, rule: str = "qpwash") -> tuple[pd.DataFrame, int]:
    """Qpbenchmark's table for one profile over its test set (see :func:`comparison_set`).

    Parameters
    ----------
    rule
        ``qpwash``: success is qpwash's verdict and every run that did not
        succeed is charged the time limit; ``qpbenchmark``: success is
        qpbenchmark's rule (``success_qpbenchmark``) and only runs whose
        backend did not say found are charged the time limit.

    Returns
    -------
    table, n_instances
        Columns ``success_pct``, ``runtime_rel`` (shm of the solve time, charged
        as the rule says, divided by the best), ``runtime_s`` (the shm in
        seconds), ``total_s`` (shm of build + setup + solve), ``primal``, ``dual``,
        ``gap`` (shm of the form's absolute residuals, failures charged the
        tolerance); and the number of instances in the test set.
    """
    if rule not in ("qpwash", "qpbenchmark"):
        raise ValueError(f"rule must be 'qpwash' or 'qpbenchmark', got {rule!r}")
    common, inside, _ = comparison_set(instances, accuracy)
    data = instances[(instances["accuracy"] == accuracy) & instances["backend"].isin(inside)]
    pairs = zip(data["scenario"].astype(str), data["N"].astype(int), strict=True)
    keyed = data[[pair in common for pair in pairs]]
    rows: dict[str, dict[str, float]] = {}
    for backend, group in keyed.groupby("backend"):
        ok = group["success" if rule == "qpwash" else "success_qpbenchmark"].to_numpy(bool)
        timed = ok if rule == "qpwash" else group["found"].to_numpy(bool)
        limit = group["time_limit_s"].to_numpy(float)
        eps = group["eps_abs"].to_numpy(float)
        row = {"success_pct": 100.0 * ok.mean()}
        row["runtime_s"] = shgeom(np.where(timed, group["solve_time_s"].fillna(0.0), limit))
        row["total_s"] = shgeom(np.where(timed, group["total_time_s"].fillna(0.0), limit))
        for key, column in (("primal", "primal_residual"), ("dual", "dual_residual"), ("gap", "duality_gap")):
            row[key] = shgeom(np.where(ok, group[column].abs().fillna(0.0), eps))
        rows[str(backend)] = row
    table = pd.DataFrame.from_dict(rows, orient="index")
    if not table.empty:
        table["runtime_rel"] = table["runtime_s"] / table["runtime_s"].min()
        table = table.sort_values(["success_pct", "runtime_rel"], ascending=[False, True])
    return table, len(common)
