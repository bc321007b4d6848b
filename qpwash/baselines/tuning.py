"""Limit-driven tuning of a baseline filter: a deterministic bisection on one gain.

The paper tunes the LQR weights "until u_s satisfies all the simulator
constraints" (Cho et al., Sec. 2). qpwash makes that a reproducible search
on one scalar *gain* ``g > 0`` that makes the filter more aggressive as it
grows (for the LQR, ``g = 1/rho`` with the weights ``rho R_d`` and
``rho R``; for the classical filter, ``g`` scales the channel gains).

Stopping rule
-------------
A trial is *feasible* when the relative violation of every watched limit,
recomputed by :func:`qpwash.trajectory.evaluate`, is at most ``tolerance``.

1. Try ``g = start`` (clipped to ``max_gain``).
2. If it is feasible, multiply ``g`` by ``factor`` until a trial is
   infeasible or ``g`` reaches ``max_gain`` (then stop there: the limits do
   not bind). If it is infeasible, divide by ``factor`` until a trial is
   feasible; after ``max_decades`` divisions (or ``max_trials`` trials)
   :class:`TuningError` is raised.
3. Bisect geometrically, ``g = sqrt(lo hi)``, keeping ``lo`` feasible and
   ``hi`` infeasible, until ``hi / lo <= 1 + scale_rtol`` or ``max_trials``
   trials have been run.

The answer is always the last feasible gain ``lo``, so the returned
trajectory meets every watched limit. Feasibility need not be monotone in
``g``; the bisection then finds *a* feasible/infeasible boundary, not
necessarily the largest feasible gain.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..errors import QpwashError
from ..simulator import LIMIT_NAMES
from ..trajectory import Trajectory

__all__ = ["TuningError", "TuningResult", "tune_gain"]


class TuningError(QpwashError, RuntimeError):
    """No feasible gain was found (or a trial could not be designed)."""


@dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`tune_gain`.

    Attributes
    ----------
    gain
        The accepted (feasible) gain [-].
    trials
        Number of filter evaluations run.
    converged
        True if the bracket closed to ``scale_rtol`` or ``max_gain`` was feasible.
    bound
        ``"bracket"`` (a feasible/infeasible pair was found), ``"max_gain"``
        (``max_gain`` itself is feasible) or ``"unbracketed"`` (still feasible
        after ``max_decades`` increases, or the trial budget ran out first).
    history
        ``(gain, max relative violation, J)`` of every trial, in order.
    trajectory
        The trajectory at ``gain``.
    """

    gain: float
    trials: int
    converged: bool
    bound: str
    history: tuple[tuple[float, float, float], ...]
    trajectory: Trajectory

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the trajectory)."""
        return {
            "gain": self.gain,
            "trials": self.trials,
            "converged": self.converged,
            "bound": self.bound,
            "history": [{"gain": g, "max_violation_rel": v, "cost": j} for g, v, j in self.history],
        }


def _worst(traj: Trajectory, names: Sequence[str]) -> float:
    return max(traj.relative_violation[name] for name in names)


def tune_gain(
    trial: Callable[[float], Trajectory],
    *,
    limits: Sequence[str] = LIMIT_NAMES,
    start: float = 1.0,
    max_gain: float = math.inf,
    tolerance: float = 1e-9,
    scale_rtol: float = 1e-3,
    max_trials: int = 60,
    factor: float = 10.0,
    max_decades: int = 12,
) -> TuningResult:
    """Find a large feasible gain by bracketing and geometric bisection.

    Parameters
    ----------
    trial
        ``trial(g)`` returns the evaluated trajectory of the filter at gain ``g``.
    limits
        Names (from :data:`~qpwash.simulator.LIMIT_NAMES`) of the limits to meet.
    start
        First gain tried, > 0.
    max_gain
        Largest gain allowed (``inf`` for none).
    tolerance
        Largest accepted relative violation of a limit [-].
    scale_rtol
        Bisection stops when ``hi / lo <= 1 + scale_rtol``.
    max_trials
        Budget of trials (the bracket phase counts too).
    factor
        Bracketing step, > 1.
    max_decades
        Bracketing steps allowed in each direction.

    Raises
    ------
    TuningError
        If no feasible gain is found within ``max_decades`` reductions or ``max_trials`` trials.
    """
    unknown = [name for name in limits if name not in LIMIT_NAMES]
    if unknown:
        raise ValueError(f"unknown limit names {unknown}; expected a subset of {LIMIT_NAMES}")
    if not (start > 0 and max_gain > 0 and factor > 1 and scale_rtol > 0 and max_trials >= 1):
        raise ValueError(
            f"need start, max_gain > 0, factor > 1, scale_rtol > 0, max_trials >= 1; got "
            f"{start}, {max_gain}, {factor}, {scale_rtol}, {max_trials}"
        )
    history: list[tuple[float, float, float]] = []

    def run(g: float) -> tuple[bool, Trajectory]:
        traj = trial(g)
        worst = _worst(traj, limits)
        history.append((g, worst, traj.cost))
        return worst <= tolerance, traj

    g = min(start, max_gain)
    ok, traj = run(g)
    lo: tuple[float, Trajectory] | None = (g, traj) if ok else None
    hi: float | None = None if ok else g
    if ok:
        for _ in range(max_decades):
            if g >= max_gain or len(history) >= max_trials:
                break
            g = min(g * factor, max_gain)
            ok, traj = run(g)
            if not ok:
                hi = g
                break
            lo = (g, traj)
    else:
        for _ in range(max_decades):
            if len(history) >= max_trials:
                break
            g /= factor
            ok, traj = run(g)
            if ok:
                lo = (g, traj)
                break
            hi = g
    if lo is None:
        raise TuningError(
            f"no feasible gain found down to {g:.3g} after {len(history)} trials "
            f"(worst relative violation {history[-1][1]:.3g} > tolerance {tolerance:g})"
        )
    if hi is None:  # every trial was feasible
        bound = "max_gain" if lo[0] >= max_gain else "unbracketed"
        return TuningResult(lo[0], len(history), bound == "max_gain", bound, tuple(history), lo[1])
    while hi / lo[0] > 1 + scale_rtol and len(history) < max_trials:
        g = math.sqrt(lo[0] * hi)
        ok, traj = run(g)
        if ok:
            lo = (g, traj)
        else:
            hi = g
    converged = hi / lo[0] <= 1 + scale_rtol
    return TuningResult(lo[0], len(history), converged, "bracket", tuple(history), lo[1])
