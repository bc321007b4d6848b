"""Trace the sequential QP of a hexapod scenario: J, exact leg excess and pose change per re-linearisation.

    python experiments/hexapod/hexapod_sqp_trace.py SCENARIO.toml K [DAMPING] [SOLVER]
    python experiments/hexapod/hexapod_sqp_trace.py SCENARIO.toml K trust [SOLVER]

Plain mode (a number ``DAMPING``, default 1): solves the scenario's QP (legs
linearised about the neutral pose), then K times re-linearises the legs and
solves again, printing for each solve its status, J, the worst exact leg
excess [m] and the largest change of the pose from the linearisation point.
``DAMPING`` moves the linearisation point that fraction of the way to the new
solution (1: about the solution; the sequential QP before its trust region).
``trust``: the sequential QP of :func:`qpwash.pipeline.solve` (with its trust
region, :mod:`qpwash.sqp`) with at most K re-solves, each trial printed with its
trust region, then the summary. ``SOLVER`` defaults to ``fftcg`` (operator
form, mid). Stops early when the exact legs hold within
:data:`qpwash.pipeline.LEG_TOLERANCE_M`.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from qpwash.pipeline import LEG_TOLERANCE_M, SolveOutcome, _solve_once, reduce
from qpwash.scenario import load_scenario
from qpwash.sixdof import SixDofProblem
from qpwash.sqp import sequential_qp
from qpwash.workspace import exact_legs


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3, 4):
        print(__doc__, file=sys.stderr)
        return 2
    first = reduce(load_scenario(argv[0]))
    solver = argv[3] if len(argv) > 3 else "fftcg"
    form = "operator" if solver.startswith("fftcg") else "lifted"
    if len(argv) > 2 and argv[2] == "trust":
        return trust(first, int(argv[1]), solver, form)
    k, damping = int(argv[1]), float(argv[2]) if len(argv) > 2 else 1.0
    problem, point = first, None
    for it in range(k + 1):
        t0 = time.perf_counter()
        out = _solve_once(problem, solver, form, "mid")
        if out.trajectory is None:
            print(it, out.status)
            return 1
        pose = problem.pose(out.trajectory.u_s)
        worst = exact_legs(problem.hexapod, pose).worst
        move = float("nan") if point is None else float(np.max(np.abs(pose - point)))
        print(
            f"{it:3d} {out.status} J = {out.trajectory.cost:.6f}  exact leg excess {worst:.3e} m  "
            f"pose change {move:.4g}  {time.perf_counter() - t0:.1f} s",
            flush=True,
        )
        if worst <= LEG_TOLERANCE_M:
            break
        point = pose if point is None else point + damping * (pose - point)
        problem = first.relinearised(point)
    return 0


def trust(first: SixDofProblem, k: int, solver: str, form: str) -> int:
    """The sequential QP with its trust region, each trial printed."""
    assert first.workspace is not None and first.hexapod is not None
    first = dataclasses.replace(first, workspace=dataclasses.replace(first.workspace, relinearise=k))
    count = [0]

    def once(problem: SixDofProblem) -> SolveOutcome:
        t0 = time.perf_counter()
        out = _solve_once(problem, solver, form, "mid")
        assert problem.coupling is not None and problem.hexapod is not None
        rows = [i for i, label in enumerate(problem.coupling.labels) if label.startswith("trust")]
        delta = f"{problem.coupling.half_width(problem.n)[0, rows[0]]:.3g} m" if rows else "none"
        if out.trajectory is None:
            print(f"{count[0]:3d} {out.status} trust {delta}", flush=True)
        else:
            worst = exact_legs(problem.hexapod, problem.pose(out.trajectory.u_s)).worst
            print(
                f"{count[0]:3d} {out.status} J = {out.trajectory.cost:.6f}  exact leg excess {worst:.3e} m  "
                f"trust {delta}  {time.perf_counter() - t0:.1f} s",
                flush=True,
            )
        count[0] += 1
        return out

    out = sequential_qp(first, once(first), once)
    keys = ("sqp_iterations", "sqp_rejected", "trust_region_m", "trust_active", "sqp_stop")
    print({key: out.extras[key] for key in keys}, f"J = {out.trajectory.cost if out.trajectory else None}")
    print(f"status {out.status}, legs {out.extras.get('legs', {}).get('worst')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
