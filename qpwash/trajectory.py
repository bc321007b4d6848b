"""From a simulator input back to physics: platform states, sensations, cost, violations.

Everything here is recomputed by simulation from ``u_s`` alone: the platform
kinematics by the exact ZOH recursions and the sensed signals by a recursive
filter per vestibular channel. No number is taken from a QP solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .problem import WashoutProblem
from .simulator import LIMIT_NAMES, platform_states

__all__ = ["CSV_COLUMNS", "Trajectory", "evaluate"]

CSV_COLUMNS = (
    "t",
    "theta_dot_a",
    "a_x_a",
    "theta_dot_s",
    "a_x_s",
    "theta_s",
    "v_s",
    "d_s",
    "q_hat_a",
    "a_hat_a",
    "q_hat_s",
    "a_hat_s",
)
"""Columns of ``qpwash solve``'s CSV output, in order (SI units)."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulator trajectory and its evaluation against the real motion.

    Attributes
    ----------
    t
        Sample times [s].
    u_a, u_s
        Real and simulator inputs (N+1, 2): ``theta_dot`` [rad/s], ``a_x`` [m/s^2].
    theta, v, d
        Platform pitch [rad], velocity [m/s], displacement [m].
    y_a, y_s
        Sensed ``[q_hat, a_hat]`` of the real and the simulated motion.
    cost
        ``J = sum_k e'Qe + u_s'R u_s`` with ``e = y_s - y_a``.
    violation
        Absolute excess over each limit (>= 0), keyed by :data:`LIMIT_NAMES`.
    relative_violation
        ``violation / limit`` (0 for an infinite limit).
    """

    t: NDArray[np.float64]
    u_a: NDArray[np.float64]
    u_s: NDArray[np.float64]
    theta: NDArray[np.float64]
    v: NDArray[np.float64]
    d: NDArray[np.float64]
    y_a: NDArray[np.float64]
    y_s: NDArray[np.float64]
    cost: float
    violation: dict[str, float]
    relative_violation: dict[str, float]

    @property
    def max_violation_rel(self) -> float:
        """Largest relative violation over all limits."""
        return max(self.relative_violation.values())

    def columns(self) -> dict[str, NDArray[np.float64]]:
        """The CSV columns of :data:`CSV_COLUMNS` as arrays."""
        return {
            "t": self.t,
            "theta_dot_a": self.u_a[:, 0],
            "a_x_a": self.u_a[:, 1],
            "theta_dot_s": self.u_s[:, 0],
            "a_x_s": self.u_s[:, 1],
            "theta_s": self.theta,
            "v_s": self.v,
            "d_s": self.d,
            "q_hat_a": self.y_a[:, 0],
            "a_hat_a": self.y_a[:, 1],
            "q_hat_s": self.y_s[:, 0],
            "a_hat_s": self.y_s[:, 1],
        }


def evaluate(problem: WashoutProblem, u_s: NDArray[np.float64]) -> Trajectory:
    """Simulate ``u_s`` (N+1, 2) and judge it: cost and limit violations.

    Raises
    ------
    ValueError
        If ``u_s`` does not have the problem's shape or is not finite.
    """
    u_s = np.asarray(u_s, dtype=float)
    if u_s.shape != problem.u_a.shape:
        raise ValueError(f"u_s must have shape {problem.u_a.shape}, got {u_s.shape}")
    if not np.all(np.isfinite(u_s)):
        raise ValueError("u_s has non-finite entries")
    dt = problem.dt
    theta, v, d = platform_states(u_s, dt)
    y_a = problem.model.simulate(problem.u_a)
    y_s = problem.model.simulate(u_s)
    e = y_s - y_a
    cost = float(np.sum(e**2 @ problem.Q) + np.sum(u_s**2 @ problem.R))
    values = {"theta_dot": u_s[:, 0], "a_x": u_s[:, 1], "theta": theta, "v": v, "d": d}
    violation: dict[str, float] = {}
    relative: dict[str, float] = {}
    for name in LIMIT_NAMES:
        limit = problem.limits.limit(name)
        excess = float(max(np.max(np.abs(values[name])) - limit, 0.0))
        violation[name] = excess
        relative[name] = excess / limit if np.isfinite(limit) else 0.0
    return Trajectory(
        t=np.arange(problem.n, dtype=np.float64) * dt,
        u_a=problem.u_a,
        u_s=u_s,
        theta=theta,
        v=v,
        d=d,
        y_a=y_a,
        y_s=y_s,
        cost=cost,
        violation=violation,
        relative_violation=relative,
    )
