"""The A/B of issue 21: the revision before ``solvers/ipm`` and this checkout on the same cases.

    python experiments/ipm/ab.py BASE_REV OUT_DIR [SUITE ...] [--reuse]

Exports ``BASE_REV`` (``git archive``) to ``TMPDIR/qpwash-ab-trees/BASE_REV`` once, then runs
``experiments/ipm/ab_probe.py`` for every suite (default: ``robustness-0
robustness-1 sixdof hexapod mpc``) in a fresh process per tree, with ``qpwash``
and ``qpwash.solvers`` imported from that tree (as ``experiments/fftcg/fftcg_ab.py``
maps them), the base tree first. Writes ``OUT_DIR/ab.csv`` (one row per case and
solver: both statuses and costs, the relative cost difference, iterations, times,
whether the pair agrees; the rows of suites not run this time are kept from an earlier
``ab.csv`` there), ``OUT_DIR/mpc_steps.csv`` (the receding-horizon steps
whose status differs) and ``OUT_DIR/summary.md``. A pair agrees when both
statuses are equal and the costs are within 1e-10 relative, or the new cost is
lower and the new answer's certificate passes. ``--reuse``: a suite whose
``OUT_DIR/records-SUITE.json`` exists is judged from those records (``{"old": [...],
"new": [...]}``, e.g. the two trees' probes run side by side by hand) instead of probed again.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PROBE = HERE / "ab_probe.py"
SUITES = ("robustness-0", "robustness-1", "sixdof", "hexapod", "mpc")
REL = 1e-10
TREES = Path(tempfile.gettempdir()) / "qpwash-ab-trees"
"""Where the base revisions are exported (outside the checkout)."""
ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MALLOC_MMAP_THRESHOLD_": "131072"}


def _fftcg_ab() -> Any:
    spec = importlib.util.spec_from_file_location("fftcg_ab", ROOT / "experiments" / "fftcg" / "fftcg_ab.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def export(rev: str, dest: Path) -> Path:
    """``rev``'s tracked files in ``dest`` (made once)."""
    if not (dest / "solvers").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return dest


def probe(tree: Path, suite: str) -> list[dict[str, Any]]:
    """The suite's records with ``tree``'s code, in a fresh process."""
    boot = _fftcg_ab().BOOT
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "records.json"
        env = {**os.environ, **ENV}
        env.pop("PYTHONPATH", None)
        cmd = [sys.executable, "-c", boot, str(tree), str(PROBE), suite, str(out)]
        subprocess.run(cmd, check=True, env=env, cwd=tmp)
        records: list[dict[str, Any]] = json.loads(out.read_text())
    return records


def agree(old: dict[str, Any], new: dict[str, Any]) -> tuple[float, bool]:
    """The relative cost difference (new - old) / |old| and whether the pair agrees (module docstring)."""
    a, b = float(old["cost"]), float(new["cost"])
    if math.isnan(a) and math.isnan(b):
        return 0.0, old["status"] == new["status"]
    rel = (b - a) / max(abs(a), 1e-300)
    better = rel < 0 and bool(new.get("cert_passes", False))
    return rel, old["status"] == new["status"] and (abs(rel) <= REL or better)


def _kept(path: Path, suites: tuple[str, ...]) -> list[dict[str, Any]]:
    """The rows of an earlier ``ab.csv`` in ``path`` whose suite is not rerun now (their order kept)."""
    if not path.is_file():
        return []
    earlier = pd.read_csv(path)
    records = [{str(k): v for k, v in row.items()} for row in earlier.to_dict("records")]
    return [row for row in records if row["suite"] not in suites]


