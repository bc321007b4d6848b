"""The paper's own method as a backend, ``paper-cg`` (operator form only); see :mod:`.papercg`."""

from __future__ import annotations

import math
from typing import Any

from qpwash import __version__

from .base import AccuracyProfile, Backend, BackendResult, Status, solve_parts

__all__ = ["STATUS", "backends"]

STATUS = {
    "optimal": Status.OPTIMAL,
    "converged, limits violated": Status.INACCURATE,
    "breakdown": Status.INACCURATE,
    "max_iter": Status.MAX_ITER,
    "time_limit": Status.TIME_LIMIT,
}
"""Native status of :func:`~.papercg.paper_cg` -> shared status."""


def _solve(form: Any, profile: AccuracyProfile) -> BackendResult:
    if form.form != "operator":
        raise ValueError(f"paper-cg takes the operator form only, got {form.form!r}")
    if getattr(form, "parts", None) is not None:  # six DOF: one solve per independent pair
        return solve_parts(_solve, form, profile)
    from .papercg import PaperCGSettings, paper_cg  # the registry lists backends without loading SciPy

    limit = profile.time_limit_s if math.isfinite(profile.time_limit_s) else math.inf
    result = paper_cg(form, PaperCGSettings(eps=profile.eps_abs, time_limit_s=limit))
    return BackendResult(
        x=result.x,
        status=STATUS[result.status],
        native_status=result.status,
        iterations=result.iterations,
        setup_time_s=result.setup_time_s,
        solve_time_s=result.solve_time_s,
        message=result.message,
        extras={
            "h_products": result.h_products,
            "f_products": result.f_products,
            "grad_norm_inf": result.grad_norm,
            "zeta": result.zeta,
            "limit_excess_rel": result.excess_rel,
            "tau": result.tau,
        },
    )


def backends() -> list[Backend]:
    """The paper's CG (Sec. 3.1 steps 1-8 on the Sec. 3.2 FFT operators)."""
    return [
        Backend(
            name="paper-cg",
            family="qpwash",
            forms=("operator",),
            installed=True,
            version=f"qpwash {__version__}",
            install="pip install qpwash",
            solve=_solve,
            description="Cho et al. Sec. 3.1 CG on Sec. 3.2 FFT products (limits tested, never enforced)",
        )
    ]
