"""Pieces shared by the two reports: the run-information header and the plotting set-up."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .stats import format_number, markdown_table

__all__ = ["grid_meta", "pyplot", "run_info", "unique_text"]


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def grid_meta(directory: Path) -> dict[str, Any]:
    """``grid.json`` written by ``qpwash run`` (description, notes, exclusions), or ``{}``."""
    try:
        data = json.loads((directory / "grid.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def unique_text(series: pd.Series) -> str:
    """The distinct non-empty values of a text column, sorted, joined by a semicolon and a space."""
    values = [str(v) for v in pd.unique(series.dropna()) if str(v) not in ("", "nan")]
    return "; ".join(sorted(values)) if values else "-"


def run_info(frame: pd.DataFrame) -> tuple[str, list[str]]:
    """The header table of a report, and warnings about how the runs were made.

    Everything comes from the table's own columns: CPU, versions, git revision,
    dates, the executor, the number of jobs at a time and the load average of
    the machine when each run started.
    """
    started = pd.to_datetime(frame["started_at"].replace("", np.nan), errors="coerce", utc=True).dropna()
    dates = f"{started.min():%Y-%m-%d %H:%M} to {started.max():%Y-%m-%d %H:%M} UTC" if len(started) else "-"
    load = pd.to_numeric(frame["load_avg_1m"], errors="coerce").dropna()
    cpus = pd.to_numeric(frame["n_cpus"], errors="coerce").dropna()
    n_cpus = int(cpus.max()) if len(cpus) else 0
    jobs = pd.to_numeric(frame["jobs"], errors="coerce").dropna()
    threads = pd.to_numeric(frame["threads"], errors="coerce")
    thread_text = ", ".join(
        sorted({"library default" if np.isnan(t) else str(int(t)) for t in threads.to_numpy(float)})
    )
    load_text = (
        f"median {load.median():.2f}, max {load.max():.2f} (1-min load average when each run started)"
        if len(load)
        else "-"
    )
    wall = pd.to_numeric(frame["wall_time_s"], errors="coerce")
    if "step" in frame.columns:  # Table 1: one child per (method, N, repeat), several step rows
        wall = wall.groupby([frame["method"], frame["N"], frame["repeat"]]).max()
    rows = [
        ["rows", str(len(frame))],
        ["runs made", dates],
        ["time in child processes", f"{wall.sum():.0f} s (sum of the runs' wall times)"],
        ["CPU", unique_text(frame["cpu"])],
        ["instruction set", unique_text(frame["cpu_isa"]) if "cpu_isa" in frame else "not recorded"],
        ["PIQP build", unique_text(frame["piqp_build"]) if "piqp_build" in frame else "not recorded"],
        ["host", unique_text(frame["host"])],
        ["executor", unique_text(frame["executor"])],
        ["runs at a time", unique_text(jobs.astype(int).astype(str)) if len(jobs) else "-"],
        ["BLAS threads per run", thread_text or "-"],
        ["machine load", load_text],
        ["git revision", unique_text(frame["git_revision"])],
        ["versions", unique_text(frame["versions"])],
    ]
    warnings = []
    if len(load) and n_cpus and load.median() > 0.5 * n_cpus:
        warnings.append(
            f"The machine was shared: the median load average when the runs started was "
            f"{load.median():.2f} on {n_cpus} cores (max {load.max():.2f}), so other work competed "
            "for the CPU. Timings are indicative; rerun the grid on a quiet machine for final figures."
        )
    if len(jobs) and jobs.max() > 1:
        warnings.append(f"Up to {int(jobs.max())} runs went at a time, so runs competed with each other.")
    return markdown_table(["", ""], rows, "ll"), warnings


def fmt(value: Any, digits: int = 3) -> str:
    """Shorthand for :func:`~qpwash.runner.stats.format_number`."""
    return format_number(value, digits)
