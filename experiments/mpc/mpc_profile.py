"""Where a receding horizon's step time goes: ``qpwash mpc``'s loop under cProfile (issue 22, part 2).

    python experiments/mpc/mpc_profile.py DURATION_S SOLVER [--horizon H] [--stateless]

Runs the 60 s random ride (``experiments/scenarios/random-ride.toml``) cut to DURATION_S at
100 Hz, K = 1, mid accuracy, no deadline, no offline solve, and prints the step and solve
latencies, the ten slowest steps and the profile (cumulative, then by own time). cProfile adds
its own overhead per Python call: read the shares, not the absolute times.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import time
from pathlib import Path

import numpy as np

from qpwash.cli import read_scenario
from qpwash.mpc import MPCSettings, run_mpc

RIDE = Path(__file__).resolve().parents[1] / "scenarios" / "random-ride.toml"


def main() -> None:
    """Profile one run (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("duration", type=float)
    parser.add_argument("solver")
    parser.add_argument("--horizon", type=float, default=2.0)
    parser.add_argument("--stateless", action="store_true", help="no session (native=False)")
    args = parser.parse_args()
    scenario = read_scenario(str(RIDE), args.duration)
    settings = MPCSettings(horizon_s=args.horizon, deadline_s=math.inf)
    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.enable()
    result = run_mpc(scenario, args.solver, None, "mid", settings, offline=False, native=not args.stateless)
    profile.disable()
    print(f"wall {time.perf_counter() - t0:.1f} s")
    summary = result.summary()
    for key in ("steps", "fallbacks", "warm_start_used", "emitted_excess_rel", "iterations"):
        print(key, summary[key])
    for key in ("step_latency_s", "solve_latency_s"):
        print(key, {k: round(1e3 * v, 2) for k, v in summary[key].items()}, "ms")
    slow = np.argsort(result.step_time_s)[-10:]
    step_ms, solve_ms = 1e3 * result.step_time_s, 1e3 * result.solve_time_s
    rows = [(int(i), round(step_ms[i], 1), round(solve_ms[i], 1), result.iterations[i]) for i in slow]
    print("slowest steps (index, step ms, solve ms, iterations):", rows)
    stats = pstats.Stats(profile)
    stats.sort_stats("cumulative").print_stats(40)
    stats.sort_stats("tottime").print_stats(30)


if __name__ == "__main__":
    main()
