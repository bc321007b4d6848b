"""One fftcg solve at large N (issue 4: "N = 1e7 solved on this machine").

    OPENBLAS_NUM_THREADS=1 python experiments/fftcg_large.py 10000000 results/fftcg/large_N.json

Builds the seeded random ride of experiments/scenarios/random-ride.toml at the
given N, solves it with fftcg (operator form, mid accuracy) and writes the
summary (recomputed cost, violations, iterations, timings, peak RSS) as JSON.
No trajectory CSV is written (it would be gigabytes).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from qpwash.pipeline import solve
from qpwash.ride import random_ride
from qpwash.scenario import load_scenario


def main(N: int, out: Path) -> int:
    base = load_scenario(Path(__file__).parent / "scenarios" / "random-ride.toml")
    ride = random_ride(N * base.dt, base.dt, seed=0)
    t0 = time.perf_counter()
    outcome = solve(base.with_ride(ride), "fftcg", "operator", "mid", time_limit_s=7200)
    summary = outcome.summary() | {"wall_time_s": time.perf_counter() - t0, "extras": outcome.extras}
    out.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    print(
        json.dumps(
            {
                k: summary[k]
                for k in (
                    "N",
                    "status",
                    "cost",
                    "iterations",
                    "solve_time_s",
                    "peak_rss_mb",
                    "max_violation_rel",
                )
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), Path(sys.argv[2])))
