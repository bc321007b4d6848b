"""The report of a Table 1 grid: measured exponents beside the paper's, from the table alone."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .reportlib import grid_meta, pyplot, run_info
from .stats import Slope, fit_slope, markdown_table, reference_slope
from .table1 import PAPER, STEPS

__all__ = ["table1_medians", "table1_slopes", "write_table1_report"]

_METHOD_TITLE = {"condensed-dense": "existing (Sec. 3.1, dense H)", "operator": "proposed (Sec. 3.2, FFT)"}
_STEP_TITLE = {
    "prestep": "pre-step (form H)",
    "H_product": "product with H (steps 2, 3, 5, 6)",
    "F_product": "product with F (step 5)",
}
_PAPER_STORAGE_FOR = {"O(N^2)": "O(N^2)", "O(N)": "O(N)"}


def table1_medians(frame: pd.DataFrame) -> pd.DataFrame:
    """Medians over repeats per (method, step, N) of the successful step rows."""
    ok = frame[frame["status"] == "ok"]
    return (
        ok.groupby(["method", "step", "N"])
        .agg(
            time_s=("time_s", "median"),
            memory_mb=("memory_mb", "median"),
            storage_mb=("storage_mb", "median"),
            peak_rss_mb=("peak_rss_mb", "median"),
            repeats=("time_s", "size"),
        )
        .reset_index()
    )


def table1_slopes(medians: pd.DataFrame) -> dict[tuple[str, str], dict[str, Slope]]:
    """Fitted log-log slopes per (method, step): time and memory over all sizes and the 3 largest."""
    out: dict[tuple[str, str], dict[str, Slope]] = {}
    for (method, step), group in medians.groupby(["method", "step"]):
        out[(str(method), str(step))] = {
            "time": fit_slope(group["N"], group["time_s"]),
            "time3": fit_slope(group["N"], group["time_s"], last=3, min_points=3),
            "memory": fit_slope(group["N"], group["memory_mb"]),
            "memory3": fit_slope(group["N"], group["memory_mb"], last=3, min_points=3),
            "storage": fit_slope(group["N"], group["storage_mb"]),
        }
    return out


def _paper_cell(label: str, sizes: Any) -> str:
    slope = reference_slope(label, sizes)
    return f"{label} (slope {slope:.2f} here)" if math.isfinite(slope) and "log" in label else label


def _plot(
    medians: pd.DataFrame, slopes: dict[tuple[str, str], dict[str, Slope]], path: Path, column: str
) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    markers = {"prestep": "s", "H_product": "o", "F_product": "^"}
    styles = {"condensed-dense": "-", "operator": "--"}
    for (method, step), group in medians.groupby(["method", "step"]):
        group = group.sort_values("N")
        values = group[column].to_numpy(float)
        if not np.any(values > 0):
            continue
        fit = slopes[(str(method), str(step))]["time" if column == "time_s" else "memory"]
        label = f"{method}: {_STEP_TITLE[str(step)].split(' (')[0]} (slope {fit.text()})"
        ax.loglog(
            group["N"],
            np.where(values > 0, values, np.nan),
            styles.get(str(method), "-"),
            marker=markers.get(str(step), "o"),
            label=label,
        )
    ax.set_xlabel("N (samples)")
    ax.set_ylabel(
        "median time of one call [s]" if column == "time_s" else "memory needed [MiB] (data + work RSS)"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Table 1 of Cho et al., measured: " + ("time" if column == "time_s" else "memory"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ratio_rows(medians: pd.DataFrame) -> list[list[Any]]:
    rows = []
    pivot = medians.pivot_table(index="N", columns=["method", "step"], values=["time_s", "memory_mb"])
    for N in pivot.index:
        row: list[Any] = [int(N)]
        for step in ("prestep", "H_product", "F_product"):
            dense = pivot.get(("time_s", "condensed-dense", step), pd.Series(dtype=float)).get(N, np.nan)
            fast = pivot.get(("time_s", "operator", step), pd.Series(dtype=float)).get(N, np.nan)
            row += [dense, fast]
        for step in ("H_product", "F_product"):
            dense = pivot.get(("memory_mb", "condensed-dense", step), pd.Series(dtype=float)).get(N, np.nan)
            fast = pivot.get(("memory_mb", "operator", step), pd.Series(dtype=float)).get(N, np.nan)
            row += [dense, fast]
        rows.append(row)
    return rows


def write_table1_report(directory: Path, frame: pd.DataFrame) -> Path:
    """Write ``report.md``, ``table1_time.png`` and ``table1_memory.png`` for a Table 1 table."""
    meta = grid_meta(directory)
    name = meta.get("name") or (frame["grid"].iloc[0] if len(frame) else directory.name)
    header, warnings = run_info(frame)
    medians = table1_medians(frame)
    slopes = table1_slopes(medians)
    out = [f"# Table 1 of Cho et al., measured: {name}", ""]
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
        "Each (method, N, repeat) ran in its own child process. Times are medians over the repeats of",
        "the median time of one call (each product repeated for at least `min_time_s`, at least 3",
        "times). Memory is what the step needs resident: the RSS held by its matrices or kernels plus",
        "the peak RSS during the step above the RSS before it (the kernel's high-water mark is reset",
        "before each step). Counted storage is the bytes of the matrices or kernels the step reads.",
        "Exponents are least-squares log-log slopes (± standard error) over all sizes, and over the 3",
        "largest in brackets. For O(N log N) the slope that N log2 N itself has over the same sizes is",
        "given for comparison.",
        "",
        "## Table 1: paper against measurement",
        "",
    ]
    rows = []
    for step in STEPS:
        for method in ("condensed-dense", "operator"):
            s = slopes.get((method, step))
            flops, storage = PAPER[(method, step)]
            sizes = medians[(medians["method"] == method) & (medians["step"] == step)]["N"]
            if s is None:
                rows.append(
                    [_STEP_TITLE[step], _METHOD_TITLE[method], flops, "not measured", storage, "-", "-"]
                )
                continue
            rows.append(
                [
                    _STEP_TITLE[step],
                    _METHOD_TITLE[method],
                    _paper_cell(flops, sizes),
                    f"{s['time'].text()} [{s['time3'].text()}]",
                    storage,
                    f"{s['memory'].text()} [{s['memory3'].text()}]",
                    s["storage"].text() if math.isfinite(s["storage"].slope) else "nothing stored",
                ]
            )
    out += [
        markdown_table(
            [
                "step",
                "method",
                "paper: flops",
                "measured time exponent",
                "paper: storage",
                "measured memory exponent",
                "counted storage exponent",
            ],
            rows,
            "lllllll",
        ),
        "",
        "Sizes measured: "
        + "; ".join(
            f"{m}: N = " + ", ".join(str(int(n)) for n in sorted(g["N"].unique()))
            for m, g in medians.groupby("method")
        )
        + ".",
        "",
        "![time against N](table1_time.png)",
        "",
        "![memory against N](table1_memory.png)",
        "",
        "## Medians, side by side",
        "",
        "Time of one call [s] and memory [MiB]; `-` where a method was not measured at that N.",
        "",
        markdown_table(
            [
                "N",
                "pre-step dense",
                "setup FFT",
                "H x dense",
                "H x FFT",
                "F x dense",
                "F x cumsum",
                "mem H x dense",
                "mem H x FFT",
                "mem F x dense",
                "mem F x cumsum",
            ],
            _ratio_rows(medians),
        ),
        "",
    ]
    common = medians.pivot_table(index="N", columns=["method", "step"], values="time_s").dropna()
    if not common.empty:
        N = int(max(common.index))
        values: dict[Any, float] = dict(zip(common.columns, common.loc[N].to_numpy(float), strict=True))
        h = values[("condensed-dense", "H_product")] / values[("operator", "H_product")]
        f = values[("condensed-dense", "F_product")] / values[("operator", "F_product")]
        out += [
            f"At N = {N}, the largest size both methods ran: the dense product with H takes {h:.3g} times",
            f"as long as the FFT one, the dense product with F {f:.3g} times as long as the cumulative sums.",
            "",
        ]
    bad = frame[frame["status"] != "ok"]
    if len(bad):
        out += ["## Failures", ""]
        out += [
            markdown_table(
                ["method", "step", "N", "repeat", "status", "runner event", "message"],
                [
                    [
                        str(r["method"]),
                        str(r["step"]),
                        int(r["N"]),
                        int(r["repeat"]),
                        str(r["status"]),
                        str(r["runner_event"]) or "-",
                        str(r["message"])[:140].replace("|", "/"),
                    ]
                    for r in bad.to_dict("records")
                ],
                "llrrlll",
            ),
            "",
        ]
    if not medians.empty:
        _plot(medians, slopes, directory / "table1_time.png", "time_s")
        _plot(medians, slopes, directory / "table1_memory.png", "memory_mb")
    path = directory / "report.md"
    path.write_text("\n".join(out), encoding="utf-8")
    return path
