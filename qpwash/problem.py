"""The washout problem in discrete time (Cho et al., Eq. 11), before any QP form.

:class:`WashoutProblem` is what every QP form is built from: the discretised
vestibular model, the sampled real motion ``u_a``, the limits and the weights.
The cost of a simulator input ``u_s`` is

.. math::
    J = \\sum_{k=0}^{N} e(k)^T Q e(k) + u_s(k)^T R u_s(k),
    \\qquad e = K (\\tilde u_s - \\tilde u_a),

subject to the limits of :class:`~qpwash.simulator.SimulatorLimits` at
``k = 0..N`` with the platform starting at rest.

A window of a receding horizon (:mod:`qpwash.mpc`) is the same problem from
another start: the vestibular error state ``x0`` and the platform state
``p0 = (theta, v, d)`` at its first sample, and optionally a terminal
condition on the platform state after the last input: ``v = 0`` with
``theta`` and ``d`` inside their limits (the platform can stay where it is).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .discretize import DiscreteModel, discretize
from .scenario import Scenario
from .simulator import LIMIT_NAMES, SimulatorLimits

__all__ = ["FORMS", "WashoutProblem", "build_problem"]

FORMS = ("condensed", "lifted", "operator")
"""QP forms of one washout problem."""


@dataclass(frozen=True, eq=False)
class WashoutProblem:
    """Discrete-time washout problem.

    Parameters
    ----------
    model
        ZOH-discretised vestibular model.
    u_a
        Real motion, shape (N+1, 2): ``theta_dot`` [rad/s], ``a_x`` [m/s^2].
    limits
        Simulator limits.
    Q, R
        Diagonal weights (2,) on the sensation error and on the simulator input.
    x0
        Vestibular error state at the first sample (8,); ``None``: 0 (at rest).
    p0
        Platform state ``(theta [rad], v [m/s], d [m])`` at the first sample; ``None``: at rest.
    terminal
        Whether the platform state after the last input must have ``v = 0``
        and ``|theta|``, ``|d|`` inside their limits.
    """

    model: DiscreteModel
    u_a: NDArray[np.float64]
    limits: SimulatorLimits
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    x0: NDArray[np.float64] | None = None
    p0: NDArray[np.float64] | None = None
    terminal: bool = False

    def __post_init__(self) -> None:
        for name, size in (("x0", self.model.A.shape[0]), ("p0", 3)):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value, dtype=float)
                if value.shape != (size,) or not np.all(np.isfinite(value)):
                    raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
                object.__setattr__(self, name, None if not np.any(value) else value)

    @property
    def at_rest(self) -> bool:
        """Whether the problem starts at rest with no terminal condition (the offline problem)."""
        return self.x0 is None and self.p0 is None and not self.terminal

    @property
    def start(self) -> NDArray[np.float64]:
        """The platform state at the first sample (3,), zeros at rest."""
        return np.zeros(3) if self.p0 is None else self.p0

    def window(
        self,
        u_a: NDArray[np.float64],
        *,
        x0: NDArray[np.float64] | None = None,
        p0: NDArray[np.float64] | None = None,
        terminal: bool = False,
    ) -> WashoutProblem:
        """The same model, limits and weights over another ride, from another start."""
        return WashoutProblem(self.model, u_a, self.limits, self.Q, self.R, x0=x0, p0=p0, terminal=terminal)

    def platform_offsets(self) -> NDArray[np.float64]:
        """The free motion of ``(theta, v, d)`` from ``p0`` with zero input, at ``k = 0..n`` (n+1, 3)."""
        theta0, v0, d0 = self.start
        k = np.arange(self.n + 1, dtype=float)
        return np.column_stack([np.full(k.size, theta0), np.full(k.size, v0), d0 + k * self.dt * v0])

    def free_response(self) -> NDArray[np.float64]:
        """Sensed outputs of the initial vestibular error state alone, ``C A^k x0`` (n, 2)."""
        if self.x0 is None:
            return np.zeros((self.n, 2))
        return np.einsum("kij,j->ki", self.model.observability(self.n), self.x0)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return self.model.dt

    @property
    def N(self) -> int:
        """Index of the last sample."""
        return int(self.u_a.shape[0] - 1)

    @property
    def n(self) -> int:
        """Number of samples, N + 1."""
        return int(self.u_a.shape[0])

    def limit_vector(self) -> NDArray[np.float64]:
        """The five limits in :data:`~qpwash.simulator.LIMIT_NAMES` order."""
        return np.array([self.limits.limit(name) for name in LIMIT_NAMES])


def build_problem(scenario: Scenario) -> WashoutProblem:
    """Reduce a :class:`~qpwash.scenario.Scenario` to a :class:`WashoutProblem`."""
    model = discretize(scenario.vestibular, scenario.dt, scenario.limits.head_offset)
    return WashoutProblem(
        model=model,
        u_a=scenario.ride.u,
        limits=scenario.limits,
        Q=np.asarray(scenario.Q, dtype=float),
        R=np.asarray(scenario.R, dtype=float),
    )
