"""Profile one hexapod QP solve (``cProfile``): where an interior-point iteration's time goes.

    python experiments/ipm/hexapod_profile.py [SOLVER] [N] [--box]

``SOLVER``: ``fftcg_stored`` (default) or ``fftcg``; ``N``: samples (default 1e4) of
``experiments/scenarios/hexapod-random6-qp.toml`` (``--box``: without its hexapod and cylinder).
Compiles the kernels by a solve at 200 samples first (as ``speed_probe.py``), then prints the
solve's wall time and iterations unprofiled, and the 25 functions with the most own time in a
profiled second solve (the generated kernels are the ``~/.cache/qpwash/riccati`` files: ``factor``,
``sweep``, ``sigma``, ``backward``, ``forward``).
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import speed_probe
from qpwash.solvers import get_backend, get_profile

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hexapod-random6-qp.toml"


def main(argv: list[str]) -> int:
    box = "--box" in argv
    args = [a for a in argv if a != "--box"]
    solver = args[0] if args else "fftcg_stored"
    n = int(float(args[1])) if len(args) > 1 else 10_000
    backend = get_backend(solver)
    assert backend.solve is not None
    profile = replace(get_profile("mid"), time_limit_s=3600.0)
    backend.solve(speed_probe.form_of(speed_probe.problem_at(SCENARIO, 200, box)), profile)
    form = speed_probe.form_of(speed_probe.problem_at(SCENARIO, n, box))
    t0 = time.perf_counter()
    result = backend.solve(form, profile)
    print(
        f"{solver} N={n} box={box}: {result.status}, {result.iterations} iterations, "
        f"{time.perf_counter() - t0:.3f} s unprofiled"
    )
    profiler = cProfile.Profile()
    profiler.runcall(backend.solve, form, profile)
    pstats.Stats(profiler).sort_stats("tottime").print_stats(25)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
