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
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .reportlib import grid_meta, pyplot, run_info
from .stats import format_number, markdown_table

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
        ax.set_ylabel("fraction of steps")
        ax.set_title(f"{scenario}, horizon {horizon:g} s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_price(frame: pd.DataFrame, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for (scenario, backend, preview), group in frame.groupby(["scenario", "backend", "preview"]):
        ratio = group.groupby("horizon_s")["J_ratio"].median().sort_index()
        ax.semilogy(ratio.index, ratio.to_numpy(), "o-", label=f"{scenario}, {backend}, {preview}")
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel("horizon H [s]")
    ax.set_ylabel("J_mpc / J_offline (median over repeats)")
    ax.set_title("The price of a finite window")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_mpc_report(directory: Path, frame: pd.DataFrame) -> Path:
    """Write ``report.md``, ``latency_<scenario>.png`` and ``price.png`` for an mpc grid's table."""
    meta = grid_meta(directory)
    frame = frame.assign(backend=_backend(frame))
    header, warnings = run_info(frame)
    name = meta.get("name") or directory.name
    out = [f"# qpwash receding horizon: {name}", "", "## Which backend meets the deadline?", ""]
    keys = ["scenario", "horizon_s", "preview", "every"]
    for (scenario, horizon, preview, every), group in frame.groupby(keys):
        K = int(float(str(every)))
        ok = group[(group["infeasible_steps"] == 0) & (group["max_violation_rel"] <= 1e-6)]
        deadline = float(group["deadline_s"].max())
        if ok.empty:
            out.append(
                f"- {scenario}, H = {horizon:g} s, every {K}, {preview}: no backend ran the ride "
                "within its limits."
            )
            continue
        best = ok.sort_values("step_latency_p99_s").iloc[0]
        meets = "meets" if best["step_latency_p99_s"] <= deadline else "does not meet"
        out.append(
            f"- {scenario}, H = {horizon:g} s, every {K} sample(s), {preview} preview: "
            f"fastest by p99 step latency "
            f"**{best['backend']}**, p99 {1e3 * best['step_latency_p99_s']:.3g} ms (median "
            f"{1e3 * best['step_latency_median_s']:.3g} ms, "
            f"max {1e3 * best['step_latency_max_s']:.3g} ms): it "
            f"{meets} the {1e3 * deadline:g} ms budget on this machine "
            f"({format_number(100 * best['deadline_miss_rate'])} % of steps missed it); "
            f"J_mpc / J_offline = {best['J_ratio']:.6g}, {int(best['fallbacks'])} fallback step(s)."
        )
    out += [
        "",
        str(meta.get("description", "")),
        "",
        "Generated by `qpwash report` from `results.csv` of this directory. Latency is wall time per",
        "step in the run's process after one warm-up window: `solve` is the backend's own solve call,",
        "`step` the whole step (the window's problem and form built, the solve, the certificate of the",
        "plan, the state update). A step whose plan is not optimal or exceeds a limit falls back to the",
        "previous plan shifted (feasible by the terminal condition v = 0 after the window).",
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
        rows = []
        for _, r in at.sort_values(["horizon_s", "preview", "step_latency_p99_s"]).iterrows():
            rows.append(
                [
                    f"{r['horizon_s']:g}",
                    str(r["preview"]),
                    str(r["backend"])
                    + ("" if r["status"] != "error" else f" ({r['status']}: {r['message']})"),
                    r["steps"],
                    r["fallbacks"],
                    r["infeasible_steps"],
                    r["J_ratio"],
                    r["max_violation_rel"],
                    1e3 * r["solve_latency_median_s"],
                    1e3 * r["solve_latency_p99_s"],
                    1e3 * r["step_latency_median_s"],
                    1e3 * r["step_latency_p95_s"],
                    1e3 * r["step_latency_p99_s"],
                    1e3 * r["step_latency_max_s"],
                    100 * r["deadline_miss_rate"],
                    r["warm_start_used"],
                    r["iterations_median"],
                ]
            )
        out += [
            markdown_table(
                [
                    "H [s]",
                    "preview",
                    "backend",
                    "steps",
                    "fallbacks",
                    "infeasible",
                    "J_mpc/J_off",
                    "max rel. excess",
                    "solve median [ms]",
                    "solve p99 [ms]",
                    "step median [ms]",
                    "step p95 [ms]",
                    "step p99 [ms]",
                    "step max [ms]",
                    "missed deadline (%)",
                    "warm starts",
                    "iterations (median)",
                ],
                rows,
                "lll" + "r" * 14,
            ),
            "",
        ]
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
