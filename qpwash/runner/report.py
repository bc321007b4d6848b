"""``qpwash report DIR``: a Markdown report and PNG plots generated from the results table alone.

For a solver grid (layout after qpbenchmark's reports):

* run information (CPU, versions, git revision, load of the machine);
* per accuracy profile, over the instances (scenario, N) that every backend
  ran: success rate and shifted geometric means (shift 10) of the runtime and
  of the residuals, a failure charged the time limit or the tolerance, the
  runtime normalised by the best backend (1.0 = best) and in seconds;
* per backend and form, time and memory against N on log-log axes with
  fitted slopes (medians over repeats and scenarios of successful runs);
* cost gap and limit violations, failures with their messages, exclusions.

A Table 1 grid gets the report of :mod:`qpwash.runner.report_table1`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..solvers import PROFILES
from .aggregate import comparison_set, instance_table, shgeom_table
from .reportlib import grid_meta, pyplot, run_info
from .results import load_results, table_kind
from .stats import SHIFT, fit_slope, format_number, markdown_table

__all__ = ["write_report", "write_solver_report"]

_ORDER = {"low": 0, "mid": 1, "high": 2}


def _accuracies(frame: pd.DataFrame) -> list[str]:
    return sorted(frame["accuracy"].unique(), key=lambda a: (_ORDER.get(a, 9), a))


def _scaling(instances: pd.DataFrame) -> pd.DataFrame:
    """Per (backend, accuracy, N): medians over scenarios of successful instances."""
    ok = instances[instances["success"]]
    return (
        ok.groupby(["backend", "accuracy", "N"])
        .agg(
            total_time_s=("total_time_s", "median"),
            solve_time_s=("solve_time_s", "median"),
            memory_mb=("memory_mb", "median"),
            peak_rss_mb=("peak_rss_mb", "median"),
        )
        .reset_index()
    )


def _scenarios_by_size(frame: pd.DataFrame) -> str:
    """``"N = 200-400: a, b; N = 1000-100000: b"`` when the scenarios differ between sizes, else ``""``."""
    by_size = frame.groupby("N")["scenario"].agg(lambda s: ", ".join(sorted(set(map(str, s)))))
    if by_size.nunique() < 2:
        return ""
    spans: dict[str, list[int]] = {}
    for N, names in by_size.items():
        spans.setdefault(str(names), []).append(int(str(N)))
    ordered = sorted(spans.items(), key=lambda item: min(item[1]))
    return "; ".join(
        f"N = {min(v)}" + (f"-{max(v)}" if len(v) > 1 else "") + f": {names}" for names, v in ordered
    )


def _plot_scaling(scaling: pd.DataFrame, accuracy: str, path: Path) -> None:
    plt = pyplot()
    data = scaling[scaling["accuracy"] == accuracy]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for backend, group in data.groupby("backend"):
        group = group.sort_values("N")
        axes[0].loglog(group["N"], group["total_time_s"], "o-", label=str(backend))
        axes[1].loglog(group["N"], group["memory_mb"].clip(lower=0.1), "o-", label=str(backend))
    axes[0].set_ylabel("build + setup + solve time [s] (median)")
    axes[1].set_ylabel("peak RSS above the import baseline [MiB] (median)")
    for ax in axes:
        ax.set_xlabel("N (samples)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Successful runs, accuracy {accuracy}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _slope_rows(scaling: pd.DataFrame, accuracy: str) -> list[list[Any]]:
    rows = []
    data = scaling[scaling["accuracy"] == accuracy]
    for backend, group in data.groupby("backend"):
        group = group.sort_values("N")
        largest = group.iloc[-1]
        rows.append(
            [
                str(backend),
                f"{int(group['N'].min())}-{int(group['N'].max())}",
                len(group),
                fit_slope(group["N"], group["total_time_s"]).text(),
                fit_slope(group["N"], group["total_time_s"], last=3, min_points=3).text(),
                fit_slope(group["N"], group["memory_mb"]).text(),
                largest["total_time_s"],
                largest["peak_rss_mb"],
            ]
        )
    return rows


def _why(row: Any) -> str:
    """Why a run with status ``optimal`` is not a success: the residuals above the tolerance."""
    eps = float(row["eps_abs"])
    over = [
        f"{label} {format_number(row[column], 2)}"
        for label, column in (
            ("primal res.", "primal_residual"),
            ("dual res.", "dual_residual"),
            ("gap", "duality_gap"),
        )
        if not float(row[column]) < eps
    ]
    return ", ".join(over) + f" >= {eps:g}" if over else ""


def _failures(frame: pd.DataFrame) -> list[list[Any]]:
    bad = frame[~frame["success"]].copy()
    bad["backend"] = bad["solver"] + " (" + bad["form"] + ")"
    bad["why"] = [_why(r) if r["status"] == "optimal" else "" for r in bad.to_dict("records")]
    rows = []
    for (backend, accuracy, status, event), group in bad.groupby(
        ["backend", "accuracy", "status", "runner_event"], dropna=False
    ):
        sizes = ", ".join(str(int(n)) for n in sorted(group["N"].unique()))
        message = next((str(m) for m in group["message"] if str(m) not in ("", "nan")), "")
        message = message or next((str(m) for m in group["why"] if m), "")
        native = next((str(m) for m in group["native_status"] if str(m) not in ("", "nan")), "")
        rows.append(
            [
                str(backend),
                str(accuracy),
                str(status),
                str(event) or "-",
                len(group),
                sizes,
                (native + (": " + message if message else ""))[:160].replace("|", "/"),
            ]
        )
    return rows


def _quality_rows(frame: pd.DataFrame) -> list[list[Any]]:
    data = frame.assign(backend=frame["solver"] + " (" + frame["form"] + ")")
    rows = []
    for (backend, accuracy), group in data.groupby(["backend", "accuracy"]):
        ok = group[group["success"]]
        has = group[group["cost"].notna()]
        rows.append(
            [
                str(backend),
                str(accuracy),
                f"{len(ok)}/{len(group)}",
                ok["cost_rel_gap"].abs().max() if len(ok) else np.nan,
                has["cost_rel_gap"].abs().max() if len(has) else np.nan,
                has["max_violation_rel"].max() if len(has) else np.nan,
            ]
        )
    return rows


def write_solver_report(directory: Path, frame: pd.DataFrame) -> Path:
    """Write ``report.md`` and ``scaling_<accuracy>.png`` for a solver grid's table."""
    meta = grid_meta(directory)
    name = meta.get("name") or (frame["grid"].iloc[0] if len(frame) else directory.name)
    header, warnings = run_info(frame)
    instances = instance_table(frame)
    scaling = _scaling(instances)
    out: list[str] = [f"# qpwash solver comparison: {name}", ""]
    if meta.get("description"):
        out += [str(meta["description"]), ""]
    out += [
        "Generated by `qpwash report` from `results.csv` of this directory; every number below comes",
        "from that table.",
        "",
        header,
        "",
    ]
    out += [f"> **Note.** {w}" for w in warnings] + ([""] if warnings else [])
    n_instances = frame.groupby(["scenario", "N"]).ngroups
    out += [
        f"{len(frame)} runs: {frame['scenario'].nunique()} scenario(s), N = "
        + ", ".join(str(int(n)) for n in sorted(frame["N"].unique()))
        + f" ({n_instances} instances), {frame.groupby(['solver', 'form']).ngroups} backend/form pairs, "
        + f"accuracy {', '.join(_accuracies(frame))}.",
        "",
        "## Results by settings",
        "",
        "As qpbenchmark: a run **succeeds** when the backend reports success, the recomputed limits hold",
        "within the profile's tolerance (else the status is `inaccurate`), and the primal residual, dual",
        "residual and duality gap are all below the tolerance. An instance (scenario, N) succeeds when",
        "every repeat does; its times are medians over repeats. Shifted geometric means (shm, shift",
        f"{SHIFT:g}) are taken over a profile's test set (one backend's set of instances, the one that the",
        "most backends ran all of), a failure charged the time limit (runtime) or the tolerance",
        "(residuals, shown as absolute values); `x best` divides the runtime by the best backend's",
        "(1.0 = best). Runtime is the backend's solve time; total adds building the QP form",
        "and the adapter's set-up.",
        "",
    ]
    for accuracy in _accuracies(frame):
        table, n_common = shgeom_table(instances, accuracy)
        _, _, left_out = comparison_set(instances, accuracy)
        eps = PROFILES[accuracy].eps_abs if accuracy in PROFILES else float("nan")
        out += [f"### {accuracy} accuracy (tolerance {eps:g})", ""]
        if table.empty or n_common == 0:
            out += ["No test set for this profile; see the per-backend table.", ""]
        else:
            out += [f"Test set: {n_common} instance(s), those run by the backends below:", ""]
            rows = [
                [
                    b,
                    r["success_pct"],
                    r["runtime_rel"],
                    r["runtime_s"],
                    r["total_s"],
                    r["primal"],
                    r["dual"],
                    r["gap"],
                ]
                for b, r in table.iterrows()
            ]
            out += [
                markdown_table(
                    [
                        "backend (form)",
                        "success (%)",
                        "runtime (x best)",
                        "runtime shm [s]",
                        "total shm [s]",
                        "primal res. shm",
                        "dual res. shm",
                        "gap shm",
                    ],
                    rows,
                ),
                "",
            ]
            if left_out:
                out += [f"Not in this table (did not run the whole test set): {', '.join(left_out)}.", ""]
        data = instances[instances["accuracy"] == accuracy]
        own = []
        for backend, group in data.groupby("backend"):
            ok = group[group["success"]]
            own.append(
                [
                    str(backend),
                    len(group),
                    100.0 * group["success"].mean(),
                    int(group["N"].max()),
                    int(ok["N"].max()) if len(ok) else np.nan,
                ]
            )
        out += [
            "All instances of each backend:",
            "",
            markdown_table(
                ["backend (form)", "instances", "success (%)", "largest N run", "largest N solved"], own
            ),
            "",
        ]
    out += [
        "## Scaling with N",
        "",
        "Medians over repeats and scenarios of the successful runs. Time is build + setup + solve;",
        "memory is the child process's peak RSS above its RSS after imports (`peak_rss_mb -",
        "baseline_rss_mb`). Slopes are least-squares fits of log10(value) on log10(N) (± standard",
        "error), over all sizes and over the 3 largest.",
        "",
    ]
    mixed = _scenarios_by_size(frame)
    if mixed:
        out += [
            "The scenarios differ between sizes, so these medians mix them: " + mixed + ".",
            "",
        ]
    for accuracy in _accuracies(frame):
        png = f"scaling_{accuracy}.png"
        if scaling[scaling["accuracy"] == accuracy].empty:
            continue
        _plot_scaling(scaling, accuracy, directory / png)
        out += [f"### {accuracy} accuracy", "", f"![time and memory against N, {accuracy}]({png})", ""]
        out += [
            markdown_table(
                [
                    "backend (form)",
                    "N solved",
                    "sizes",
                    "time slope",
                    "time slope (3 largest)",
                    "memory slope",
                    "time at largest N [s]",
                    "peak RSS at largest N [MiB]",
                ],
                _slope_rows(scaling, accuracy),
            ),
            "",
        ]
    out += [
        "## Cost and limits",
        "",
        "`cost_rel_gap` is (J - J_best) / J_best with J recomputed by simulation and J_best the lowest J of",
        "a successful run of the same scenario and N (any profile); the violation is the largest excess over",
        "a limit, relative to the limit.",
        "",
        markdown_table(
            [
                "backend (form)",
                "accuracy",
                "successful runs",
                "max abs cost gap (successful)",
                "max abs cost gap (any solution)",
                "max relative violation",
            ],
            _quality_rows(frame),
        ),
        "",
        "## Runs that did not succeed",
        "",
        "Grouped by status; `backend said` is the backend's own status and message, or, for an `optimal`",
        "run, the residuals that were not below the tolerance.",
        "",
    ]
    failures = _failures(frame)
    out += (
        [
            markdown_table(
                ["backend (form)", "accuracy", "status", "runner event", "runs", "N", "backend said"],
                failures,
                "lllrrll",
            ),
            "",
        ]
        if failures
        else ["Every run succeeded.", ""]
    )
    notes = meta.get("notes") or []
    excluded = meta.get("excluded") or []
    if notes or excluded:
        out += ["## Grid notes and exclusions", ""]
        out += [f"- {n}" for n in notes]
        out += [f"- excluded {', '.join(e['solvers'])}: {e['reason']}" for e in excluded]
        out += [""]
    limits = ", ".join(f"{v:g}" for v in sorted(frame["time_limit_s"].dropna().unique()))
    memory = ", ".join(f"{v:g}" for v in sorted(frame["memory_limit_gb"].dropna().unique()))
    out += [
        "## Settings",
        "",
        markdown_table(
            ["profile", "eps_abs (primal, dual, gap)", "eps_rel"],
            [[p.name, p.eps_abs, p.eps_rel] for p in PROFILES.values()],
        ),
        "",
        f"Time limit per run: {limits} s (passed to the backend; the child is killed after the grace).",
        f"Memory limit per run: {memory} GB of address space above the child's import baseline.",
        "",
    ]
    path = directory / "report.md"
    path.write_text("\n".join(out), encoding="utf-8")
    return path


def write_report(directory: str | Path) -> Path:
    """Write the report of a results directory (solver or Table 1 grid); return its path."""
    directory = Path(directory)
    frame = load_results(directory)
    if table_kind(frame) == "table1":
        from .report_table1 import write_table1_report

        return write_table1_report(directory, frame)
    return write_solver_report(directory, frame)
