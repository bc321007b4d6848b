"""Sensation and workspace metrics of a judged trajectory (any method).

For the sensed channels ``c in {q_hat, a_hat}`` with ``e_c = y_s,c - y_a,c``
over the samples ``k = 0..N``:

.. math::
    \\mathrm{RMSE}_c = \\sqrt{\\tfrac{1}{N+1}\\textstyle\\sum_k e_c(k)^2}, \\qquad
    \\mathrm{peak}_c = \\max_k |e_c(k)|, \\qquad
    \\rho_c = \\frac{\\sum_k (y_{s}-\\bar y_{s})(y_{a}-\\bar y_{a})}
              {\\sqrt{\\sum_k (y_{s}-\\bar y_{s})^2 \\sum_k (y_{a}-\\bar y_{a})^2}}

(Pearson correlation; ``None`` when either signal is constant, e.g. the
sensed pitch rate of a pure surge ride). Workspace use is the peak of each
limited quantity as a fraction of its limit, ``max_k |x(k)| / x_max`` (0 for
an infinite limit); a value above 1 is a violation. The cost ``J`` and the
violations are those of :func:`qpwash.trajectory.evaluate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..simulator import LIMIT_NAMES, SimulatorLimits
from ..trajectory import Trajectory

__all__ = ["CHANNELS", "Metrics", "correlation", "metrics"]

CHANNELS = ("q_hat", "a_hat")
"""Sensed channels: pitch rate [rad/s] and specific force [m/s^2]."""


@dataclass(frozen=True)
class Metrics:
    """Metrics of one trajectory (units of the channel or of the limit).

    Attributes
    ----------
    cost
        ``J`` of :func:`~qpwash.trajectory.evaluate` [-].
    rmse, peak_error
        Per sensed channel [rad/s for q_hat, m/s^2 for a_hat].
    correlation
        Per sensed channel, Pearson ``rho`` in [-1, 1] or ``None``.
    workspace
        Per limit, peak magnitude over the limit [-].
    violation, relative_violation
        Per limit, as in :class:`~qpwash.trajectory.Trajectory`.
    """

    cost: float
    rmse: dict[str, float]
    peak_error: dict[str, float]
    correlation: dict[str, float | None]
    workspace: dict[str, float]
    violation: dict[str, float]
    relative_violation: dict[str, float]

    @property
    def max_violation_rel(self) -> float:
        """Largest relative violation [-]."""
        return max(self.relative_violation.values())

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {
            "cost": self.cost,
            "rmse": dict(self.rmse),
            "peak_error": dict(self.peak_error),
            "correlation": dict(self.correlation),
            "workspace": dict(self.workspace),
            "violation": dict(self.violation),
            "relative_violation": dict(self.relative_violation),
            "max_violation_rel": self.max_violation_rel,
        }


def correlation(x: NDArray[np.float64], y: NDArray[np.float64]) -> float | None:
    """Pearson correlation of two equal-length signals, ``None`` if either is constant."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"need two 1-D signals of equal length, got shapes {x.shape} and {y.shape}")
    if np.ptp(x) == 0.0 or np.ptp(y) == 0.0:
        return None
    x = x - np.mean(x)
    y = y - np.mean(y)
    sx, sy = float(np.sqrt(np.sum(x**2))), float(np.sqrt(np.sum(y**2)))
    return float(np.clip(np.sum(x * y) / (sx * sy), -1.0, 1.0))


def metrics(trajectory: Trajectory, limits: SimulatorLimits) -> Metrics:
    """Compute :class:`Metrics` of a trajectory against the limits it was judged with."""
    e = trajectory.y_s - trajectory.y_a
    rmse = {c: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, c in enumerate(CHANNELS)}
    peak = {c: float(np.max(np.abs(e[:, i]))) for i, c in enumerate(CHANNELS)}
    corr = {c: correlation(trajectory.y_s[:, i], trajectory.y_a[:, i]) for i, c in enumerate(CHANNELS)}
    values = {
        "theta_dot": trajectory.u_s[:, 0],
        "a_x": trajectory.u_s[:, 1],
        "theta": trajectory.theta,
        "v": trajectory.v,
        "d": trajectory.d,
    }
    workspace = {}
    for name in LIMIT_NAMES:
        limit = limits.limit(name)
        peak_value = float(np.max(np.abs(values[name])))
        workspace[name] = 0.0 if math.isinf(limit) else peak_value / limit
    return Metrics(
        cost=trajectory.cost,
        rmse=rmse,
        peak_error=peak,
        correlation=corr,
        workspace=workspace,
        violation=dict(trajectory.violation),
        relative_violation=dict(trajectory.relative_violation),
    )
