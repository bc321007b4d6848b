"""The in-house backends ``fftcg`` and ``fftcg_stored`` (operator form only): the adapter of :mod:`.loop`.

A 2-DOF operator form is one stage structure; a six-DOF form is solved pair
by pair (:func:`~qpwash.solvers.base.solve_parts`) unless coupled rows tie
pairs together, in which case the pairs they read are one structure and the
others are solved apart. ``fftcg`` keeps the Riccati matrix every
:data:`SEGMENT` stages (no per-stage number stored), ``fftcg_stored`` every
gain: the two memory variants of the one loop. :func:`prepare` compiles (or
loads) every kernel a form's solve runs, before the clock.
"""

from __future__ import annotations

import math
import time
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from qpwash import __version__

from ..base import AccuracyProfile, Backend, BackendResult, Status, solve_parts

if TYPE_CHECKING:
    from .loop import Result, Settings
    from .structure import Stages

# The interior point and its kernels (numba, SciPy) are imported inside the functions that
# solve, so that listing the backends (``qpwash solvers``, the registry) loads no solver stack.

__all__ = ["SEGMENT", "backend_result", "backends", "prepare", "settings", "warmup"]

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


def structures(form: Any) -> list[Stages]:
    """The stage structures a solve of ``form`` runs (one per independent part)."""
    from .loop import stages_of
    from .structure import Stages, split_coupled

    if form.form != "operator":
        raise ValueError(f"fftcg takes the operator form only, got {form.form!r}")
    if getattr(form, "coupling_operator", None) is not None:
        joint, _, apart = split_coupled(form)
        return [stages_of(joint), *(Stages.of_pair(form.parts[i]) for i in apart)]
    if getattr(form, "parts", None) is not None:
        return [Stages.of_pair(part) for part in form.parts]
    return [Stages.of_pair(form)]


def prepare(form: Any, *, windows: bool = False) -> float:
    """Compile (or load from the disk cache) every kernel a solve of ``form`` runs; the seconds it took.

    ``windows``: ``form`` stands for a receding horizon's windows (their steps are compiled, whatever
    the start of this one: :func:`.loop.prepare`).
    """
    from . import gen_gradient
    from .loop import prepare as prepare_stages

    t0 = time.perf_counter()
    seen: set[Any] = set()
    for stages in structures(form):
        key = (
            stages.rows,
            stages.channels,
            stages.kept,
            # Each pair's model pattern, not only its shapes: the three pairs of a six-DOF form
            # share shapes and rows but not models (the ride's last window, its pairs solved apart,
            # loaded two of them inside its step: 87-130 ms).
            *(gen_gradient.pattern(op) for op in stages.pairs),
        )
        if key not in seen:
            seen.add(key)
            prepare_stages(stages, window=windows or None)
    return time.perf_counter() - t0


def _solve(form: Any, profile: AccuracyProfile, segment: int | None = SEGMENT) -> BackendResult:
    from .loop import solve
    from .structure import Stages

    if form.form != "operator":
        raise ValueError(f"fftcg takes the operator form only, got {form.form!r}")
    if getattr(form, "coupling_operator", None) is not None:  # six DOF, coupled rows: one joint solve
        return _solve_coupled(form, profile, segment)
    if getattr(form, "parts", None) is not None:  # six DOF: one solve per independent pair
        return solve_parts(partial(_solve, segment=segment), form, profile)
    result = solve(Stages.of_pair(form), settings(profile, segment))
    return backend_result(
        result,
        cg_iterations_total=int(sum(result.cg_iterations)),
        cg_iterations_max=int(max(result.cg_iterations, default=0)),
    )


def settings(profile: AccuracyProfile, segment: int | None) -> Settings:
    """The interior point's settings for ``profile`` (tolerance, time limit) and the Riccati ``segment``."""
    from .loop import Settings

    limit = profile.time_limit_s if math.isfinite(profile.time_limit_s) else math.inf
    return Settings(eps=profile.eps_abs, time_limit_s=limit, segment=segment)


