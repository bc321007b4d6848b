"""The washout problem in discrete time (Cho et al., Eq. 11), before any QP form.

:class:`WashoutProblem` is what every QP form is built from: the discretised
vestibular model, the sampled real motion ``u_a``, the limits and the weights.
The cost of a simulator input ``u_s`` is

.. math::
    J = \\sum_{k=0}^{N} e(k)^T Q e(k) + u_s(k)^T R u_s(k),
    \\qquad e = K (\\tilde u_s - \\tilde u_a),

subject to the limits of :class:`~qpwash.simulator.SimulatorLimits` at
``k = 0..N`` with the platform starting at rest.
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
    """

    model: DiscreteModel
    u_a: NDArray[np.float64]
    limits: SimulatorLimits
    Q: NDArray[np.float64]
    R: NDArray[np.float64]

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
