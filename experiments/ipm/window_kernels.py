"""Where a window's interior-point iteration goes, kernel by kernel (issue 22's latency).

    python experiments/ipm/window_kernels.py [SAMPLES] [REPEATS]

Solves one seeded 2-DOF window (``tests/test_fftcg_windows.py``'s ``_random_window``: the
telban-cardullo model with a 1 m head offset, a terminal condition, seed 3) of SAMPLES (201)
samples REPEATS (40) times with the steps orchestrated from Python (``compiled_step=False``), so
that each generated kernel is its own call, under cProfile, and prints each kernel's time per
interior-point iteration (its own time, summed over its calls, over the iterations). cProfile
adds about a microsecond per call: read the kernels' shares, not the sum. The compiled loop runs
the same kernels (``solvers/ipm/gen_step.py``); ``solve`` p50 below is its time per iteration,
timed without the profiler.
"""

from __future__ import annotations

import cProfile
import pstats
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from qpwash.solvers.ipm.loop import Settings, solve  # noqa: E402
from qpwash.solvers.ipm.structure import Stages  # noqa: E402

import tests.test_fftcg_windows as windows  # noqa: E402


def main(samples: int, repeats: int) -> None:
    """Profile one window (see the module docstring)."""
    windows.WINDOW = samples
    window = windows._random_window("telban-cardullo", 1.0, True, 3)
    stages = Stages.of_pair(windows.operator_form(window))
    python, compiled = Settings(eps=1e-6, compiled_step=False), Settings(eps=1e-6, compiled_step=True)
    result = solve(stages, python)
    solve(stages, compiled)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fast = solve(stages, compiled)
        times.append(time.perf_counter() - t0)
    its = result.iterations
    print(
        f"{stages.n} samples, {its} iterations; compiled loop: solve p50 "
        f"{1e3 * statistics.median(times):.3f} ms, {1e6 * fast.solve_time_s / its:.1f} us an iteration"
    )
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(repeats):
        solve(stages, python)
    profile.disable()
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    rows = []
    for (path, _, name), (_, calls, own, _, _) in stats.items():
        if "qpwash" in path and ("riccati/" in path or path.endswith("exact.py")):
            rows.append(
                (own / (repeats * its) * 1e6, calls / (repeats * its), Path(path).stem.split("_")[0], name)
            )
    print("kernel (generated module, function): us per iteration, calls per iteration")
    for us, calls, module, name in sorted(rows, reverse=True):
        print(f"  {module}.{name}: {us:.1f} us, {calls:.1f} calls")


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]) if a else 201, int(a[1]) if len(a) > 1 else 40)