def backend_result(result: Result, **extras: Any) -> BackendResult:
    """The backend's answer from a :class:`~.loop.Result` (``extras`` first in its extras)."""
    return BackendResult(
        x=result.x,
        status=_STATUS[result.status],
        native_status=result.status,
        iterations=result.iterations,
        setup_time_s=result.setup_time_s,
        solve_time_s=result.solve_time_s,
        y=result.y,
        z=result.z,
        z_box=result.z_box,
        message=result.message,
        extras={
            **extras,
            "dual_residual_internal": result.dual_residual,
            "complementarity": result.complementarity,
            "compile_time_s": result.compile_time_s,
            **({} if result.inertia is None else {"inertia": result.inertia}),
        },
    )


def _solve_coupled(form: Any, profile: AccuracyProfile, segment: int | None) -> BackendResult:
    """A six-DOF operator form with coupled rows: the coupled pairs in one structure.

    Pairs no coupled row reads are independent and solved apart (``segment`` as for a 2-DOF
    form); the answers are joined in the form's layout (each pair's variables, rows and box
    multipliers in pair order, then the coupled rows).
    """
    from .loop import solve, stages_of
    from .structure import split_coupled

    start = time.perf_counter()
    joint_form, joint, apart = split_coupled(form)
    result = solve(stages_of(joint_form), settings(profile, segment))
    out = backend_result(result, coupled=True, coupled_pairs=[form.problem.pairs[i] for i in joint])
    if not apart:
        return out
    n = form.n_samples
    rows = 6 * n + (4 if form.problem.terminal else 0)  # each pair's rows (a window's terminal rows too)
    xs, zs, boxes, ys = {}, {}, {}, {}
    for j, i in enumerate(joint):
        xs[i] = result.x[2 * n * j : 2 * n * (j + 1)]
        zs[i] = result.z[rows * j : rows * (j + 1)]
        boxes[i] = result.z_box[2 * n * j : 2 * n * (j + 1)]
        ys[i] = None if result.y is None else result.y[j : j + 1]
    tail = result.z[rows * len(joint) :]
    worst = out
    for i in apart:
        left = profile.time_limit_s - (time.perf_counter() - start)
        part = _solve(form.parts[i], profile.with_time_limit(max(left, 1e-3)), segment)
        if part.x is None or part.z is None or part.z_box is None:
            return part
        xs[i], zs[i], boxes[i], ys[i] = part.x, part.z, part.z_box, part.y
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
    y_parts = [ys[i] for i in order]
    out.y = None if any(y is None for y in y_parts) else np.concatenate([np.asarray(y) for y in y_parts])
    out.status, out.native_status = worst.status, worst.native_status
    out.extras["apart_pairs"] = [form.problem.pairs[i] for i in apart]
    return out


def warmup() -> None:
    """Compile (or load) the kernels of the usual structures: a 2-DOF ride, a window, hexapod pairs."""
    from qpwash.forms import build_form, operator_form
    from qpwash.problem import build_problem
    from qpwash.scenario import Scenario, scenario_from_dict
    from qpwash.sixdof import build_problem6

    from .loop import Settings, solve
    from .structure import Stages

    base = {
        "dt": 0.01,
        "trajectory": {"builtin": "pitch-surge", "duration": 1.0},
        "vestibular": {"preset": "telban-cardullo"},
        "simulator": {"preset": "eclipse-ii"},
        "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
    }
    scenario = scenario_from_dict(base)
    assert isinstance(scenario, Scenario)
    problem = build_problem(scenario)
    prepare(operator_form(problem))
    window = problem.window(problem.u_a, p0=np.array([0.0, -7e-5, -0.0372]), terminal=True)
    prepare(operator_form(window))
    # The phase-one LP (SciPy) is imported and run before any timed solve.
    solve(Stages.of_pair(operator_form(window)), Settings(eps=1e-6, max_iter=1))
    six = scenario_from_dict(
        {
            "dof": 6,
            "dt": 0.01,
            "trajectory": {"builtin": "random6", "duration": 0.2, "seed": 0},
            "vestibular": {"preset": "reid-nahon"},
            "simulator": {"preset": "eclipse-ii", "hexapod": "generic", "cylinder": {"radius": 0.0372}},
        }
    )
    prepare(build_form(build_problem6(six), "operator"))  # type: ignore[arg-type]


def backends() -> list[Backend]:
    """The in-house backends: segmented Riccati factor (default) and every gain stored."""
    variants = [
        (
            "fftcg",
            SEGMENT,
            "interior point over the stage structure, Newton steps by segmented Riccati recursion (numba)",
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
            prepare=prepare,
        )
        for name, segment, description in variants
    ]
