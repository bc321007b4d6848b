"""Join qpbenchmark's and qpwash's results on the eight-QP set, run for run (issue 10).

    python experiments/qpbenchmark/qpbenchmark_compare.py results/qpbenchmark

``RESULTS_DIR`` holds ``qpbenchmark_results.csv`` (written by
``experiments/qpbenchmark/qpbenchmark_washout.py``) and ``qpwash/results.csv`` (written by
``qpwash run experiments/qpbenchmark/qpbenchmark8.toml --out RESULTS_DIR/qpwash``); any
``RESULTS_DIR/qpwash_*/results.csv`` (supplementary qpwash runs, e.g.
``experiments/qpbenchmark/qpbenchmark8_clarabel.toml``) gets a section of its own. The
script writes ``RESULTS_DIR/comparison.csv`` (one row per (problem, solver,
profile)) and ``RESULTS_DIR/comparison.md`` (the disagreements, each with its
cause, and the qpbenchmark-style summary of both tables side by side).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

EPS = {"low": 1e-3, "mid": 1e-6, "high": 1e-9}
"""qpbenchmark's tolerances (primal = dual = gap) of its low, mid and high accuracy settings."""
SHIFT = 10.0
"""Shift of qpbenchmark's shifted geometric mean (``Report``: ``shift=10.0``)."""
METRICS = ("primal_residual", "dual_residual", "duality_gap")


def shgeom(values: np.ndarray, shift: float = SHIFT) -> float:
    """Shifted geometric mean, as ``qpbenchmark.shgeom.shgeom``."""
    return float(np.exp(np.sum(np.log(values + shift)) / len(values)) - shift)


def verdict(found: pd.Series, frame: pd.DataFrame, eps: pd.Series) -> pd.Series:
    """qpbenchmark's success: found and all three residuals strictly below ``eps`` (NaN fails)."""
    ok = found.astype(bool)
    for metric in METRICS:
        ok &= frame[metric].astype(float) < eps
    return ok


def load_qpbenchmark(path: Path) -> pd.DataFrame:
    """qpbenchmark's results CSV, with its success verdict and charged runtime added."""
    df = pd.read_csv(path)
    df = df[df["settings"] != "default"].copy()
    df["profile"] = df["settings"].str.replace("_accuracy", "", regex=False)
    eps = df["profile"].map(EPS)
    df["found"] = df["found"].astype(bool)
    df["success"] = verdict(df["found"], df, eps)
    return df


def load_qpwash(path: Path) -> pd.DataFrame:
    """qpwash's results table, with its qpbenchmark-compatible verdict and charged runtime added."""
    df = pd.read_csv(path)
    df["problem"] = df["scenario"] + "_N" + df["N"].astype(str)
    df["profile"] = df["accuracy"]
    if "found" in df.columns:
        df["found"] = df["found"].astype(str).str.lower() == "true"
    else:
        df["found"] = df["backend_status"] == "optimal"
    eps = df["profile"].map(EPS)
    if "success_qpbenchmark" in df.columns:
        df["success_qpb"] = df["success_qpbenchmark"].astype(str).str.lower() == "true"
        df["success_qpb_source"] = "column success_qpbenchmark"
    else:
        df["success_qpb"] = verdict(df["found"], df, eps)
        df["success_qpb_source"] = "computed here"
    return df


