"""The in-house matrix-free backend ``fftcg`` (operator form only); see :mod:`.fftcg`."""

from __future__ import annotations

import math
from typing import Any

from qpwash import __version__

from .base import AccuracyProfile, Backend, BackendResult, Status
from .fftcg import FFTCGSettings, fftcg

__all__ = ["backends"]

_STATUS = {
    "optimal": Status.OPTIMAL,
    "inaccurate": Status.INACCURATE,
    "max_iter": Status.MAX_ITER,
    "time_limit": Status.TIME_LIMIT,
}


def _solve(form: Any, profile: AccuracyProfile) -> BackendResult:
    if form.form != "operator":
        raise ValueError(f"fftcg takes the operator form only, got {form.form!r}")
    limit = profile.time_limit_s if math.isfinite(profile.time_limit_s) else math.inf
    result = fftcg(form, FFTCGSettings(eps_abs=profile.eps_abs, time_limit_s=limit))
    return BackendResult(
        x=result.x,
        status=_STATUS[result.status],
        native_status=result.status,
        iterations=result.iterations,
        setup_time_s=result.setup_time_s,
        solve_time_s=result.solve_time_s,
        z=result.z,
        z_box=result.z_box,
        extras={
            "cg_iterations_total": int(sum(result.cg_iterations)),
            "cg_iterations_max": int(max(result.cg_iterations, default=0)),
            "dual_residual_internal": result.dual_residual,
            "complementarity": result.complementarity,
        },
    )


def backends() -> list[Backend]:
    """The in-house backend."""
    return [
        Backend(
            name="fftcg",
            family="qpwash",
            forms=("operator",),
            installed=True,
            version=f"qpwash {__version__}",
            install="pip install qpwash",
            solve=_solve,
            description="interior point, PCG on FFT products, exact Riccati preconditioner (numba)",
        )
    ]
