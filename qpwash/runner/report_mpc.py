"""The report of an mpc grid: per-step latency against the real-time budget, and the price of a short window.

Generated from the results table alone (:data:`~qpwash.runner.results.MPC_COLUMNS`,
whose rows carry every step's latency as a JSON list):

* the verdict first: per scenario and horizon, the backend with the lowest
  99th-percentile step latency and whether it meets the budget ``K dt``;
* per scenario and horizon: steps, fallbacks, infeasible steps, J_mpc /
  J_offline, the largest relative limit excess, the solve and step latency
  distribution (median, p95, p99, max) and the deadline-miss rate;
* a latency CDF plot per scenario (log time axis, the deadline drawn), and
  J_mpc / J_offline against the horizon (the price of a finite window).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .reportlib import grid_meta, pyplot, run_info
from .stats import markdown_table

__all__ = ["write_mpc_report"]


def _latencies(row: Any, column: str = "step_latencies_s") -> np.ndarray:
    try:
        return np.asarray(json.loads(str(row[column])), dtype=float)
    except (TypeError, ValueError):
        return np.zeros(0)


def _backend(frame: pd.DataFrame) -> pd.Series:
    return frame["solver"] + " (" + frame["form"] + ", " + frame["accuracy"] + ")"


def _plot_cdf(frame: pd.DataFrame, scenario: str, path: Path) -> None:
    plt = pyplot()
    data = frame[frame["scenario"] == scenario]
    horizons = sorted(data["horizon_s"].unique())
    fig, axes = plt.subplots(1, len(horizons), figsize=(5.2 * len(horizons), 4.2), squeeze=False)
    for ax, horizon in zip(axes[0], horizons, strict=True):
        at = data[data["horizon_s"] == horizon]
        for _, row in at.iterrows():
            times = np.sort(_latencies(row))
            if times.size == 0:
                continue
            ax.semilogx(times * 1e3, np.arange(1, times.size + 1) / times.size, label=str(row["backend"]))
        deadline = float(at["deadline_s"].max()) * 1e3
        ax.axvline(deadline, color="k", linestyle="--", linewidth=1, label=f"deadline {deadline:g} ms")
        ax.set_xlabel("step latency [ms] (log)")
        _log_ms_ticks(ax.xaxis)
        ax.set_ylabel("fraction of steps")
        ax.set_title(f"{scenario}, horizon {horizon:g} s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _log_ms_ticks(axis: Any) -> None:
    """Label a log axis at 1, 2, 5 times the powers of ten, plainly, and its minor ticks not at all.

    Matplotlib's default labels the minor ticks of a log axis spanning less than
    a decade or two, and they overlap.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    axis.set_minor_formatter(NullFormatter())


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_LINES = ("-", "--", "-.", ":")


