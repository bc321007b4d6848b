"""Issue 21's cold-cache and start-up checks: compilation is never timed, the CLI starts light.

    python experiments/ipm/cold_cache.py OUT_DIR [SCENARIO.toml] [SOLVER]

With this checkout's ``qpwash`` (the one on ``PATH``), runs ``qpwash solve SCENARIO --solver SOLVER``
(default: ``experiments/scenarios/doublet-pitch.toml``, ``fftcg``) in fresh processes:

* ``cold``: ``QPWASH_CODEGEN_DIR`` an empty temporary folder (no generated kernel source) and
  ``NUMBA_CACHE_DIR`` another (no numba cache of any module: what a fresh virtual environment
  has), once per repeat, each repeat with new empty folders;
* ``codegen-cold``: only ``QPWASH_CODEGEN_DIR`` empty (the numba caches of the installed
  package kept), once per repeat;
* ``warm``: the same command with the caches of the first cold run kept, ``REPEATS`` times;

and ``qpwash --version`` ``REPEATS`` times (wall clock of the process). Writes ``OUT_DIR/cold_cache.json``
(every run: the solve JSON's ``status``, ``solve_time_s``, ``setup_time_s``, ``compile_time_s`` and
the process wall clock) and ``OUT_DIR/cold_cache.md`` (medians; the ratio cold / warm of
``solve_time_s``: target <= 1.5; ``--version``: target < 0.5 s).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
REPEATS = int(os.environ.get("QPWASH_COLD_REPEATS", "3"))
"""Runs of each kind (``QPWASH_COLD_REPEATS`` overrides the 3)."""
DEFAULT = ROOT / "experiments" / "scenarios" / "doublet-pitch.toml"
KEYS = ("status", "N", "iterations", "solve_time_s", "setup_time_s", "compile_time_s", "build_time_s")


def solve(scenario: Path, solver: str, env: dict[str, str]) -> dict[str, Any]:
    """One ``qpwash solve`` in a fresh process: its JSON's timings and the process's wall clock."""
    qpwash = shutil.which("qpwash")
    assert qpwash is not None, "qpwash is not on PATH (activate the checkout's venv)"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.csv"
        t0 = time.perf_counter()
        cmd = [qpwash, "solve", str(scenario), "--solver", solver, "-o", str(out)]
        subprocess.run(cmd, check=True, env={**os.environ, **env}, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        record = json.loads(out.with_suffix(".json").read_text())
    row = {key: record.get(key) for key in KEYS}
    return row | {"process_wall_s": wall, "load_avg_1m": os.getloadavg()[0]}


def version() -> float:
    """The wall clock of one ``qpwash --version``."""
    qpwash = shutil.which("qpwash")
    assert qpwash is not None
    t0 = time.perf_counter()
    subprocess.run([qpwash, "--version"], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(out: Path, scenario: Path, solver: str) -> int:
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    runs: dict[str, list[dict[str, Any]]] = {"cold": [], "codegen-cold": [], "warm": []}
    with tempfile.TemporaryDirectory() as keep:
        first = {"QPWASH_CODEGEN_DIR": f"{keep}/codegen", "NUMBA_CACHE_DIR": f"{keep}/numba"}
        for rep in range(REPEATS):
            with tempfile.TemporaryDirectory() as tmp:
                empty = {"QPWASH_CODEGEN_DIR": f"{tmp}/c", "NUMBA_CACHE_DIR": f"{tmp}/n"}
                fresh = first if rep == 0 else empty
                for folder in fresh.values():
                    Path(folder).mkdir(parents=True)
                runs["cold"].append(solve(scenario, solver, env | fresh))
                print("cold", rep, runs["cold"][-1], flush=True)
            with tempfile.TemporaryDirectory() as tmp:
                runs["codegen-cold"].append(solve(scenario, solver, env | {"QPWASH_CODEGEN_DIR": tmp}))
                print("codegen-cold", rep, runs["codegen-cold"][-1], flush=True)
        for rep in range(REPEATS):
            runs["warm"].append(solve(scenario, solver, env | first))
            print("warm", rep, runs["warm"][-1], flush=True)
    versions = [version() for _ in range(REPEATS)]
    out.mkdir(parents=True, exist_ok=True)
    record = {"runs": runs, "version_wall_s": versions}
    (out / "cold_cache.json").write_text(json.dumps(record, indent=1) + "\n")
    median: dict[str, dict[str, float]] = {}
    for side, rows in runs.items():
        keys = (*KEYS[3:], "process_wall_s")
        median[side] = {k: statistics.median(float(r[k]) for r in rows) for k in keys}
    every = [r for rows in runs.values() for r in rows]
    warm = median["warm"]["solve_time_s"]
    lines = [
        f"# Cold cache against warm: `qpwash solve {scenario.name} --solver {solver}`, medians of {REPEATS}",
        "",
        f"`python experiments/ipm/cold_cache.py {out} {scenario.relative_to(ROOT)} {solver}`; "
        f"N = {runs['warm'][0]['N']}, statuses {sorted({r['status'] for r in every})}, load average "
        f"{min(r['load_avg_1m'] for r in every):.1f}-{max(r['load_avg_1m'] for r in every):.1f} "
        f"on {os.cpu_count()} cores.",
        "",
        "| run | solve_time_s | compile_time_s | setup_time_s | build_time_s | process wall s "
        "| solve / warm |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for side, m in median.items():
        lines.append(
            f"| {side} | {m['solve_time_s']:.4g} | {m['compile_time_s']:.4g} | {m['setup_time_s']:.4g} | "
            f"{m['build_time_s']:.4g} | {m['process_wall_s']:.3g} | {m['solve_time_s'] / warm:.3g} |"
        )
    lines += [
        "",
        f"`qpwash --version`: median {statistics.median(versions):.3f} s (runs: "
        + ", ".join(f"{v:.3f}" for v in versions)
        + " s; target < 0.5 s).",
    ]
    (out / "cold_cache.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    a = sys.argv[1:]
    sys.exit(main(Path(a[0]), Path(a[1]) if len(a) > 1 else DEFAULT, a[2] if len(a) > 2 else "fftcg"))
