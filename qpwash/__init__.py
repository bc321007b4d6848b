"""qpwash: QP-based optimal washout trajectories for a motion simulator.

The pipeline, one module each: scenario (:mod:`qpwash.scenario`) ->
vestibular model (:mod:`qpwash.vestibular`) and limits (:mod:`qpwash.simulator`)
-> discretisation (:mod:`qpwash.discretize`) -> washout problem
(:mod:`qpwash.problem`) -> QP forms (:mod:`qpwash.forms`) -> solver backends
(:mod:`qpwash.solvers`) -> trajectory and its recomputed evaluation
(:mod:`qpwash.trajectory`).
"""

from __future__ import annotations

from .errors import InputError, QpwashError, ScenarioError, SolverNotFound
from .problem import FORMS, WashoutProblem, build_problem
from .ride import Ride, builtin_ride, random_attitude_ride, random_ride, ride_from_csv
from .scenario import Scenario, load_scenario, scenario_from_dict
from .simulator import SimulatorLimits, simulator_preset
from .trajectory import Trajectory, evaluate
from .vestibular import VestibularModel, vestibular_preset

__version__ = "0.1.0"

__all__ = [
    "FORMS",
    "InputError",
    "QpwashError",
    "Ride",
    "Scenario",
    "ScenarioError",
    "SimulatorLimits",
    "SolverNotFound",
    "Trajectory",
    "VestibularModel",
    "WashoutProblem",
    "__version__",
    "build_problem",
    "builtin_ride",
    "evaluate",
    "load_scenario",
    "random_attitude_ride",
    "random_ride",
    "ride_from_csv",
    "scenario_from_dict",
    "simulator_preset",
    "vestibular_preset",
]