def _plot_price(frame: pd.DataFrame, path: Path) -> Any:
    """J_mpc / J_offline against H, one line per (ride, backend, preview).

    Lines that coincide (two backends with the same closed loop) must both
    show: each gets its own marker and dash, and the markers shrink from the
    first line drawn to the last, so a later one sits inside an earlier one.
    Returns the (closed) figure.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    groups = list(frame.groupby(["scenario", "backend", "preview"]))
    for i, ((scenario, backend, preview), group) in enumerate(groups):
        ratio = group.groupby("horizon_s")["J_ratio"].median().sort_index()
        ax.semilogy(
            ratio.index,
            ratio.to_numpy(),
            marker=_MARKERS[i % len(_MARKERS)],
            linestyle=_LINES[i % len(_LINES)],
            markersize=max(3.0, 10.0 - 1.5 * i),
            markerfacecolor="none" if i % 2 else None,
            label=f"{scenario}, {backend}, {preview}",
        )
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel("horizon H [s]")
    ax.set_ylabel("J_mpc / J_offline (median over repeats)")
    ax.set_title("The price of a finite window")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


_DEFAULTS = {
    "deadline_misses": math.nan,
    "emitted_excess_rel": math.nan,
    "leg_excess_m": math.nan,
    "budget_s": math.nan,
}
"""Columns that older runs lack (shown as ``-``)."""


def _with_defaults(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.assign(**{k: frame[k] if k in frame else v for k, v in _DEFAULTS.items()})


def _clean(row: Any) -> bool:
    """No fallback, no miss, nothing emitted beyond a limit (a run that predates the check is not clean)."""
    return bool(
        row["status"] != "error"
        and row["fallbacks"] == 0
        and row["deadline_misses"] == 0
        and row["emitted_excess_rel"] == 0
        and not (row["leg_excess_m"] > 0)
    )


def _verdict(scenario: str, horizon: float, preview: str, K: int, group: pd.DataFrame) -> str:
    """One line: the fastest backend (by step p99) whose run was clean, and whether it met the deadline."""
    where = f"{scenario}, H = {horizon:g} s, every {K} sample(s), {preview} preview"
    clean = group[[_clean(r) for _, r in group.iterrows()]]
    if clean.empty:
        return f"- {where}: no backend ran the ride without a fallback, a miss or an excess."
    best = clean.sort_values("step_latency_p99_s").iloc[0]
    deadline = float(best["deadline_s"])
    budget = deadline if math.isfinite(deadline) else float(best["budget_s"])
    meets = "meets" if best["step_latency_max_s"] <= budget else "does not meet"
    return (
        f"- {where}: fastest clean run (no fallback, no miss, nothing beyond a limit) by p99 step latency "
        f"**{best['backend']}**, p99 {1e3 * best['step_latency_p99_s']:.3g} ms (median "
        f"{1e3 * best['step_latency_median_s']:.3g} ms, max {1e3 * best['step_latency_max_s']:.3g} ms): "
        f"its every step {meets} the {1e3 * budget:g} ms "
        f"{'deadline' if math.isfinite(deadline) else 'control period'} on this machine; "
        f"J_mpc / J_offline = {best['J_ratio']:.6g}."
    )


def _count(value: Any) -> str:
    """A count as an integer, ``-`` if not recorded."""
    number = pd.to_numeric(value, errors="coerce")
    return "-" if pd.isna(number) else str(int(number))


def _table(group: pd.DataFrame) -> str:
    """The table of one (ride, H): a row per backend, best p99 first."""
    rows = []
    for _, r in group.sort_values("step_latency_p99_s").iterrows():
        rows.append(
            [
                str(r["backend"]) + ("" if r["status"] != "error" else f" ({r['status']}: {r['message']})"),
                _count(r["steps"]),
                _count(r["deadline_misses"]),
                _count(r["fallbacks"]),
                1e3 * r["step_latency_median_s"],
                1e3 * r["step_latency_p99_s"],
                1e3 * r["step_latency_max_s"],
                r["J_ratio"],
                r["emitted_excess_rel"],
                r["leg_excess_m"],
                1e3 * r["solve_latency_median_s"],
                1e3 * r["solve_latency_p99_s"],
                r["warm_start_used"],
                r["iterations_median"],
            ]
        )
    headers = [
        "backend",
        "steps",
        "misses",
        "fallbacks",
        "step p50 [ms]",
        "step p99 [ms]",
        "step max [ms]",
        "J_mpc/J_offline",
        "emitted excess",
        "legs [m]",
        "solve p50 [ms]",
        "solve p99 [ms]",
        "warm starts",
        "iterations (median)",
    ]
    return markdown_table(headers, rows, "l" + "r" * 13)


def write_mpc_report(directory: Path, frame: pd.DataFrame) -> Path:
    """Write ``report.md``, ``latency_<scenario>.png`` and ``price.png`` for an mpc grid's table."""
    meta = grid_meta(directory)
    frame = frame.assign(backend=_backend(frame))
    header, warnings = run_info(frame)
    name = meta.get("name") or directory.name
    out = [f"# qpwash receding horizon: {name}", "", "## Which backend meets the deadline?", ""]
    frame = _with_defaults(frame)
    keys = ["scenario", "horizon_s", "preview", "every"]
    for (scenario, horizon, preview, every), group in frame.groupby(keys):
        out.append(_verdict(str(scenario), float(str(horizon)), str(preview), int(float(str(every))), group))
    out += [
        "",
        str(meta.get("description", "")),
        "",
        "Generated by `qpwash report` from `results.csv` of this directory. Latency is wall time per",
        "step in the run's process after one warm-up window: `solve` is the backends' own solve calls,",
        "`step` the whole step from its start (every pair's window built and solved, the exact check",
        "of what each plan would emit, the state update; each plan's certificate, an audit that does",
        "not change what is emitted, is computed after the step's clock). A step whose plan",
        "came after the step's deadline emits the previous plan's next inputs (a miss); a plan that is",
        "not optimal or whose first inputs would exceed a limit falls back to the previous plan (a",
        "fallback), which is feasible by the terminal condition v = 0 after its window. `emitted excess`",
        "is the largest relative excess of a limit by what was emitted (0: every command and every",
        "platform state within its limit exactly); `legs` the exact legs' largest excess of the stroke.",
        "",
        header,
        "",
    ]
    out += [f"> **Note.** {w}" for w in warnings] + ([""] if warnings else [])
    for key, at in frame.groupby("scenario"):
        scenario = str(key)
        png = f"latency_{scenario}.png"
        _plot_cdf(frame, scenario, directory / png)
        out += [f"## {scenario}", "", f"![step latency CDF, {scenario}]({png})", ""]
        for (horizon, preview, every), group in at.groupby(["horizon_s", "preview", "every"]):
            K = int(float(str(every)))
            out += [f"### H = {float(str(horizon)):g} s, every {K} sample(s), {preview} preview", ""]
            out += [_table(group), ""]
    _plot_price(frame, directory / "price.png")
    out += [
        "## The price of a finite window",
        "",
        "![J_mpc / J_offline against the horizon](price.png)",
        "",
        "J_offline is the same backend's solve of the whole ride at once (a dense condensed backend beyond",
        "N = 2000: PIQP's on the lifted form, named in offline_status); with a horizon at least as long",
        "as the ride and perfect preview the closed loop is the offline optimum (principle of optimality).",
        "",
    ]
    notes = meta.get("notes") or []
    if notes:
        out += ["## Grid notes", "", *[f"- {n}" for n in notes], ""]
    path = directory / "report.md"
    path.write_text("\n".join(out), encoding="utf-8")
    return path
