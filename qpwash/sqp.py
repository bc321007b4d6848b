"""The sequential QP of a hexapod: exact legs after the solve, with a trust region on the pose.

The QP sees the six legs linearised about a pose. After a solve the exact
(nonlinear) leg lengths of the answer are recomputed; while they exceed a
stroke by more than :data:`LEG_TOLERANCE_M`, the legs are linearised about the
answer's pose and the QP solved again. Plain re-linearisation converges fast
where the answer is pinned by curvature of the cost, but in directions the
cost hardly sees (the platform's x-y position during a long sustained tilt)
the QP's answer sits at a vertex of the linearised legs, and the next
linearisation can send it back: on the whole JSBSim c1722 ride it cycles with
period 2, 3.2 mm over a stroke (``results/sixdof/hexapod-c1722-sqp-trace.txt``).
The QP ignores the legs' curvature, so nothing damps the step.

Hence a trust region, as in sequential linear programming: a trial answer is
accepted when it reduces the worst exact excess (to at most ``ACCEPT`` of the
current one, or within the tolerance); once the legs hold, a trial is accepted
only if they still hold (the current pose is feasible for the next QP, so its
cost cannot rise by more than the QP's tolerance). A rejected trial shrinks
the region to ``SHRINK`` times its step and is solved again about the same
pose, now with rows ``|q(k) - q_c(k)| <= delta`` on the pose at every sample
(angles: ``delta`` over the platform joint radius), which bound the
linearisation error by ``O(delta^2)``. An accepted trial keeps the region (a
larger one was just rejected); a trial that fails (a region too small to undo
the current excess makes the QP infeasible) doubles it. Rest lies outside the
region, so the trial carries the current answer as a start for interior
points that need one (:attr:`qpwash.sixdof.SixDofProblem.start`). A re-solve that
ends without ``optimal`` but with an answer is judged like any other (its
answer is a linearisation point; it is returned only if no optimal one follows).
The loop stops when the legs hold, the last step was not held back by the
region and the answer is ``optimal``
(the answer is then optimal for the legs linearised at the previous answer,
no trust row active, and the exact legs hold; it is *not* checked that a
linearisation at the answer itself would leave it in place, so it is a KKT
point of the exact problem only up to the last step, reported as
``sqp_last_step_m``), when the legs hold but a step held by the region
lowers J by less than ``STALL`` (relative), when the legs hold but a re-solve
is refused only because it is not ``optimal`` and costs more (the backend,
not the linearisation, is then the limit), when the region shrinks below
``MIN_TRUST_M``, or after the scenario's ``relinearise`` re-solves.

The outcome returned is the last accepted one, with in ``extras``:
``legs`` (its exact legs), ``sqp_iterations`` (re-solves, rejected ones
included), ``sqp_rejected``, ``sqp_last_step_m`` (the largest pose change of the last
accepted re-solve from its linearisation point [m], angles times the joint
radius; ``None`` without one), ``trust_region_m`` (the last region, ``None``
when never used), ``trust_active`` (the returned answer's step reached the
region: its cost is then that of a restricted QP, not certified as the exact
problem's optimum) and ``sqp_stop`` (why the loop ended).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .outcome import SolveOutcome
from .sixdof import SixDofProblem
from .solvers import Status
from .workspace import exact_legs

__all__ = ["ACCEPT", "LEG_TOLERANCE_M", "MIN_TRUST_M", "SHRINK", "STALL", "sequential_qp"]

LEG_TOLERANCE_M = 1e-6
"""Exact leg excess [m] up to which a hexapod solve's legs hold (the sequential QP stops there)."""

ACCEPT = 0.9
"""A trial is accepted while the legs are over if it brings the worst excess to at most this fraction."""

SHRINK = 0.25
"""A rejected trial's trust region: this fraction of its step."""

MIN_TRUST_M = 1e-9
"""A trust region below this [m] ends the loop (the pose's rows would be rounding noise)."""

STALL = 1e-9
"""Once the legs hold, a step held by the region that lowers J by less than this (relative) ends the loop."""


