"""Replay PIQP's closed loop on one pair of a six-DOF ride and solve its windows with fftcg.

PIQP (lifted form) runs the receding horizon at every sample (``every = 1``); the vestibular
and platform states it reaches are then the starts of windows that fftcg (operator form)
solves one by one, every ``--stride`` samples. Prints how many are not ``optimal``, their
first samples and messages, and fftcg's solve time per window (median, p99, sum: the backend's
``solve`` call timed around it) and iterations (median). Used for ``results/mpc6/README.md``::

    python experiments/mpc/mpc6_windows.py experiments/scenarios/jsbsim6-rudder-kick.toml \
        --pair 2 --horizon 1 --accuracy mid --stride 7
"""

from __future__ import annotations

import argparse
import collections
import math
import time

import numpy as np
from qpwash.solvers import Status, get_backend, get_profile

from qpwash import mpc
from qpwash.forms import build_form
from qpwash.scenario import load_scenario
from qpwash.sixdof import build_problem6


def main() -> None:
    """Parse the arguments, replay PIQP's closed loop and count fftcg's windows that fail."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--pair", type=int, default=2, help="pair: 0 pitch-surge, 1 roll-sway, 2 yaw-heave")
    parser.add_argument("--horizon", type=float, default=1.0, help="window length [s]")
    parser.add_argument("--accuracy", default="mid")
    parser.add_argument("--stride", type=int, default=7, help="solve every stride-th window")
    args = parser.parse_args()

    problem = build_problem6(load_scenario(args.scenario)).problems[args.pair]
    settings = mpc.MPCSettings(horizon_s=args.horizon, every=1, deadline_s=math.inf)
    ref = mpc.run_mpc(problem, "piqp", "lifted", args.accuracy, settings, offline=False)
    u = np.asarray(ref.trajectory.u_s)
    size = round(args.horizon / problem.dt) + 1
    profile = get_profile(args.accuracy)
    backend = get_backend("fftcg")
    messages: collections.Counter[str] = collections.Counter()
    bad, times, iterations = [], [], []
    for k0 in range(0, problem.n, args.stride):
        x, p = mpc._step_states(problem, u[:k0], 0, np.zeros(8), np.zeros(3))
        window = mpc._window_problem(problem, k0, min(size, problem.n - k0), x, p, "perfect")
        form = build_form(window, "operator")
        t0 = time.perf_counter()
        result = backend.solve(form, profile)
        times.append(1e3 * (time.perf_counter() - t0))
        iterations.append(result.iterations)
        if result.status is not Status.OPTIMAL:
            messages[result.message[:60]] += 1
            bad.append(k0)
    print(f"PIQP closed loop: {ref.fallbacks} fallbacks; fftcg: {len(bad)} of {len(times)} not optimal")
    ms = np.array(times)
    print(
        f"fftcg solve per window [ms]: median {np.median(ms):.2f}, p99 {np.percentile(ms, 99):.2f}, "
        f"sum {ms.sum():.0f}; iterations median {np.median(iterations):.0f}, max {max(iterations)}"
    )
    print("first samples:", bad[:20])
    for message, count in messages.most_common():
        print(f"{count:5d}  {message}")


if __name__ == "__main__":
    main()
