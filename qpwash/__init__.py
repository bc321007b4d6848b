"""qpwash: QP-based optimal washout trajectories for a motion simulator.

The pipeline, one module each: scenario (:mod:`qpwash.scenario`) ->
vestibular model (:mod:`qpwash.vestibular`) and limits (:mod:`qpwash.simulator`)
-> discretisation (:mod:`qpwash.discretize`) -> washout problem
(:mod:`qpwash.problem`) -> QP forms (:mod:`qpwash.forms`) -> solver backends
(:mod:`qpwash.solvers`) -> trajectory and its recomputed evaluation
(:mod:`qpwash.trajectory`).

The names below are loaded from their modules on first use (:pep:`562`), so
that ``import qpwash`` (and ``qpwash --version``, ``qpwash --help``) does not
import SciPy, numba or a solver stack.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_WHERE = {
    "InputError": "errors",
    "QpwashError": "errors",
    "ScenarioError": "errors",
    "SolverNotFound": "errors",
    "FORMS": "problem",
    "WashoutProblem": "problem",
    "build_problem": "problem",
    "Ride": "ride",
    "builtin_ride": "ride",
    "random_attitude_ride": "ride",
    "random_ride": "ride",
    "ride_from_csv": "ride",
    "Scenario": "scenario",
    "load_scenario": "scenario",
    "scenario_from_dict": "scenario",
    "SimulatorLimits": "simulator",
    "simulator_preset": "simulator",
    "Trajectory": "trajectory",
    "evaluate": "trajectory",
    "VestibularModel": "vestibular",
    "vestibular_preset": "vestibular",
    "solve": "pipeline",
}
"""Each public name and the module (under ``qpwash``) that defines it."""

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
    "solve",
    "vestibular_preset",
]

if TYPE_CHECKING:
    from .errors import InputError, QpwashError, ScenarioError, SolverNotFound
    from .pipeline import solve
    from .problem import FORMS, WashoutProblem, build_problem
    from .ride import Ride, builtin_ride, random_attitude_ride, random_ride, ride_from_csv
    from .scenario import Scenario, load_scenario, scenario_from_dict
    from .simulator import SimulatorLimits, simulator_preset
    from .trajectory import Trajectory, evaluate
    from .vestibular import VestibularModel, vestibular_preset


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'qpwash' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return list(__all__)
