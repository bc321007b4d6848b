"""fftcg timed side by side in two source trees (before / after a change), alternating runs.

    python experiments/fftcg/fftcg_ab.py BEFORE_TREE AFTER_TREE N REPEATS OUT.json [SOLVER]

Each run is this checkout's ``experiments/fftcg/fftcg_large.py`` (the seeded random ride
of ``experiments/scenarios/random-ride.toml`` at N, operator form, mid, one
BLAS thread, glibc's mmap threshold at 128 KiB, memory above the baseline
taken after the warm-up) in a fresh process that imports ``qpwash`` and
``qpwash.solvers`` from that tree, whatever package is installed. The runs
alternate (before, after, before, ...) so that a change of load hits both.
``OUT.json`` holds every run's summary and, per tree, the medians of the
solve time, the wall time and the bytes per sample. A tree is a checkout of
this repository, e.g. ``git worktree add --detach ../base <commit>``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

SCRIPT = Path(__file__).resolve().parent / "fftcg_large.py"
"""The measurement (the same script for both trees: the same baseline and the same judge)."""
ENV = {"MALLOC_MMAP_THRESHOLD_": "131072", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}

BOOT = """
import importlib.util, os, runpy, sys
tree = sys.argv[1]
class TreeSolvers:
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name != "qpwash.solvers" and not name.startswith("qpwash.solvers."):
            return None
        base = os.path.join(tree, "solvers", *name.split(".")[2:])
        if os.path.isdir(base):
            init = os.path.join(base, "__init__.py")
            return importlib.util.spec_from_file_location(name, init, submodule_search_locations=[base])
        return importlib.util.spec_from_file_location(name, base + ".py")
sys.path.insert(0, tree)
sys.meta_path.insert(0, TreeSolvers())
script = sys.argv[2]
sys.argv = [script, *sys.argv[3:]]
runpy.run_path(script, run_name="__main__")
"""


def run_once(tree: Path, N: int, solver: str) -> dict[str, Any]:
    """One run of this checkout's ``fftcg_large.py`` on ``tree``'s code in a fresh process; its summary."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        env = {**os.environ, **ENV}
        env.pop("PYTHONPATH", None)
        cmd = [sys.executable, "-c", BOOT, str(tree), str(SCRIPT), str(N), str(out), solver]
        subprocess.run(cmd, check=True, env=env, cwd=tmp, stdout=subprocess.DEVNULL)
        summary: dict[str, Any] = json.loads(out.read_text())
    return summary


def revision(tree: Path) -> str:
    """The tree's commit, ``+dirty`` if its tracked files differ from it (``""``: not a git checkout)."""
    git = ["git", "-C", str(tree)]
    try:
        head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True)
        dirty = subprocess.run([*git, "status", "--porcelain", "-uno"], capture_output=True, text=True)
    except OSError:
        return ""
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def main(before: Path, after: Path, N: int, repeats: int, out: Path, solver: str) -> int:
    """Run both trees ``repeats`` times, alternating, and write the runs and medians to ``out``."""
    keys = ("solve_time_s", "wall_time_s", "bytes_per_sample", "iterations", "cost", "status")
    runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
    for rep in range(repeats):
        for label, tree in (("before", before), ("after", after)):
            summary = run_once(tree, N, solver)
            runs[label].append({k: summary[k] for k in keys})
            print(label, rep, json.dumps(runs[label][-1]), flush=True)
    timed = ("solve_time_s", "wall_time_s", "bytes_per_sample")
    medians = {lab: {k: statistics.median(r[k] for r in rows) for k in timed} for lab, rows in runs.items()}
    ratio = medians["after"]["solve_time_s"] / medians["before"]["solve_time_s"]
    result = {
        "N": N,
        "solver": solver,
        "repeats": repeats,
        "trees": {"before": str(before), "after": str(after)},
        "revisions": {"before": revision(before), "after": revision(after)},
        "runs": runs,
        "median": medians,
        "solve_time_ratio_after_over_before": ratio,
        "cpu": os.cpu_count(),
        "load_avg_1m_at_end": os.getloadavg()[0],
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({"median": medians, "ratio": ratio}))
    return 0


if __name__ == "__main__":
    a = sys.argv[1:]
    sys.exit(main(Path(a[0]), Path(a[1]), int(a[2]), int(a[3]), Path(a[4]), a[5] if len(a) > 5 else "fftcg"))
