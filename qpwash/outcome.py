"""The record of one judged solve (:class:`SolveOutcome`), shared by :mod:`.pipeline` and :mod:`.sqp`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .certificate import Certificate
from .forms.standard import Residuals
from .solvers import Status
from .solvers.cpu import instruction_set, piqp_build

__all__ = ["SolveOutcome"]


@dataclass
class SolveOutcome:
    """Everything one solve produced, judged by recomputation.

    ``limit_lam`` and ``coupling_lam`` keep the answer's signed multipliers
    (per pair (N+1, 5), and the coupled rows' (N+1, m)) for a problem with a
    hexapod only: the sequential QP builds the legs' curvature and the exact
    KKT residual from them (:mod:`qpwash.sqp`). Other solves drop them (memory
    at large N).
    """

    solver: str
    form: str
    accuracy: str
    status: Status
    backend_status: Status
    native_status: str
    trajectory: Any  # Trajectory, or a qpwash.sixdof.Trajectory6; None without an answer
    residuals: Residuals | None
    iterations: int | None
    build_time_s: float
    setup_time_s: float
    solve_time_s: float
    peak_rss_mb: float
    N: int
    dt: float
    n_var: int
    n_con: int
    nnz: int
    message: str = ""
    extras: dict[str, Any] = field(default_factory=dict)
    certificate: Certificate | None = None
    found: bool = False
    compile_time_s: float = 0.0
    """Seconds the backend's ``prepare`` took before the clock (compiling or loading its kernels)."""
    limit_lam: list[Any] | None = None
    coupling_lam: Any = None

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (the ``OUT.json`` of ``qpwash solve``)."""
        traj = self.trajectory
        res = self.residuals.as_dict() if self.residuals else {}
        six: dict[str, Any] = {}
        if traj is not None and hasattr(traj, "pairs"):
            six["pairs"] = list(traj.pairs)
        if "legs" in self.extras:
            six["legs"] = self.extras["legs"]
            for key, default in (
                ("sqp_iterations", 0),
                ("sqp_rejected", 0),
                ("sqp_last_step_m", None),
                ("trust_region_m", None),
                ("trust_samples", 0),
                ("trust_active", False),
                ("sqp_stop", ""),
                ("sqp_stop_detail", ""),
                ("curvature", "off"),
                ("sqp_fallbacks", 0),
                ("pose_weight", None),
                ("qp_minimised", "J"),
                ("pose_weight_term", None),
                ("kkt_exact", None),
            ):
                six[key] = self.extras.get(key, default)
        return {
            **six,
            "N": self.N,
            "dt": self.dt,
            "solver": self.solver,
            "form": self.form,
            "accuracy": self.accuracy,
            "status": str(self.status),
            "backend_status": str(self.backend_status),
            "native_status": self.native_status,
            "cost": traj.cost if traj else None,
            "violation": traj.violation if traj else None,
            "relative_violation": traj.relative_violation if traj else None,
            "max_violation_rel": traj.max_violation_rel if traj else None,
            "primal_residual": res.get("primal_residual"),
            "dual_residual": res.get("dual_residual"),
            "duality_gap": res.get("duality_gap"),
            "found": self.found,
            "certificate": self.certificate.as_dict() if self.certificate else None,
            "build_time_s": self.build_time_s,
            "compile_time_s": self.compile_time_s,
            "setup_time_s": self.setup_time_s,
            "solve_time_s": self.solve_time_s,
            "iterations": self.iterations,
            "peak_rss_mb": self.peak_rss_mb,
            "n_var": self.n_var,
            "n_con": self.n_con,
            "nnz": self.nnz,
            "message": self.message,
            "cpu_isa": instruction_set(),
            "piqp_build": piqp_build(),
        }
