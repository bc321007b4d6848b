"""QP, LQR and classical washout on one ride, judged by the same yardstick.

Each method produces a simulator input ``u_s``; every one is judged by
:func:`qpwash.trajectory.evaluate` on the same
:class:`~qpwash.problem.WashoutProblem`, so the costs ``J`` and the
violations are directly comparable and the ratios ``J_lqr / J_qp`` and
``J_classical / J_qp`` are meaningful.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from ..pipeline import SolveOutcome, solve
from ..problem import build_problem
from ..scenario import Scenario
from ..solvers import Status
from ..trajectory import Trajectory
from ..watchdog import solve_with_watchdog
from .classical import ClassicalWashout, classical_parameters, classical_washout
from .lqr import LQRWashout, lqr_parameters, lqr_washout
from .metrics import metrics

__all__ = ["METHODS", "Comparison", "compare"]

METHODS = ("qp", "lqr", "classical")
"""Methods compared, in report order."""


@dataclass(frozen=True, eq=False)
class Comparison:
    """The three methods on one scenario.

    Attributes
    ----------
    scenario
        The scenario.
    qp
        The QP solve (its trajectory is ``None`` if the backend gave no answer).
    lqr, classical
        The tuned baselines.
    times
        Wall time of each method [s].
    """

    scenario: Scenario
    qp: SolveOutcome
    lqr: LQRWashout
    classical: ClassicalWashout
    times: dict[str, float]

    def trajectories(self) -> dict[str, Trajectory]:
        """Trajectory of each method that has one, in :data:`METHODS` order."""
        out = {"qp": self.qp.trajectory, "lqr": self.lqr.trajectory, "classical": self.classical.trajectory}
        return {k: v for k, v in out.items() if v is not None}

    @property
    def ratios_valid(self) -> bool:
        """Whether the J ratios compare with the optimal QP: its judged status is ``optimal``."""
        return self.qp.trajectory is not None and self.qp.status is Status.OPTIMAL

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: metrics per method, tuning, ratios of J.

        ``qp_status`` is the QP's judged status and ``ratios_valid`` says
        whether it is ``optimal``: if not, ``J_qp`` is not the optimum and the
        ratios (``null`` without a QP solution) understate what the QP washout
        gains over the baselines.
        """
        limits = self.scenario.limits
        qp_summary = self.qp.summary()
        methods: dict[str, Any] = {
            "qp": {
                "status": qp_summary["status"],
                "backend_status": qp_summary["backend_status"],
                "solver": self.qp.solver,
                "form": self.qp.form,
                "accuracy": self.qp.accuracy,
                "solve_time_s": self.qp.solve_time_s,
                "metrics": metrics(self.qp.trajectory, limits).as_dict() if self.qp.trajectory else None,
                "message": self.qp.message,
            },
            "lqr": {"metrics": metrics(self.lqr.trajectory, limits).as_dict(), **self.lqr.summary()},
            "classical": {
                "metrics": metrics(self.classical.trajectory, limits).as_dict(),
                **self.classical.summary(),
            },
        }
        for name in METHODS:
            methods[name]["time_s"] = self.times[name]
        j_qp = self.qp.trajectory.cost if self.qp.trajectory else None
        ratios = {
            f"J_{name}/J_qp": (getattr(self, name).trajectory.cost / j_qp if j_qp else None)
            for name in ("lqr", "classical")
        }
        return {
            "name": self.scenario.name,
            "N": self.scenario.N,
            "dt": self.scenario.dt,
            "limits": limits.as_dict(),
            "methods": methods,
            "qp_status": qp_summary["status"],
            "ratios_valid": self.ratios_valid,
            "ratios": ratios,
            "tuning_trials": {"lqr": self.lqr.tuning.trials, "classical": self.classical.trials},
        }


def compare(
    scenario: Scenario,
    *,
    solver: str = "piqp",
    form: str | None = None,
    accuracy: str = "high",
    time_limit_s: float | None = None,
) -> Comparison:
    """Run the QP (``solver``, ``form``, ``accuracy``), the LQR and the classical washout.

    The baselines' parameters come from the scenario's ``[lqr]`` and
    ``[classical]`` tables (see :mod:`~.tables`), validated before any work.
    With ``time_limit_s`` [s] the QP runs under
    :func:`~qpwash.watchdog.solve_with_watchdog` with that limit (killed past
    it, status ``time_limit``); without, in this process.
    """
    lqr_params = lqr_parameters(scenario)
    classical_params = classical_parameters(scenario)
    problem = build_problem(scenario)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    if time_limit_s is None:
        qp = solve(problem, solver, form, accuracy)
    else:
        qp = solve_with_watchdog(problem, solver, form, accuracy, time_limit_s=time_limit_s)
    times["qp"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    lqr = lqr_washout(scenario, lqr_params, problem=problem)
    times["lqr"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    classical = classical_washout(scenario, classical_params, problem=problem)
    times["classical"] = time.perf_counter() - t0
    return Comparison(scenario, qp, lqr, classical, times)
