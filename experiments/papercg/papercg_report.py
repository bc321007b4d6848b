"""The paper's CG (paper-cg) beside fftcg, from the results table of experiments/papercg/papercg.toml.

    python experiments/papercg/papercg_report.py results/papercg

Reads DIR/results.csv only and writes the table between the
``<!-- papercg:start -->`` and ``<!-- papercg:end -->`` markers of
DIR/README.md (created with just the table if it does not exist; the prose
around the markers is kept). Per ride and N: paper-cg's iterations, its
products with H (parsed from the one-line message paper-cg leaves in the
table), its status (the judged one and its own), its recomputed cost against
fftcg's, its largest limit excess relative to the limit, and fftcg's
iterations and status on the same problem.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pandas as pd

START, END = "<!-- papercg:start -->", "<!-- papercg:end -->"
H_PRODUCTS = re.compile(r"(\d+) H products")


def h_products(message: object) -> str:
    """The H product count in paper-cg's message, or ``n/a`` (a run killed by the runner)."""
    found = H_PRODUCTS.search(str(message))
    return found.group(1) if found else "n/a"


def table(results: pd.DataFrame) -> list[str]:
    """Markdown lines: one row per (ride, N)."""
    paper = results[results.solver == "paper-cg"].set_index(["scenario", "N"])
    ref = results[results.solver == "fftcg"].set_index(["scenario", "N"])
    lines = [
        "| ride | N | iterations | H products | status (paper-cg's own) | time [s] | cost | fftcg cost "
        "| cost / fftcg's | largest relative excess | fftcg iterations, status |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for (ride, N), row in paper.sort_index().iterrows():
        other = ref.loc[(ride, N)] if (ride, N) in ref.index else None
        fcost = float(other.cost) if other is not None else float("nan")
        fdesc = f"{int(other.iterations)}, {other.status}" if other is not None else "n/a"
        lines.append(
            f"| {ride} | {N} | {int(row.iterations) if pd.notna(row.iterations) else 'n/a'} "
            f"| {h_products(row.message)} | {row.status} ({row.native_status}) "
            f"| {row.solve_time_s:.1f} | {row.cost:.4g} | {fcost:.4g} | {row.cost / fcost:.2e} "
            f"| {row.max_violation_rel:.3g} | {fdesc} |"
        )
    return lines


def main(directory: str) -> int:
    out = Path(directory)
    results = pd.read_csv(out / "results.csv")
    block = "\n".join([START, *table(results), END])
    readme = out / "README.md"
    text = readme.read_text() if readme.exists() else f"{START}\n{END}\n"
    if START not in text or END not in text:
        print(f"{readme}: expected the markers {START} and {END}", file=sys.stderr)
        return 2
    head, rest = text.split(START, 1)
    readme.write_text(head + block + rest.split(END, 1)[1])
    print(block)
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: python experiments/papercg/papercg_report.py RESULTS_DIR", file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
