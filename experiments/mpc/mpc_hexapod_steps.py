"""Which steps of a receding horizon on a hexapod fall back, and why (issue 22, diagnostics).

    python experiments/mpc/mpc_hexapod_steps.py SCENARIO [SECONDS] [--horizon H] [--relinearise K]
        [--save DIR]

Runs fftcg's receding horizon (operator form, mid, K = 1, perfect preview, no deadline) on the
scenario's ride (its first SECONDS if given) and prints the fallbacks, the first 15 fallback
steps (step, reason, interior-point iterations, solves), the fallbacks per 5 s of ride and the
longest run of consecutive fallbacks. ``--save DIR`` pickles each fallback step's last window
(the :class:`~qpwash.sixdof.SixDofProblem` with its coupled rows, ``DIR/window-STEP.pkl``) to
replay it alone.
"""

from __future__ import annotations

import argparse
import collections
import math
import pathlib
import pickle
import time
from typing import Any

import qpwash.mpc as mpc
import qpwash.mpc_coupled as coupled
from qpwash.scenario import load_scenario


def main() -> None:
    """Run and print (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("seconds", nargs="?", type=float)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--relinearise", type=int, default=2)
    parser.add_argument("--save", type=pathlib.Path)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if args.seconds is not None:
        scenario = scenario.shortened(args.seconds)
    step = coupled.CoupledWindow.step
    build = coupled.build_form
    last: list[Any] = [None]

    def kept(window: Any, kind: str) -> Any:
        last[0] = window
        return build(window, kind)

    coupled.build_form = kept  # type: ignore[assignment]
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
    log: list[tuple[int, str, int, int]] = []

    def logged(
        self: coupled.CoupledWindow, k0: int, size: int, K: int, n: int, preview: str
    ) -> coupled.StepAnswer:
        answer = step(self, k0, size, K, n, preview)
        if answer.reason:
            log.append((k0, answer.reason[:100], answer.iterations, answer.solves))
            if args.save is not None:
                (args.save / f"window-{k0}.pkl").write_bytes(pickle.dumps(last[0]))
        return answer

    coupled.CoupledWindow.step = logged  # type: ignore[method-assign]
    settings = mpc.MPCSettings(
        horizon_s=args.horizon, every=1, deadline_s=math.inf, relinearise=args.relinearise
    )
    t0 = time.perf_counter()
    out = mpc.run_mpc6(scenario, "fftcg", "operator", "mid", settings, offline=False)
    print(f"fallbacks {out.fallbacks} of {out.steps} steps, wall {time.perf_counter() - t0:.0f} s")
    print("first:", log[:15])
    dt = scenario.dt
    per = collections.Counter(int(k * dt // 5) * 5 for k, *_ in log)
    print("per 5 s (start [s]: fallbacks):", sorted(per.items()))
    steps = [k for k, *_ in log]
    best, start, run = 0, None, 0
    for i, k in enumerate(steps):
        run = run + 1 if i and k == steps[i - 1] + 1 else 1
        if run > best:
            best, start = run, k - run + 1
    print(f"longest run of consecutive fallbacks: {best} from step {start}")


if __name__ == "__main__":
    main()