def main(base: str, out: Path, suites: tuple[str, ...], reuse: bool = False) -> int:
    out.mkdir(parents=True, exist_ok=True)
    trees = {"old": export(base, TREES / base), "new": ROOT}
    revisions = {"old": base, "new": _fftcg_ab().revision(ROOT)}
    rows, steps = _kept(out / "ab.csv", suites), []
    dirty = "+dirty" if revisions["new"].endswith("+dirty") else ""
    revision_pair = f"{base}..{revisions['new'][:12]}{dirty}"
    for suite in suites:
        records = out / f"records-{suite}.json"
        if reuse and records.is_file():  # the suite's records of an earlier run, judged again
            found = json.loads(records.read_text())
        else:
            found = {label: probe(tree, suite) for label, tree in trees.items()}
            records.write_text(json.dumps(found, indent=1, default=str) + "\n")
        new_by_key = {(r["case"], r["solver"]): r for r in found["new"]}
        for old in found["old"]:
            new = new_by_key[(old["case"], old["solver"])]
            rel, ok = agree(old, new)
            row = {"suite": suite, "case": old["case"], "solver": old["solver"], "revisions": revision_pair}
            for key in ("status", "cost", "iterations", "solve_time_s", "fallbacks", "step_p99_ms", "wall_s"):
                if key in old:
                    row[f"{key}_old"], row[f"{key}_new"] = old[key], new.get(key)
            row |= {"rel_cost_diff": rel, "agrees": ok, "cert_passes_new": new.get("cert_passes")}
            row["message_new"] = new.get("message", "")
            rows.append(row)
            pairs = zip(old.get("step_statuses", []), new.get("step_statuses", []), strict=True)
            for k, (a, b) in enumerate(pairs):
                if a != b:
                    steps.append(
                        {"case": old["case"], "solver": old["solver"], "step": k, "old": a, "new": b},
                    )
        pd.DataFrame(rows).to_csv(out / "ab.csv", index=False)
    changed = pd.DataFrame(steps, columns=["case", "solver", "step", "old", "new"])
    if "mpc" in suites or not (out / "mpc_steps.csv").is_file():
        changed.to_csv(out / "mpc_steps.csv", index=False)
    table = pd.DataFrame(rows)
    flag = " --reuse" if reuse else ""
    lines = [
        f"# A/B of issue 21: {revisions['old']} (old) against {revisions['new']} (new)",
        "",
        f"`python experiments/ipm/ab.py {base} {out} {' '.join(suites)}{flag}`; one BLAS thread, each tree",
        "in its own process per suite, the old tree first; load average at the end "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores. Suites not run this time are kept from an",
        "earlier run in this folder (their revisions in the first column; `-`: not recorded).",
        "",
        "| suite (old..new) | pairs | agree | statuses equal | largest rel. cost diff "
        "| the same, both optimal |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    if "revisions" not in table:
        table["revisions"] = "-"
    for name, group in table.groupby("suite", sort=False):
        both = group[(group["status_old"] == "optimal") & (group["status_new"] == "optimal")]
        pair = ", ".join(sorted({str(r) if isinstance(r, str) else "-" for r in group["revisions"]}))
        lines.append(
            f"| {name} ({pair}) | {len(group)} | {int(group['agrees'].sum())} | "
            f"{int((group['status_old'] == group['status_new']).sum())} | "
            f"{group['rel_cost_diff'].abs().max():.2g} | {both['rel_cost_diff'].abs().max():.2g} |"
        )
    bad = table[~table["agrees"]]
    lines += ["", f"Pairs that do not agree: {len(bad)}", ""]
    for r in bad.itertuples():
        lines.append(
            f"- {r.suite} {r.case} {r.solver}: {r.status_old} -> {r.status_new}, "
            f"J {r.cost_old!r} -> {r.cost_new!r} (rel {r.rel_cost_diff:.2g}); {r.message_new}"
        )
    if steps:
        lines += ["", f"Receding-horizon steps whose status differs: {len(steps)} (`mpc_steps.csv`)"]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--reuse"]
    sys.exit(main(args[0], Path(args[1]), tuple(args[2:]) or SUITES, reuse="--reuse" in sys.argv[1:]))
