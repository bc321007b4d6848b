"""The in-house matrix-free backend ``fftcg`` (operator form only); see :mod:`.fftcg`."""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import numpy as np

from qpwash import __version__

from .base import AccuracyProfile, Backend, BackendResult, Status, solve_parts

__all__ = ["backends"]

_STATUS = {
    "optimal": Status.OPTIMAL,
    "inaccurate": Status.INACCURATE,
    "max_iter": Status.MAX_ITER,
    "time_limit": Status.TIME_LIMIT,
    "error": Status.ERROR,
    "infeasible": Status.INFEASIBLE,
}


SEGMENT = 4096
"""Riccati segment length of the default ``fftcg`` (``fftcg_stored`` keeps every gain)."""


def _solve(form: Any, profile: AccuracyProfile, segment: int | None = SEGMENT) -> BackendResult:
    if form.form != "operator":
        raise ValueError(f"fftcg takes the operator form only, got {form.form!r}")
    if getattr(form, "coupling_operator", None) is not None:  # six DOF, coupled rows: one joint solve
        return _solve_coupled(form, profile, segment)
    if getattr(form, "parts", None) is not None:  # six DOF: one solve per independent pair
        return solve_parts(partial(_solve, segment=segment), form, profile)
    from .fftcg import FFTCGSettings, fftcg  # numba and the kernels load at the first solve, not the registry

    limit = profile.time_limit_s if math.isfinite(profile.time_limit_s) else math.inf
    result = fftcg(form, FFTCGSettings(eps=profile.eps_abs, time_limit_s=limit, segment=segment))
    return _backend_result(
        result,
        y=result.y,
        cg_iterations_total=int(sum(result.cg_iterations)),
        cg_iterations_max=int(max(result.cg_iterations, default=0)),
    )


def _backend_result(result: Any, y: Any = None, **extras: Any) -> BackendResult:
    """The backend's answer from an fftcg or fftcg_coupled result (``extras`` first in its extras)."""
    return BackendResult(
        x=result.x,
        status=_STATUS[result.status],
        native_status=result.status,
        iterations=result.iterations,
        setup_time_s=result.setup_time_s,
        solve_time_s=result.solve_time_s,
        y=y,
        z=result.z,
        z_box=result.z_box,
        message=result.message,
        extras={
            **extras,
            "dual_residual_internal": result.dual_residual,
            "complementarity": result.complementarity,
        },
    )


def _solve_coupled(form: Any, profile: AccuracyProfile, segment: int | None) -> BackendResult:
    """A six-DOF operator form with coupled rows: the coupled pairs by :func:`.fftcg_coupled.fftcg_coupled`.

    Pairs no coupled row reads are independent and solved apart by :func:`.fftcg.fftcg`
    (``segment`` as for a 2-DOF form); the answers are joined in the form's layout (each pair's
    variables, rows and box multipliers in pair order, then the coupled rows).
    """
    import time

    from .fftcg_coupled import CoupledSettings, fftcg_coupled, split_coupled

    start = time.perf_counter()
    joint_form, joint, apart = split_coupled(form)
    limit = profile.time_limit_s if math.isfinite(profile.time_limit_s) else math.inf
    result = fftcg_coupled(joint_form, CoupledSettings(eps=profile.eps_abs, time_limit_s=limit))
    out = _backend_result(
        result,
        coupled=True,
        coupled_pairs=[form.problem.pairs[i] for i in joint],
        riccati_bytes=result.factor_bytes,
    )
    if not apart:
        return out
    n = form.n_samples
    xs, zs, boxes = {}, {}, {}
    assert result.z is not None and result.z_box is not None
    for j, i in enumerate(joint):
        xs[i] = result.x[2 * n * j : 2 * n * (j + 1)]
        zs[i] = result.z[6 * n * j : 6 * n * (j + 1)]
        boxes[i] = result.z_box[2 * n * j : 2 * n * (j + 1)]
    tail = result.z[6 * n * len(joint) :]
    worst = out
    for i in apart:
        left = profile.time_limit_s - (time.perf_counter() - start)
        part = _solve(form.parts[i], profile.with_time_limit(max(left, 1e-3)), segment)
        if part.x is None or part.z is None or part.z_box is None:
            return part
        xs[i], zs[i], boxes[i] = part.x, part.z, part.z_box
        out.iterations = (out.iterations or 0) + (part.iterations or 0)
        out.setup_time_s += part.setup_time_s
        out.solve_time_s += part.solve_time_s
        if part.message:
            out.message = "; ".join(m for m in (out.message, f"{form.problem.pairs[i]}: {part.message}") if m)
        if worst.status is Status.OPTIMAL and part.status is not Status.OPTIMAL:
            worst = part
        out.extras["dual_residual_internal"] = max(
            out.extras["dual_residual_internal"], part.extras.get("dual_residual_internal", 0.0)
        )
    order = range(len(form.parts))
    out.x = np.concatenate([xs[i] for i in order])
    out.z = np.concatenate([*(zs[i] for i in order), tail])
    out.z_box = np.concatenate([boxes[i] for i in order])
    out.status, out.native_status = worst.status, worst.native_status
    out.extras["apart_pairs"] = [form.problem.pairs[i] for i in apart]
    return out