def cause(row: pd.Series, limit: float) -> str:
    """One-line cause of a verdict disagreement (empty when the verdicts agree)."""
    if row["qpb_success"] == row["qpw_success_qpb"]:
        return ""
    # qpbenchmark charges the limit to a run it skipped as a known timeout (runtime 0.0, not found).
    at_limit_b = (not row["qpb_found"]) and (row["qpb_runtime"] >= 0.99 * limit or row["qpb_runtime"] == 0.0)
    at_limit_w = row["qpw_backend_status"] == "time_limit"
    if row["qpb_found"] != row["qpw_found"]:
        if at_limit_w and row["qpw_runner_event"] == "timeout":
            return (
                f"timing (legitimate): qpwash killed the run ({row['qpw_native_status']}; the backend has no"
                f" time limit, the runner kills at the limit plus grace), qpbenchmark, which never interrupts"
                f" a backend, waited and got found in {row['qpb_runtime']:.2f} s"
            )
        if at_limit_b or at_limit_w:
            side = "qpbenchmark" if at_limit_b else "qpwash"
            return (
                f"timing (legitimate): the {side} run stopped at the {limit:g} s time limit, the other "
                f"returned found in {row['qpb_runtime'] if not at_limit_b else row['qpw_solve_time_s']:.2f} s"
            )
        return (
            f"status: qpbenchmark found={row['qpb_found']}, "
            f"qpwash backend_status={row['qpw_backend_status']} "
            f"(native {row['qpw_native_status']!r})"
        )
    eps = EPS[row["profile"]]
    parts = []
    for metric in METRICS:
        b, w = row[f"qpb_{metric}"], row[f"qpw_{metric}"]
        if (b < eps) != (w < eps):
            parts.append(f"{metric}: qpbenchmark {b:.3e}, qpwash {w:.3e} (eps {eps:g})")
    return "residuals: " + "; ".join(parts)


def join(qpb: pd.DataFrame, qpw: pd.DataFrame) -> pd.DataFrame:
    """One row per (problem, solver, profile) present in either table."""
    keys = ["problem", "solver", "profile"]
    b = qpb[[*keys, "found", "success", *METRICS, "runtime"]].rename(
        columns={c: f"qpb_{c}" for c in ["found", "success", *METRICS, "runtime"]}
    )
    wcols = [
        "status",
        "backend_status",
        "native_status",
        "runner_event",
        "found",
        "success_qpb",
        "success",
        "max_violation_rel",
        *METRICS,
        "solve_time_s",
        "wall_time_s",
        "time_limit_s",
    ]
    w = qpw[[*keys, *wcols]].rename(columns={c: f"qpw_{c}" for c in wcols})
    out = b.merge(w, on=keys, how="outer", indicator=True)
    return out.sort_values(keys, key=_sort_key).reset_index(drop=True)


def _sort_key(column: pd.Series) -> pd.Series:
    if column.name == "problem":
        parts = column.str.rsplit("_N", n=1)
        return parts.str[0] + parts.str[1].str.zfill(6)
    if column.name == "profile":
        return column.map({"low": 0, "mid": 1, "high": 2})
    return column


def summary(df: pd.DataFrame, found: str, success: str, runtime: str, limit: float) -> pd.DataFrame:
    """qpbenchmark's per-solver, per-profile summary of one side of ``df``."""
    rows = []
    for (solver, profile), g in df.groupby(["solver", "profile"]):
        is_found, is_success = g[found].astype(bool), g[success].astype(bool)
        charged = np.where(is_found, g[runtime].astype(float), limit)
        rows.append(
            {
                "solver": solver,
                "profile": profile,
                "success_rate": 100.0 * is_success.mean(),
                "runtime_shgeom_s": shgeom(charged),
                "correct_rate": 100.0 * (is_found == is_success).mean(),
            }
        )
    out = pd.DataFrame(rows)
    best = out.groupby("profile")["runtime_shgeom_s"].transform("min")
    out["runtime_shgeom_rel"] = out["runtime_shgeom_s"] / best
    return out


def _rel_diff(a: pd.Series, b: pd.Series) -> pd.Series:
    a, b = a.astype(float), b.astype(float)
    return (a - b).abs() / np.maximum(np.maximum(a.abs(), b.abs()), 1e-300)


