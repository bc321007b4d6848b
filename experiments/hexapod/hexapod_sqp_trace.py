"""Trace the sequential QP of a hexapod scenario: J, exact leg excess and pose change per re-linearisation.

    python experiments/hexapod/hexapod_sqp_trace.py SCENARIO.toml K [DAMPING] [SOLVER]
    python experiments/hexapod/hexapod_sqp_trace.py SCENARIO.toml K trust [SOLVER] [CURVATURE]

Plain mode (a number ``DAMPING``, default 1): solves the scenario's QP (legs
linearised about the neutral pose), then K times re-linearises the legs and
solves again, printing for each solve its status, J, the worst exact leg
excess [m] and the largest change of the pose from the linearisation point.
``DAMPING`` moves the linearisation point that fraction of the way to the new
solution (1: about the solution; the sequential QP before its trust region).
Stops early when the exact legs hold within :data:`qpwash.pipeline.LEG_TOLERANCE_M`.
``trust``: the sequential QP of :func:`qpwash.pipeline.solve` (:mod:`qpwash.sqp`:
the legs' curvature, the trust region, the step test) with at most K
re-solves, each trial printed (status, J, exact legs, its step from the
linearisation point, accepted or not, trust region, the QP's pose weight
(``exact``, ``psd`` or ``no``), the exact-leg KKT residual, time; a backend's
message when not ``optimal``; fftcg's inertia correction where it acted), then the summary. ``SOLVER``
defaults to ``fftcg`` (operator form; others lifted), mid; ``CURVATURE``
(``psd``, ``exact``, ``off``) overrides the scenario's. An argument
``time_limit=SECONDS`` (anywhere) sets each solve's wall-clock limit (mid's
600 s by default; on a loaded machine a solve at N = 1e5 may need more).
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from qpwash._util import peak_rss_mb
from qpwash.pipeline import LEG_TOLERANCE_M, SolveOutcome, _solve_once, reduce
from qpwash.scenario import load_scenario
from qpwash.sixdof import SixDofProblem
from qpwash.sqp import Trial, exact_kkt, sequential_qp
from qpwash.workspace import exact_legs

TIME_LIMIT_S: float | None = None
"""Each solve's wall-clock limit [s] (``time_limit=SECONDS``; ``None``: the profile's)."""


def main(argv: list[str]) -> int:
    limits = [a for a in argv if a.startswith("time_limit=")]
    argv = [a for a in argv if not a.startswith("time_limit=")]
    if limits:
        global TIME_LIMIT_S
        TIME_LIMIT_S = float(limits[-1].split("=", 1)[1])
    if len(argv) not in (2, 3, 4, 5):
        print(__doc__, file=sys.stderr)
        return 2
    first = reduce(load_scenario(argv[0]))
    solver = argv[3] if len(argv) > 3 else "fftcg"
    form = "operator" if solver.startswith("fftcg") else "lifted"
    if len(argv) > 2 and argv[2] == "trust":
        return trust(first, int(argv[1]), solver, form, argv[4] if len(argv) > 4 else None)
    k, damping = int(argv[1]), float(argv[2]) if len(argv) > 2 else 1.0
    problem, point = first, None
    for it in range(k + 1):
        t0 = time.perf_counter()
        out = _solve_once(problem, solver, form, "mid", time_limit_s=TIME_LIMIT_S)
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


def trust(first: SixDofProblem, k: int, solver: str, form: str, curvature: str | None = None) -> int:
    """The sequential QP with its trust region and step test, each trial printed."""
    assert first.workspace is not None and first.hexapod is not None
    ws = dataclasses.replace(first.workspace, relinearise=k)
    if curvature is not None:
        ws = dataclasses.replace(ws, curvature=curvature)
    first = dataclasses.replace(first, workspace=ws)
    clock = [time.perf_counter()]

    def once(problem: SixDofProblem) -> SolveOutcome:
        clock[0] = time.perf_counter()
        return _solve_once(problem, solver, form, "mid", time_limit_s=TIME_LIMIT_S)

    def show(trial: Trial) -> None:
        seconds = time.perf_counter() - clock[0]
        problem, out = trial.problem, trial.outcome
        assert problem.coupling is not None
        rows = [i for i, label in enumerate(problem.coupling.labels) if label.startswith("trust")]
        if rows:  # the narrowest half width, the samples of a region, and the most common width (the cap)
            widths = problem.coupling.half_width(problem.n)[:, rows[0]]
            values, counts = np.unique(widths.round(12), return_counts=True)
            cap = float(values[np.argmax(counts)])
            region = int((np.abs(widths - cap) > 1e-9 * cap).sum())
            delta = f"{widths.min():.3g} m on {region} samples, {cap:.3g} m else"
        else:
            delta = "none"
        if out.trajectory is None:
            print(f"{trial.number:3d} {out.status} trust {delta}  {seconds:.1f} s", flush=True)
            return
        kkt = exact_kkt(first, out)
        residual = "none" if kkt is None else f"{kkt['stationarity_rel']:.1e}"
        print(
            f"{trial.number:3d} {out.status} J = {out.trajectory.cost:.9f}  exact legs {trial.legs_m:.2e} m  "
            f"step {trial.step_m:.2e} m  {'accepted' if trial.accepted else 'rejected'}  "
            f"ratio {trial.ratio:.3g}  trust {delta}  "
            f"weight {_kind(problem)}  KKT {residual}  {seconds:.1f} s",
            flush=True,
        )
        if out.status != "optimal":
            print(f"      {out.message[:300]}", flush=True)
        inertia = out.extras.get("inertia")
        if inertia and inertia["indefinite"]:  # fftcg's inertia correction acted on this QP
            print(
                f"      inertia correction: {inertia['steps']:.0f} steps with delta > 0, "
                f"{inertia['indefinite']:.0f} factorisations not positive definite",
                flush=True,
            )

    t0 = time.perf_counter()
    start = once(first)
    worst = exact_legs(first.hexapod, first.pose(start.trajectory.u_s)).worst if start.trajectory else None
    print(f"  0 {start.status} J = {start.trajectory.cost if start.trajectory else None}  exact legs {worst}")
    out = sequential_qp(first, start, once, callback=show)
    keys = (
        "sqp_iterations",
        "sqp_rejected",
        "trust_region_m",
        "trust_samples",
        "trust_active",
        "sqp_stop",
        "curvature",
    )
    print({key: out.extras[key] for key in keys}, f"J = {out.trajectory.cost if out.trajectory else None}")
    print(out.extras["sqp_stop_detail"])
    legs = out.extras.get("legs", {}).get("worst")
    print(f"status {out.status}, legs {legs}, kkt {out.extras['kkt_exact']}")
    print(f"total {time.perf_counter() - t0:.1f} s, peak RSS {peak_rss_mb():.0f} MB")
    return 0


def _kind(problem: SixDofProblem) -> str:
    """The QP's pose weight: ``exact``, ``psd`` or ``no``."""
    weight = problem.pose_weight
    return "no" if weight is None else ("psd" if weight.convex else "exact")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