def sequential_qp(
    problem: SixDofProblem, outcome: SolveOutcome, solve_once: Callable[[SixDofProblem], SolveOutcome]
) -> SolveOutcome:
    """Re-linearise and re-solve a hexapod problem until its exact legs hold (module docstring).

    Parameters
    ----------
    problem
        The six-DOF problem with a hexapod, as first solved (legs linearised about the neutral pose).
    outcome
        Its first solve.
    solve_once
        One judged solve of a (re-linearised) problem.
    """
    assert problem.workspace is not None and problem.hexapod is not None
    budget = problem.workspace.relinearise
    radius = problem.hexapod.platform_radius
    spent = _times(outcome)
    best = outcome
    solves = rejected = 0
    delta = math.inf
    trust_active = False
    last_step: float | None = None
    stop = "the first solve failed"
    if outcome.trajectory is not None:
        pose = problem.pose(outcome.trajectory.u_s)
        legs = exact_legs(problem.hexapod, pose)
        outcome.extras["legs"] = legs.as_dict()
        stop = "legs hold"
        while not (legs.worst <= LEG_TOLERANCE_M and not trust_active and best.status is Status.OPTIMAL):
            if solves >= budget:
                stop = f"{budget} re-solves spent" if budget else "re-linearisation is off (relinearise = 0)"
                break
            trust = None if math.isinf(delta) else delta
            start = None if trust is None else best.trajectory.u_s  # rest is outside the trust region
            trial = solve_once(dataclasses.replace(problem.relinearised(pose, trust), start=start))
            solves += 1
            spent = [a + b for a, b in zip(spent, _times(trial), strict=True)]
            if trial.trajectory is None:
                if math.isinf(delta):
                    stop = f"a re-solve ended {trial.status} without an answer: {trial.message}"
                    break
                rejected += 1
                delta *= 2.0
                continue
            t_pose = problem.pose(trial.trajectory.u_s)
            t_legs = exact_legs(problem.hexapod, t_pose)
            step = _step(t_pose - pose, radius)
            feasible = legs.worst <= LEG_TOLERANCE_M
            if feasible:  # stay feasible; a trial that is not optimal must not cost more
                accept = t_legs.worst <= LEG_TOLERANCE_M and (
                    trial.status is Status.OPTIMAL or trial.trajectory.cost <= best.trajectory.cost
                )
            else:
                accept = t_legs.worst <= max(LEG_TOLERANCE_M, ACCEPT * legs.worst)
            if accept:
                gain = best.trajectory.cost - trial.trajectory.cost
                trust_active = not math.isinf(delta) and step >= 0.99 * delta
                pose, legs, best, last_step = t_pose, t_legs, trial, step
                best.extras["legs"] = legs.as_dict()
                if feasible and trust_active and gain <= STALL * abs(trial.trajectory.cost):
                    stop = "legs hold; the trust region holds the step but J no longer falls"
                    break
            else:
                rejected += 1
                if feasible and t_legs.worst <= LEG_TOLERANCE_M:  # refused for its status: no region helps
                    stop = f"legs hold, but the re-solves end {trial.status}, not optimal"
                    break
                if step <= 1e-12:
                    stop = "stalled: a trial that does not move leaves the legs over"
                    break
                delta = SHRINK * min(delta, step)
                if delta < MIN_TRUST_M:
                    stop = f"stalled: the trust region shrank below {MIN_TRUST_M:g} m"
                    break
    best.extras["sqp_iterations"] = solves
    best.extras["sqp_rejected"] = rejected
    best.extras["sqp_last_step_m"] = last_step
    best.extras["trust_region_m"] = None if math.isinf(delta) else delta
    best.extras["trust_active"] = trust_active
    best.extras["sqp_stop"] = stop
    if solves:
        best.build_time_s, best.setup_time_s, best.solve_time_s, best.compile_time_s = spent
    return best


def _times(outcome: SolveOutcome) -> list[float]:
    times = (outcome.build_time_s, outcome.setup_time_s, outcome.solve_time_s, outcome.compile_time_s)
    return [t if np.isfinite(t) else 0.0 for t in times]


def _step(change: np.ndarray, radius: float) -> float:
    """The largest pose change [m]: translations as they are, angles times the joint radius."""
    scale = np.array([1.0, 1.0, 1.0, radius, radius, radius])
    return float(np.max(np.abs(change) * scale, initial=0.0))
