"""``qpwash report DIR``: a Markdown report and PNG plots generated from the results table alone.

For a solver grid (layout after qpbenchmark's reports):

* the verdict first: per profile and size, the fastest backend that
  succeeded on every instance it was compared on (backends compared on the
  instances all of them ran, :mod:`qpwash.runner.verdict`), the others with
  their slow-down and the reason each failed one failed;
* run information (CPU, versions, git revision, load of the machine);
* per profile and size: success, shifted geometric mean (shift 10) of the
  runtime, memory, reasons;
* the qpbenchmark-compatible table (its success rule and time charging) and
  how often a backend's "solved" is correct, by both rules;
* claims of optimality that disagree, and which one the certified bound
  shows wrong;
* per backend and form, time and memory against N on log-log axes with
  fitted slopes (medians over repeats and scenarios of successful runs);
* cost gap and limit violations, failures with their reasons, exclusions.

A Table 1 grid gets the report of :mod:`qpwash.runner.report_table1`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..solvers import PROFILES
from .aggregate import comparison_set, instance_table, shgeom_table
from .reportlib import grid_meta, pyplot, run_info
from .results import load_results, table_kind
from .stats import SHIFT, fit_slope, format_number, markdown_table
from .verdict import disagreements, failure_reason, rank_at, return_code_table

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
        ax.legend(fontsize=7, loc="upper left")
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
                largest["memory_mb"],
                largest["peak_rss_mb"],
            ]
        )
    return rows


def _failures(frame: pd.DataFrame) -> list[list[Any]]:
    bad = frame[~frame["success"]].copy()
    bad["backend"] = bad["solver"] + " (" + bad["form"] + ")"
    bad["why"] = [failure_reason(r) for r in bad.to_dict("records")]
    rows = []
    for (backend, accuracy, status, event), group in bad.groupby(
        ["backend", "accuracy", "status", "runner_event"], dropna=False
    ):
        sizes = ", ".join(str(int(n)) for n in sorted(group["N"].unique()))
        why = next((str(m) for m in group["why"] if m), "")
        rows.append(
            [
                str(backend),
                str(accuracy),
                str(status),
                str(event) or "-",
                len(group),
                sizes,
                why[:200].replace("|", "/"),
            ]
        )
    return rows


def _verdict_lines(frame: pd.DataFrame) -> list[str]:
    """The report's first lines: per profile, per size (largest first), the fastest reliable backend."""
    lines = []
    for accuracy in _accuracies(frame):
        eps = PROFILES[accuracy].eps_abs if accuracy in PROFILES else float("nan")
        sizes = sorted(frame.loc[frame["accuracy"] == accuracy, "N"].unique(), reverse=True)
        lines.append(f"- **{accuracy}** (tolerance {eps:g}), fastest that succeeded on every instance:")
        for N in sizes:
            lines.append(f"  - {rank_at(frame, accuracy, int(N)).line()}")
    return lines


def _size_tables(frame: pd.DataFrame, accuracy: str) -> list[str]:
    out = []
    for N in sorted(frame.loc[frame["accuracy"] == accuracy, "N"].unique()):
        ranking = rank_at(frame, accuracy, int(N))
        best = ranking.winners[0].runtime_shm_s if ranking.winners else math.nan
        rows = [
            [
                r.backend,
                f"{r.succeeded}/{r.instances}",
                r.runtime_shm_s,
                r.runtime_shm_s / best if r.all_succeeded and best > 0 else math.nan,
                r.total_median_s,
                r.memory_mb,
                r.reason.replace("|", "/")[:160] or "-",
            ]
            for r in (*ranking.winners, *ranking.rejected)
        ]
        out += [f"N = {int(N)}, instances compared: {', '.join(ranking.common) or '-'}", ""]
        out += [
            markdown_table(
                [
                    "backend (form)",
                    "succeeded",
                    "runtime shm [s]",
                    "x best",
                    "median total [s]",
                    "peak RSS above baseline [MiB]",
                    "why not",
                ],
                rows,
                "lrrrrrl",
            ),
            "",
        ]
        if ranking.left_out:
            out += [
                "Not run (left out of the comparison for everybody): "
                + "; ".join(f"{b}: {', '.join(s)}" for b, s in sorted(ranking.left_out.items()))
                + ".",
                "",
            ]
    return out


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
                has["cost_gap_cert"].max() if len(has) else np.nan,
                has["max_violation_rel"].max() if len(has) else np.nan,
                ok["stationarity_rel"].max() if len(ok) else np.nan,
                ok["gap_rel"].max() if len(ok) else np.nan,
            ]
        )
    return rows


