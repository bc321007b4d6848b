"""fftcg's two paths for a nonconvex QP, side by side, on the c1722 ride's first 60 s (generic hexapod).

    python experiments/hexapod/hexapod_barrier_iterations.py

Runs the sequential QP (mid) with ``Settings.nonconvex`` = ``"mehrotra"`` and then ``"barrier"``
(:class:`qpwash.solvers.ipm.newton.Barrier`) and prints each interior-point solve's status,
iterations, dual residual, ``s'z`` and seconds, then the re-solves, the exact-leg KKT stationarity
(relative) and the sequential QP's solve time.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import qpwash.solvers.ipm.backend as backend
import qpwash.solvers.ipm.loop as loop

from qpwash.pipeline import solve
from qpwash.scenario import scenario_from_dict

RIDE = Path(__file__).resolve().parents[1] / "rides" / "c1722.csv"


def c1722_head(folder: Path, seconds: float) -> Any:
    """The first ``seconds`` of the c1722 ride at 100 Hz on the generic hexapod and the cylinder."""
    ride = pd.read_csv(RIDE).iloc[: int(seconds * 100) + 1].copy()
    ride["t"] = np.arange(len(ride)) * 0.01
    ride.to_csv(folder / "ride.csv", index=False)
    simulator = {
        "preset": "eclipse-ii",
        "hexapod": {"preset": "generic", "relinearise": 20},
        "cylinder": {"radius": 0.0372, "sides": 16},
    }
    return scenario_from_dict(
        {
            "dof": 6,
            "dt": 0.01,
            "trajectory": {"csv": str(folder / "ride.csv")},
            "vestibular": {"preset": "reid-nahon"},
            "simulator": simulator,
            "weights": {"Q": [1.0] * 6, "R": [1e-4] * 6},
        }
    )


def main() -> int:
    settings, inner = backend.settings, loop.solve

    def traced(stages: Any, chosen: Any = None, **kw: Any) -> Any:
        t0 = time.perf_counter()
        r = inner(stages, chosen, **kw)
        seconds = time.perf_counter() - t0
        measures = f"dual {r.dual_residual:.2g} s'z {r.complementarity:.2g}"
        print(f"   QP {r.status} iterations {r.iterations} {measures} {seconds:.2f} s")
        return r

    loop.solve = traced  # type: ignore[assignment]
    scenario = c1722_head(Path(tempfile.mkdtemp()), 60.0)
    for mode in ("mehrotra", "barrier"):
        backend.settings = lambda p, s, mode=mode: dataclasses.replace(settings(p, s), nonconvex=mode)  # type: ignore[misc]
        out = solve(scenario, "fftcg", accuracy="mid")
        kkt = out.extras["kkt_exact"]["stationarity_rel"]
        resolves, stop = out.extras["sqp_iterations"], out.extras["sqp_stop"]
        print(f"{mode}: {resolves} re-solves, {stop}, KKT {kkt:.2g}, solve {out.solve_time_s:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