def warmup() -> None:
    """Load fftcg's compiled kernels (numba cache) by one solve of a 1 s ride."""
    from qpwash.forms import operator_form
    from qpwash.problem import build_problem
    from qpwash.scenario import Scenario, scenario_from_dict

    from .fftcg import FFTCGSettings, fftcg

    scenario = scenario_from_dict(
        {
            "dt": 0.01,
            "trajectory": {"builtin": "pitch-surge", "duration": 1.0},
            "vestibular": {"preset": "telban-cardullo"},
            "simulator": {"preset": "eclipse-ii"},
            "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
        }
    )
    assert isinstance(scenario, Scenario)
    op = operator_form(build_problem(scenario))
    for segment in (None, 16):
        fftcg(op, FFTCGSettings(eps=1e-6, segment=segment))
    _warmup_window()
    _warmup_coupled()


def _warmup_coupled() -> None:
    """Run the coupled solver once on a 0.2 s six-DOF ride with the generic hexapod and the cylinder."""
    from qpwash.forms import build_form
    from qpwash.scenario import scenario_from_dict
    from qpwash.sixdof import build_problem6

    from .fftcg_coupled import CoupledSettings, fftcg_coupled

    scenario = scenario_from_dict(
        {
            "dof": 6,
            "dt": 0.01,
            "trajectory": {"builtin": "random6", "duration": 0.2, "seed": 0},
            "vestibular": {"preset": "reid-nahon"},
            "simulator": {"preset": "eclipse-ii", "hexapod": "generic", "cylinder": {"radius": 0.0372}},
        }
    )
    fftcg_coupled(build_form(build_problem6(scenario), "operator"), CoupledSettings(eps=1e-6))  # type: ignore[arg-type]


def _warmup_window() -> None:
    """Run fftcg once on a window of a 1 s ride (p0, terminal rows, the phase-one start).

    The window starts at the displacement limit moving out, so that the phase-one LP (SciPy)
    is imported and run before any timed solve.
    """
    import numpy as np

    from qpwash.forms import operator_form
    from qpwash.problem import build_problem
    from qpwash.scenario import Scenario, scenario_from_dict

    from .fftcg import FFTCGSettings, fftcg

    scenario = scenario_from_dict(
        {
            "dt": 0.01,
            "trajectory": {"builtin": "pitch-surge", "duration": 1.0},
            "vestibular": {"preset": "telban-cardullo"},
            "simulator": {"preset": "eclipse-ii"},
            "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
        }
    )
    assert isinstance(scenario, Scenario)
    problem = build_problem(scenario)
    window = problem.window(problem.u_a, p0=np.array([0.0, -7e-5, -0.0372]), terminal=True)
    for segment in (None, 16):
        fftcg(operator_form(window), FFTCGSettings(eps=1e-6, segment=segment))


def backends() -> list[Backend]:
    """The in-house backends: segmented Riccati factor (default) and every gain stored."""
    variants = [
        (
            "fftcg",
            SEGMENT,
            "interior point on FFT products, Newton steps by segmented Riccati recursion (numba)",
        ),
        ("fftcg_stored", None, "fftcg with every Riccati gain stored: faster, 23-25 more numbers per sample"),
    ]
    return [
        Backend(
            name=name,
            family="qpwash",
            forms=("operator",),
            installed=True,
            version=f"qpwash {__version__}",
            install="pip install qpwash",
            solve=partial(_solve, segment=segment),
            description=description,
            warmup=warmup,
            fft_spectra=False,
        )
        for name, segment, description in variants
    ]