def _qpbenchmark_section(frame: pd.DataFrame, instances: pd.DataFrame) -> list[str]:
    out = [
        "## qpbenchmark-compatible comparison",
        "",
        "To set these numbers beside published qpbenchmark results, this section uses qpbenchmark's",
        "own rule: a run succeeds when the backend says found and the primal residual, dual residual and",
        "duality gap **of the form it solved** (absolute, qpsolvers' formulas, infinite bounds ignored) are",
        "all below the tolerance; only a run whose backend did not say found is charged the time limit.",
        "qpwash's verdict (the rest of this report) is stricter and the same for every form: the limits are",
        "recomputed by simulation, the dual residual and the gap are computed in the physical variables",
        "(simulator input and limit rows) with multipliers mapped from the form, and they are relative (to",
        "the size of the gradient's terms and to max(1, |J|)), so that a form whose matrices grow like N^2",
        "(the operator form) is not failed for its scale; every run that did not succeed is charged the",
        "time limit. Shifted geometric means (shift "
        f"{SHIFT:g}) over the test set (one backend's instance set, the one that",
        "the most backends ran all of).",
        "",
    ]
    for accuracy in _accuracies(frame):
        table, n_common = shgeom_table(instances, accuracy, rule="qpbenchmark")
        ours, _ = shgeom_table(instances, accuracy, rule="qpwash")
        _, _, left_out = comparison_set(instances, accuracy)
        out += [f"### {accuracy}", ""]
        if table.empty or n_common == 0:
            out += ["No test set for this profile.", ""]
            continue
        rows = [
            [
                b,
                r["success_pct"],
                r["runtime_rel"],
                r["runtime_s"],
                ours["success_pct"].get(b, math.nan),
                ours["runtime_s"].get(b, math.nan),
                r["primal"],
                r["dual"],
                r["gap"],
            ]
            for b, r in table.iterrows()
        ]
        out += [
            f"Test set: {n_common} instance(s).",
            "",
            markdown_table(
                [
                    "backend (form)",
                    "success, qpbenchmark (%)",
                    "runtime (x best)",
                    "runtime shm [s]",
                    "success, qpwash (%)",
                    "runtime shm, qpwash [s]",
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
    codes = return_code_table(frame)
    out += [
        '### How often a backend\'s "solved" is correct',
        "",
        "Among the runs whose backend said found: the share that passes qpbenchmark's rule and the share",
        "that passes qpwash's.",
        "",
        markdown_table(
            [
                "backend (form)",
                "accuracy",
                "runs",
                "said found",
                "correct, qpbenchmark (%)",
                "correct, qpwash (%)",
            ],
            [
                [
                    r["backend"],
                    r["accuracy"],
                    r["runs"],
                    r["found"],
                    r["correct_qpbenchmark_pct"],
                    r["correct_qpwash_pct"],
                ]
                for r in codes.to_dict("records")
            ],
            "llrrrr",
        ),
        "",
    ]
    return out


def _disagreement_section(frame: pd.DataFrame) -> list[str]:
    flagged = disagreements(frame)
    out = [
        "## Claims of optimality that disagree",
        "",
        "Instances where two runs that both say optimal (limits met) differ in cost by more than the",
        "looser tolerance relative to max(1, |J|); the instance's best certified lower bound (the",
        "largest over its runs) decides which claim is wrong.",
        "",
    ]
    if not flagged:
        return [*out, "None.", ""]
    for item in flagged:
        out.append(
            f"- {item['scenario']}, N = {item['N']}: costs spread {format_number(item['spread_rel'], 2)}"
            f" (relative); best certified lower bound {item['best_lower_bound']:.10g}."
        )
        out += [f"  - {claim}" for claim in item["claims"]]
    return [*out, ""]


def write_solver_report(directory: Path, frame: pd.DataFrame) -> Path:
    """Write ``report.md`` and ``scaling_<accuracy>.png`` for a solver grid's table."""
    meta = grid_meta(directory)
    name = meta.get("name") or (frame["grid"].iloc[0] if len(frame) else directory.name)
    header, warnings = run_info(frame)
    instances = instance_table(frame)
    scaling = _scaling(instances)
    n_instances = frame.groupby(["scenario", "N"]).ngroups
    out: list[str] = [f"# qpwash solver comparison: {name}", ""]
    out += ["## Which backend?", ""]
    out += _verdict_lines(frame)
    out += [
        "",
        "Backends are compared at each size on the instances (scenarios) that all of them ran there; an",
        "instance a backend did not run is left out for everybody, never counted as a success. Time is the",
        "shifted geometric mean of the solve time over those instances (medians over repeats).",
        "",
    ]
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
    out += [
        f"{len(frame)} runs: {frame['scenario'].nunique()} scenario(s), N = "
        + ", ".join(str(int(n)) for n in sorted(frame["N"].unique()))
        + f" ({n_instances} instances), {frame.groupby(['solver', 'form']).ngroups} backend/form pairs, "
        + f"accuracy {', '.join(_accuracies(frame))}.",
        "",
        "## How a run is judged",
        "",
        "One yardstick, the same computation whatever form the backend took (`qpwash/certificate.py`):",
        "the answer is mapped back to the simulator input u and its multipliers onto the physical limit",
        "rows (rate, acceleration, angle, velocity, displacement at every sample; the lifted form's",
        "equality multipliers eliminated). A run **succeeds** at a profile with tolerance eps when the",
        "backend says optimal and (1) the largest limit excess relative to its limit, (2) the dual",
        "residual ||grad J(u) + C' lambda||_inf (grad J by the state-space adjoint with compensated sums)",
        "relative to the size of its terms, and (3) the duality gap |complementarity + r'u| relative to",
        "max(1, |J|) are all at most eps. A run without multipliers is judged on (1) and on its cost",
        "against the instance's best certified lower bound. Every run also carries a certified lower",
        "bound on the optimum (weak duality with the residual accounted for); the table's",
        "`cost_gap_cert` is a run's cost above the best such bound of its instance.",
        "",
        "## Results per profile and size",
        "",
    ]
    for accuracy in _accuracies(frame):
        eps = PROFILES[accuracy].eps_abs if accuracy in PROFILES else float("nan")
        out += [f"### {accuracy} accuracy (tolerance {eps:g})", ""]
        out += _size_tables(frame, accuracy)
    out += _qpbenchmark_section(frame, instances)
    out += _disagreement_section(frame)
    out += [
        "## Scaling with N",
        "",
        "Medians over repeats and scenarios of the successful runs. Time is build + setup + solve;",
        "memory is the child process's peak RSS above its RSS after imports (`peak_rss_mb -",
        "baseline_rss_mb`), in the tables and in the plots alike; the absolute peak RSS is given beside",
        "it. Slopes are least-squares fits of log10(value) on log10(N) (± standard error), over all",
        "sizes and over the 3 largest.",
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
                    "peak RSS above baseline at largest N [MiB]",
                    "peak RSS at largest N [MiB]",
                ],
                _slope_rows(scaling, accuracy),
            ),
            "",
        ]
    out += [
        "## Cost, limits and certificates",
        "",
        "`cost_rel_gap` is (J - J_best) / J_best with J recomputed by simulation and J_best the lowest J of",
        "a successful run of the same scenario and N (strictest profile with a success); `cost_gap_cert` is",
        "(J - L) / max(1, |J|) with L the instance's best certified lower bound; the violation is the",
        "largest excess over a limit, relative to the limit; the dual residual and gap are qpwash's",
        "relative measures.",
        "",
        markdown_table(
            [
                "backend (form)",
                "accuracy",
                "successful runs",
                "max abs cost gap (successful)",
                "max abs cost gap (any solution)",
                "max cost above certified bound",
                "max relative violation",
                "max rel. dual residual (successful)",
                "max rel. gap (successful)",
            ],
            _quality_rows(frame),
        ),
        "",
        "## Runs that did not succeed",
        "",
        "Grouped by status; the reason is the first measure that failed, with its number and the",
        "tolerance, or the backend's own status and message.",
        "",
    ]
    failures = _failures(frame)
    out += (
        [
            markdown_table(
                ["backend (form)", "accuracy", "status", "runner event", "runs", "N", "why"],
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
    if table_kind(frame) == "mpc":
        from .report_mpc import write_mpc_report

        return write_mpc_report(directory, frame)
    return write_solver_report(directory, frame)
