"""One fftcg solve at large N (issue 4: "N = 1e7 solved on this machine").

    python experiments/fftcg/fftcg_large.py 10000000 results/fftcg/N1e7.json [SOLVER [ACCURACY [LIMIT_S]]]

Builds the seeded random ride of experiments/scenarios/random-ride.toml at the
given N, solves it with SOLVER (default ``fftcg``; operator form, at ACCURACY:
``mid`` by default, or ``low``, ``high``; the solve's time limit LIMIT_S
seconds, 4 h by default)
and writes the summary (recomputed cost, violations, iterations, timings, peak
RSS and bytes per sample above the baseline) as JSON. The baseline is taken as
in the runner's children: after the imports, the judge's and the backend's warm-ups
(compiled kernels loaded), with one
BLAS thread and glibc's mmap threshold fixed at 128 KiB (the script re-executes
itself with those two variables set). No trajectory CSV is written (gigabytes).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

ENV = {"MALLOC_MMAP_THRESHOLD_": "131072", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def main(N: int, out: Path, solver: str, accuracy: str = "mid", limit_s: float = 4 * 3600) -> int:
    from qpwash.solvers import get_backend

    from qpwash._util import peak_rss_mb
    from qpwash.certificate import warmup as judge_warmup
    from qpwash.pipeline import solve
    from qpwash.ride import random_ride
    from qpwash.runner.env import process_memory
    from qpwash.scenario import load_scenario

    judge_warmup()  # the yardstick's compiled kernels, as the runner's children load them
    backend = get_backend(solver)
    if backend.warmup is not None:
        backend.warmup()
    baseline_mb = process_memory()["rss"]
    base = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "random-ride.toml")
    ride = random_ride(N * base.dt, base.dt, seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    outcome = solve(base.with_ride(ride), solver, "operator", accuracy, time_limit_s=limit_s)
    peak_mb = peak_rss_mb()
    summary = outcome.summary() | {
        "wall_time_s": time.perf_counter() - t0,
        "pipeline_cpu_s": time.process_time() - c0,  # the process's CPU time over the same span
        "load_avg_1m": os.getloadavg()[0],
        "baseline_rss_mb": baseline_mb,
        "bytes_per_sample": (peak_mb - baseline_mb) * 2**20 / (N + 1),
        "extras": outcome.extras,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    keys = (
        "N",
        "status",
        "cost",
        "iterations",
        "solve_time_s",
        "peak_rss_mb",
        "bytes_per_sample",
        "max_violation_rel",
    )
    print(json.dumps({k: summary[k] for k in keys}))
    return 0


if __name__ == "__main__":
    if any(os.environ.get(k) != v for k, v in ENV.items()):
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **ENV})
    solver_arg = sys.argv[3] if len(sys.argv) > 3 else "fftcg"
    accuracy_arg = sys.argv[4] if len(sys.argv) > 4 else "mid"
    limit_arg = float(sys.argv[5]) if len(sys.argv) > 5 else 4 * 3600.0
    sys.exit(main(int(sys.argv[1]), Path(sys.argv[2]), solver_arg, accuracy_arg, limit_arg))