def write_markdown(path: Path, table: pd.DataFrame, side: pd.DataFrame, limit: float, source: str) -> None:
    """``comparison.md``: counts, the disagreements with causes, residual agreement, summaries."""
    matched = table["_merge"] == "both"
    n = int(matched.sum())
    dis = table[matched & (table["qpb_success"] != table["qpw_success_qpb"])]
    found_dis = table[matched & (table["qpb_found"] != table["qpw_found"])]
    both_found = table[matched & table["qpb_found"] & table["qpw_found"]]
    lines = [
        "# qpbenchmark vs qpwash on the eight-QP set",
        "",
        "Made by `python experiments/qpbenchmark/qpbenchmark_compare.py results/qpbenchmark` from",
        "`qpbenchmark_results.csv` (qpbenchmark 2.7.1 on "
        "`experiments/qpbenchmark/qpbenchmark_washout.py`) and",
        "`qpwash/results.csv` (`qpwash run experiments/qpbenchmark/qpbenchmark8.toml`).",
        "One row per run in `comparison.csv`.",
        "",
        f"- runs joined on (problem, solver, profile): **{n}**"
        f" (only in qpbenchmark: {int((table['_merge'] == 'left_only').sum())},"
        f" only in qpwash: {int((table['_merge'] == 'right_only').sum())})",
        f"- time limit: {limit:g} s on both sides (qpbenchmark's `TestSet.define_tolerances` default)",
        "- qpbenchmark's verdict: `found` and primal residual, dual residual and duality gap all `<` eps"
        " (strict, `Results.build_success_rate_df`); eps = 1e-3 / 1e-6 / 1e-9 (low / mid / high)",
        f"- qpwash's qpbenchmark-compatible verdict ({source}): found (`backend_status == 'optimal'`)"
        " and its own"
        " `primal_residual`, `dual_residual`, `duality_gap` all `<` eps",
        "- runtime charged: the backend call's time (`runtime`, `solve_time_s`) where the backend said found,"
        " the time limit otherwise",
        f"- `found` disagreements: **{len(found_dis)}**; verdict (success) disagreements: **{len(dis)}**",
        "",
        "## Verdict disagreements",
        "",
    ]
    if dis.empty:
        lines.append("None: every run has the same verdict on both sides.")
    else:
        lines.append(
            "| problem | solver | profile | qpbenchmark found / success"
            " | qpwash backend_status / verdict | cause |"
        )
        lines.append("|---|---|---|---|---|---|")
        for _, r in dis.iterrows():
            lines.append(
                f"| {r['problem']} | {r['solver']} | {r['profile']} | {r['qpb_found']} / {r['qpb_success']} |"
                f" {r['qpw_backend_status']} / {r['qpw_success_qpb']} | {r['cause']} |"
            )
    same = table[matched & (table["qpb_found"] != table["qpw_found"]) & table["agree"]]
    lines += [
        "",
        "## `found` disagreements with the same verdict",
        "",
        "| problem | solver | profile | qpbenchmark found / success / runtime [s]"
        " | qpwash backend_status / native / solve [s] |",
        "|---|---|---|---|---|",
    ]
    for _, r in same.iterrows():
        lines.append(
            f"| {r['problem']} | {r['solver']} | {r['profile']} | {r['qpb_found']} / {r['qpb_success']}"
            f" / {r['qpb_runtime']:.2f} | {r['qpw_backend_status']} / {r['qpw_native_status']}"
            f" / {r['qpw_solve_time_s']:.2f} |"
        )
    own = table[
        matched
        & (table["qpw_success"].astype(str).str.lower() != table["qpw_success_qpb"].astype(str).str.lower())
    ]
    lines += [
        "",
        "## qpwash's own `success` against its qpbenchmark-compatible verdict",
        "",
        f"{len(own)} runs differ. qpwash's `success` (`qpwash/runner/results.py`) asks"
        " `status == 'optimal'`, which is the backend's `found` downgraded to `inaccurate` by"
        " `pipeline._verified` (a recomputed limit violated by more than eps relative to the limit, or a"
        " loose relative KKT re-check); qpbenchmark asks the backend's `found` and the absolute"
        " residuals only.",
        "",
        "| problem | solver | profile | qpwash status / backend_status | max_violation_rel"
        " | primal / dual / gap | qpwash success | qpbenchmark-compatible |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for _, r in own.iterrows():
        lines.append(
            f"| {r['problem']} | {r['solver']} | {r['profile']} | {r['qpw_status']}"
            f" / {r['qpw_backend_status']} | {r['qpw_max_violation_rel']:.2e}"
            f" | {r['qpw_primal_residual']:.1e} / {r['qpw_dual_residual']:.1e}"
            f" / {r['qpw_duality_gap']:.1e} | {r['qpw_success']} | {r['qpw_success_qpb']} |"
        )
    rel = {m: _rel_diff(both_found[f"qpb_{m}"], both_found[f"qpw_{m}"]) for m in METRICS}
    lines += [
        "",
        "## Residuals where both sides say found",
        "",
        f"{len(both_found)} runs. Largest relative difference between qpbenchmark's residual (qpsolvers'"
        " `Solution` methods) and qpwash's (`qpwash/forms/standard.py`), over those runs:",
        "",
        "| metric | max relative difference | runs with relative difference > 1e-6"
        " | max absolute difference / eps |",
        "|---|---|---|---|",
    ]
    eps = both_found["profile"].map(EPS)
    for m in METRICS:
        absolute = (both_found[f"qpb_{m}"].astype(float) - both_found[f"qpw_{m}"].astype(float)).abs() / eps
        lines.append(
            f"| {m} | {rel[m].max() if len(rel[m]) else float('nan'):.2e}"
            f" | {int((rel[m] > 1e-6).sum())} | {absolute.max() if len(absolute) else float('nan'):.2e} |"
        )
    lines += [
        "",
        "## qpbenchmark-style summary, both tables side by side",
        "",
        f"Success rate [%], runtime shifted geometric mean (shift {SHIFT:g}, runs not found charged"
        f" {limit:g} s) in seconds and relative to the best solver of the profile (as qpbenchmark's report),"
        ' and the "solved return code is correct" rate [%] (found == success).',
        "",
        "| solver | profile | success qpb | success qpwash | shgeom qpb [s] | shgeom qpwash [s]"
        " | rel. qpb | rel. qpwash | correct qpb | correct qpwash |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in side.iterrows():
        lines.append(
            f"| {r['solver']} | {r['profile']} | {r['success_rate_qpb']:.1f}"
            f" | {r['success_rate_qpwash']:.1f} |"
            f" {r['runtime_shgeom_s_qpb']:.3f} | {r['runtime_shgeom_s_qpwash']:.3f} |"
            f" {r['runtime_shgeom_rel_qpb']:.1f} | {r['runtime_shgeom_rel_qpwash']:.1f} |"
            f" {r['correct_rate_qpb']:.1f} | {r['correct_rate_qpwash']:.1f} |"
        )
    lines += [
        "",
        "## All runs",
        "",
        "| problem | solver | profile | qpb found | qpb success | qpb runtime [s]"
        " | qpwash status | qpwash backend_status | qpwash verdict | qpwash solve [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table[matched].iterrows():
        lines.append(
            f"| {r['problem']} | {r['solver']} | {r['profile']} | {r['qpb_found']} | {r['qpb_success']} |"
            f" {r['qpb_runtime']:.3f} | {r['qpw_status']} | {r['qpw_backend_status']}"
            f" | {r['qpw_success_qpb']} |"
            f" {r['qpw_solve_time_s']:.3f} |"
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def supplement_lines(directory: Path, qpb: pd.DataFrame, table: pd.DataFrame, limit: float) -> list[str]:
    """Sections for the supplementary qpwash runs in ``directory/qpwash_*/results.csv``, if any.

    Each supplement reruns some runs with other runner settings (its grid says
    which and why); its verdicts are set against qpbenchmark's and the main run's.
    """
    lines: list[str] = []
    for path in sorted(directory.glob("qpwash_*/results.csv")):
        sup = join(qpb, load_qpwash(path))
        sup = sup[sup["_merge"] == "both"].copy()
        sup["cause"] = [cause(r, limit) for _, r in sup.iterrows()]
        main_verdict = table.set_index(["problem", "solver", "profile"])["qpw_success_qpb"]
        agree = int((sup["qpb_success"] == sup["qpw_success_qpb"]).sum())
        lines += [
            "",
            f"## Supplement: `{path.parent.name}`",
            "",
            f"{len(sup)} runs rerun by qpwash (grid `{_grid_name(path)}`); verdicts equal to qpbenchmark's:"
            f" {agree} of {len(sup)}.",
            "",
            "| problem | solver | profile | qpb found / success / runtime [s] | main run verdict"
            " | supplement backend_status / verdict / solve [s] | cause |",
            "|---|---|---|---|---|---|---|",
        ]
        for _, r in sup.iterrows():
            key = (r["problem"], r["solver"], r["profile"])
            lines.append(
                f"| {r['problem']} | {r['solver']} | {r['profile']} | {r['qpb_found']} / {r['qpb_success']}"
                f" / {r['qpb_runtime']:.2f} | {main_verdict.get(key, '')} | {r['qpw_backend_status']}"
                f" / {r['qpw_success_qpb']} / {r['qpw_solve_time_s']:.2f} | {r['cause']} |"
            )
    return lines


def _grid_name(path: Path) -> str:
    frame = pd.read_csv(path, usecols=["grid"])
    return str(frame["grid"].iloc[0]) if len(frame) else ""


def main(argv: list[str] | None = None) -> int:
    """Write ``comparison.csv`` and ``comparison.md`` into ``RESULTS_DIR`` (the one argument)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    directory = Path(argv[0])
    qpb = load_qpbenchmark(directory / "qpbenchmark_results.csv")
    qpw = load_qpwash(directory / "qpwash" / "results.csv")
    limits = qpw["time_limit_s"].dropna().unique()
    if len(limits) != 1:
        raise SystemExit(f"qpwash table has time limits {limits}, expected one")
    limit = float(limits[0])
    table = join(qpb, qpw)
    matched = table["_merge"] == "both"
    table["qpb_charged_runtime_s"] = np.where(table["qpb_found"] == True, table["qpb_runtime"], limit)  # noqa: E712
    table["qpw_charged_runtime_s"] = np.where(table["qpw_found"] == True, table["qpw_solve_time_s"], limit)  # noqa: E712
    table["agree"] = table["qpb_success"] == table["qpw_success_qpb"]
    table["cause"] = [
        cause(r, limit) if m else "" for (_, r), m in zip(table.iterrows(), matched, strict=True)
    ]
    table.loc[~matched, "cause"] = "run missing on one side"
    table.drop(columns="_merge").to_csv(directory / "comparison.csv", index=False)

    both = table[matched]
    sb = summary(both, "qpb_found", "qpb_success", "qpb_runtime", limit)
    sw = summary(both, "qpw_found", "qpw_success_qpb", "qpw_solve_time_s", limit)
    side = sb.merge(sw, on=["solver", "profile"], suffixes=("_qpb", "_qpwash"))
    side = side.sort_values(["solver", "profile"], key=_sort_key)
    write_markdown(directory / "comparison.md", table, side, limit, qpw["success_qpb_source"].iloc[0])
    extra = supplement_lines(directory, qpb, table, limit)
    if extra:
        with (directory / "comparison.md").open("a", encoding="utf-8") as fh:
            fh.write("\n".join(extra) + "\n")
    n_dis = int((matched & ~table["agree"]).sum())
    print(
        f"{int(matched.sum())} runs joined, {n_dis} verdict disagreements;"
        f" wrote {directory}/comparison.{{csv,md}}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
