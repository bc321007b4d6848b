"""DAQP on every window of the 60 s random ride, without the offline solve and without a memory limit.

Issue 22's DAQP crash (results/mpc, SIGSEGV at H = 1 and 2 s) came with a 7.48 GiB peak RSS; this
runs the same receding horizon (N = 6000, K = 1, perfect preview, mid) with ``offline=False`` and no
address-space limit, saving each DAQP call's QP to /tmp/daqp_last.npz first (so that a crash leaves
the QP that caused it), and prints the window statuses and the number of DAQP calls (the windows and
the warm-up window). No window crashes: the crash was the offline solve (experiments/daqp/oom_segfault.py).

    python experiments/daqp/windows_only.py 1.0      # H = 1 s (about 15 min on the shared machine)
    python experiments/daqp/windows_only.py 2.0
"""

from __future__ import annotations

import faulthandler
import sys
from pathlib import Path

import numpy as np
import qpsolvers.solvers.daqp_ as qpsolvers_daqp

from qpwash.mpc import MPCSettings, run_mpc
from qpwash.runner.gridscenario import read_scenario, scenario_at


def main() -> None:
    faulthandler.enable()
    horizon = float(sys.argv[1])
    ref = read_scenario("scenarios/random-ride.toml", Path(__file__).resolve().parent.parent, "x", {})
    scenario = scenario_at(ref, 6000)
    solve = qpsolvers_daqp.daqp.solve
    calls = [0]

    def logged(H, f, A, bu, bl, sense, **kw):  # type: ignore[no-untyped-def]
        calls[0] += 1
        np.savez("/tmp/daqp_last.npz", H=H, f=f, A=A, bu=bu, bl=bl, sense=sense, k=calls[0])
        return solve(H, f, A, bu, bl, sense, **kw)

    qpsolvers_daqp.daqp.solve = logged
    result = run_mpc(scenario, "daqp", "condensed", "mid", MPCSettings(horizon_s=horizon), offline=False)
    print(result.summary()["step_statuses"], calls[0])


if __name__ == "__main__":
    main()
