"""Where an fftcg solve spends its time: compiled passes timed one by one (issue 11, part 3).

    PYTHONPATH=TREE python experiments/fftcg/fftcg_profile.py N SEGMENT OUT.json

Builds the seeded random ride of ``experiments/scenarios/random-ride.toml``
at N samples (operator form, spectra released as the pipeline does for
fftcg), loads the compiled kernels by the backend's warm-up, then solves it
once at mid accuracy (``eps = 1e-6``) with ``segment`` = SEGMENT
(``none``: every gain stored, ``fftcg_stored``; ``4096``: ``fftcg``) while
every compiled pass is wrapped by a timer: the generated Riccati passes
(``factor``, ``backward``, ``forward`` of :mod:`qpwash.solvers.ipm.gen_riccati`),
the generated row sweeps (:mod:`qpwash.solvers.ipm.gen_rows`) and the gradient
(:mod:`qpwash.solvers.ipm.gen_gradient`). ``rest`` is the solve time outside them
(Python, numpy). ``cpu_s`` is the process's CPU time for the solve (on a loaded
machine a steadier measure than the wall-clock times, which include waiting for
a core). Revisions before ``solvers/ipm`` have their own version of this
script (its history). The timers add a few microseconds a call (about 100
calls an iteration).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "random-ride.toml"


def main(N: int, segment: int | None, out: Path) -> int:
    """Profile one solve and write the per-pass totals to ``out``."""
    from qpwash.solvers.ipm import backend, gen_gradient, loop, riccati, rows
    from qpwash.solvers.ipm.loop import Settings
    from qpwash.solvers.ipm.structure import Stages

    from qpwash.forms import operator_form
    from qpwash.problem import build_problem
    from qpwash.ride import random_ride
    from qpwash.scenario import load_scenario

    backend.warmup()
    base = load_scenario(SCENARIO)
    op = operator_form(build_problem(base.with_ride(random_ride(N * base.dt, base.dt, seed=0))))
    op.toeplitz.release()
    total: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)

    def timed(f: Callable[..., Any], label: str) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                total[label] += time.perf_counter() - t0
                calls[label] += 1

        return run

    generated = riccati.kernels

    def wrapped_kernels(pattern: Any) -> Any:
        k = generated(pattern)
        return type(k)(*(timed(f, name) for f, name in zip(k, k._fields, strict=True)))

    riccati.kernels = wrapped_kernels  # type: ignore[assignment]
    sweeps = rows.gen_rows.kernels

    class Timed:
        def __init__(self, module: Any) -> None:
            self.module = module

        def __getattr__(self, name: str) -> Any:
            return timed(getattr(self.module, name), name)

    rows.gen_rows.kernels = lambda pattern: Timed(sweeps(pattern))  # type: ignore[assignment]
    gen_gradient.gradient = timed(gen_gradient.gradient, "gradient")  # type: ignore[assignment]
    fftcg = loop.solve
    stages = Stages.of_pair(op)
    settings = Settings(eps=1e-6, segment=segment)
    t0, c0 = time.perf_counter(), time.process_time()
    result = fftcg(stages, settings)
    solve, cpu = time.perf_counter() - t0, time.process_time() - c0
    it = result.iterations
    passes = {
        k: {"total_s": v, "calls_per_iteration": calls[k] / it, "ms_per_iteration": 1e3 * v / it}
        for k, v in sorted(total.items(), key=lambda kv: -kv[1])
    }
    rest = solve - sum(total.values())
    summary = {
        "N": N,
        "segment": segment,
        "status": result.status,
        "iterations": it,
        "solve_s": solve,
        "us_per_iteration_per_sample": 1e6 * solve / it / N,
        "cpu_s": cpu,
        "cpu_us_per_iteration_per_sample": 1e6 * cpu / it / N,
        "passes": passes,
        "rest_ms_per_iteration": 1e3 * rest / it,
        "load_avg_1m": os.getloadavg()[0],
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2) + "\n")
    keys = ("segment", "iterations", "solve_s", "cpu_s", "rest_ms_per_iteration")
    print(json.dumps({k: summary[k] for k in keys}))
    for k, v in passes.items():
        ms, n_calls = v["ms_per_iteration"], v["calls_per_iteration"]
        print(f"  {k:14s} {ms:7.1f} ms/iteration  {n_calls:5.1f} calls/iteration")
    return 0


if __name__ == "__main__":
    seg = None if sys.argv[2] == "none" else int(sys.argv[2])
    sys.exit(main(int(sys.argv[1]), seg, Path(sys.argv[3])))
