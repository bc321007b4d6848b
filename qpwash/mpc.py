r"""The washout online: a receding horizon over the ride (Cho et al., end of Sec. 3.2).

At every control step ``k`` (every ``K`` samples) the washout QP is solved
over the window of samples ``k .. k + W - 1`` (``W = round(H / dt) + 1``, the
horizon ``H`` in seconds, shorter at the end of the ride) from the current
vestibular error state and platform state, with the ride over the window
known (``preview = "perfect"``) or taken as the current sample held
(``"hold"``); the first ``K`` inputs are applied, the states are carried by
simulation, and the window moves on.

Never infeasible
----------------
A window that ends before the ride does carries a **terminal condition**: the
platform at the sample after the window's last input is at rest in velocity,
``v = 0``, with its angle and displacement inside their limits. Then the
previous plan, shifted by ``K`` and extended by ``K`` zero inputs, is feasible
for the next window (the platform stays where the plan left it), so a
feasible window always exists: the ride starts at rest, every applied input
comes from a feasible plan, and the windows at the end of the ride only drop
samples. If a backend nevertheless fails on a window (no solution, or a
judged status other than ``optimal``), the shifted previous plan is applied
instead and the step is counted as a fallback.

Warm start
----------
OSQP, PIQP, HPIPM, qpOASES and FATROP are kept alive across the windows
(:mod:`qpwash.mpc_sessions`): set up once per window length, then updated;
OSQP, HPIPM and FATROP are also warm-started from the previous plan shifted
by ``K``, extended by zero inputs, and qpOASES hot starts from the previous
window's active set. Other backends get that shifted plan as the initial
point in the form's variables where their qpsolvers interface uses one
(``WARM_START``: ProxQP, QPALM, SCS); the rest start cold each window. The
result counts the warm starts and the updates.
The in-house ``fftcg`` and ``fftcg_stored`` solve each window on the operator
form (which takes the window's start and terminal rows), stateless: each
window from its own strictly feasible start (:data:`OPERATOR_WINDOWS`).

Offline reference
-----------------
``J_offline`` is the same backend's solve of the whole ride at once, except
for a backend on the dense condensed form beyond :data:`DENSE_OFFLINE_MAX_N`
samples: that form is O(N^2) memory (N = 6000: several GiB, beyond the
runner's memory limit, where DAQP died of SIGSEGV, issue 22), so the
reference is :data:`OFFLINE_REFERENCE`'s and ``offline_status`` names it.

Latency is wall time in this process, measured after one warm-up window: the
backend's own solve call, and the whole step (building the window's problem
and form, the solve, the state update).

Six degrees of freedom
----------------------
Without a coupled workspace the six-DOF QP is three independent 2-DOF QPs
(:mod:`qpwash.sixdof`), and so is every window: :func:`run_mpc6` runs the
receding horizon of each pair and joins them. A control step then solves the
three pairs' windows, so its latency is the sum of theirs at that step; the
closed loop is judged on the six-DOF problem (:func:`qpwash.sixdof.evaluate6`)
and compared with the offline six-DOF solve. A coupled workspace (hexapod
legs, cylinder) couples the pairs' windows and is refused.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .certificate import certify
from .errors import InputError
from .forms import build_form
from .mpc_sessions import make_session
from .problem import WashoutProblem, build_problem
from .scenario import Scenario
from .solvers import AccuracyProfile, Status, get_backend, get_profile, resolve_form
from .trajectory import Trajectory, evaluate

__all__ = [
    "DENSE_OFFLINE_MAX_N",
    "OFFLINE_REFERENCE",
    "OPERATOR_WINDOWS",
    "PREVIEWS",
    "WARM_START",
    "MPCResult",
    "MPCSettings",
    "check_window_form",
    "latency_stats",
    "run_mpc",
    "run_mpc6",
]

FloatArray = NDArray[np.float64]

PREVIEWS = ("perfect", "hold")
"""How the ride over a window is known: all of it, or the current sample held."""

WARM_START = frozenset({"osqp", "proxqp", "qpalm", "scs"})
"""Backends whose qpsolvers interface uses an initial point (``initvals``)."""

DENSE_OFFLINE_MAX_N = 2000
"""Longest ride whose offline reference a dense condensed backend solves itself (module docstring)."""
OFFLINE_REFERENCE = ("piqp", "lifted")
"""Backend and form of the offline reference beyond :data:`DENSE_OFFLINE_MAX_N` for dense backends."""

OPERATOR_WINDOWS = frozenset({"fftcg", "fftcg_stored"})
"""Backends that solve a window (start ``p0``, terminal rows) on the operator form.

``paper-cg`` takes the operator form too but tests the limits of a platform at rest.
"""


def check_window_form(solver: str, form: str) -> None:
    """Raise :class:`~qpwash.errors.InputError` if ``solver`` cannot solve a window on ``form``."""
    if form == "operator" and solver not in OPERATOR_WINDOWS:
        raise InputError(
            f"--solver {solver}: on the operator form only {', '.join(sorted(OPERATOR_WINDOWS))} solve a "
            "receding-horizon window (its start and terminal rows); use the condensed or the lifted form"
        )


@dataclass(frozen=True)
class MPCSettings:
    """Receding-horizon settings.

    Parameters
    ----------
    horizon_s
        Window length H [s], > 0 (the window holds ``round(H / dt) + 1`` samples).
    every
        Control period K in samples (the first K inputs of each plan are applied), >= 1.
    preview
        ``perfect`` or ``hold``.
    """

    horizon_s: float
    every: int = 1
    preview: str = "perfect"

    def __post_init__(self) -> None:
        h = self.horizon_s
        if isinstance(h, bool) or not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
            raise InputError(f"horizon must be a finite number of seconds > 0, got {self.horizon_s!r}")
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise InputError(f"every must be an integer >= 1, got {self.every!r}")
        if self.preview not in PREVIEWS:
            raise InputError(f"preview must be one of {', '.join(PREVIEWS)}, got {self.preview!r}")


@dataclass
class MPCResult:
    """The closed loop and how it was obtained."""

    trajectory: Trajectory | Any
    """The closed loop (a :class:`~qpwash.sixdof.Trajectory6` for :func:`run_mpc6`)."""
    settings: MPCSettings
    solver: str
    form: str
    accuracy: str
    window: int
    steps: int
    solve_time_s: FloatArray
    step_time_s: FloatArray
    iterations: list[int | None]
    statuses: list[str]
    fallbacks: int
    warm_started: int
    J_offline: float = math.nan
    offline_status: str = ""
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def deadline_s(self) -> float:
        """The real-time budget of one step: ``K dt`` [s]."""
        return self.settings.every * self.trajectory.t[1] if len(self.trajectory.t) > 1 else math.nan

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (``OUT.json`` of ``qpwash mpc``)."""
        traj = self.trajectory
        deadline = self.deadline_s
        counts: dict[str, int] = {}
        for s in self.statuses:
            counts[s] = counts.get(s, 0) + 1
        iters = [i for i in self.iterations if i is not None]
        return {
            "N": len(traj.t) - 1,
            "dt": float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else math.nan,
            "horizon_s": self.settings.horizon_s,
            "window_samples": self.window,
            "every": self.settings.every,
            "preview": self.settings.preview,
            "solver": self.solver,
            "form": self.form,
            "accuracy": self.accuracy,
            "steps": self.steps,
            "step_statuses": counts,
            "fallbacks": self.fallbacks,
            "infeasible_steps": counts.get(str(Status.INFEASIBLE), 0),
            "warm_start_used": self.warm_started,
            "certified_steps": self.extras.get("certified_steps"),
            "session_setups": self.extras.get("session_setups"),
            "session_updates": self.extras.get("session_updates"),
            "max_window_excess_rel": self.extras.get("max_window_excess_rel"),
            "J_mpc": traj.cost,
            "J_offline": self.J_offline,
            "offline_status": self.offline_status,
            "J_ratio": traj.cost / self.J_offline if self.J_offline > 0 else math.nan,
            "violation": traj.violation,
            "relative_violation": traj.relative_violation,
            "max_violation_rel": traj.max_violation_rel,
            "deadline_s": deadline,
            "solve_latency_s": latency_stats(self.solve_time_s),
            "step_latency_s": latency_stats(self.step_time_s),
            "deadline_misses": int(np.sum(self.step_time_s > deadline)),
            "deadline_miss_rate": float(np.mean(self.step_time_s > deadline)) if self.steps else math.nan,
            "iterations": {
                "median": float(np.median(iters)) if iters else None,
                "max": int(max(iters)) if iters else None,
            },
            **({"pairs": self.extras["pairs"]} if "pairs" in self.extras else {}),
        }


def latency_stats(times: FloatArray) -> dict[str, float]:
    """Median, 95th and 99th percentile and maximum of per-step times [s]."""
    if len(times) == 0:
        return {"median": math.nan, "p95": math.nan, "p99": math.nan, "max": math.nan}
    q = np.percentile(times, [50, 95, 99])
    return {"median": float(q[0]), "p95": float(q[1]), "p99": float(q[2]), "max": float(np.max(times))}


def _window_problem(
    problem: WashoutProblem, k0: int, size: int, x0: FloatArray, p0: FloatArray, preview: str
) -> WashoutProblem:
    ride = problem.u_a[k0 : k0 + size]
    if preview == "hold":
        ride = np.repeat(problem.u_a[k0 : k0 + 1], size, axis=0)
    terminal = k0 + size < problem.n
    return problem.window(np.ascontiguousarray(ride), x0=x0, p0=p0, terminal=terminal)


def _step_states(
    problem: WashoutProblem, u: FloatArray, k0: int, x0: FloatArray, p0: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Vestibular error state and platform state after applying ``u`` from sample ``k0``."""
    A, B = problem.model.A, problem.model.B
    dt = problem.dt
    x = x0.copy()
    theta, v, d = p0
    for j, uk in enumerate(u):
        x = A @ x + B @ (uk - problem.u_a[k0 + j])
        d = d + dt * v + 0.5 * dt * dt * uk[1]
        theta = theta + dt * uk[0]
        v = v + dt * uk[1]
    return x, np.array([theta, v, d])


def _initial_point(qp: Any, plan: FloatArray | None) -> FloatArray | None:
    """The shifted plan in the form's variables (condensed / operator: u; lifted: stages by simulation)."""
    if plan is None:
        return None
    if qp.form == "lifted":
        return qp.from_inputs(plan)
    return np.ascontiguousarray(plan).reshape(-1)


def run_mpc(
    scenario: Scenario | WashoutProblem,
    solver: str,
    form: str | None = None,
    accuracy: str | AccuracyProfile = "mid",
    settings: MPCSettings | None = None,
    *,
    offline: bool = True,
    native: bool = True,
) -> MPCResult:
    """Run the receding-horizon washout over the whole ride; see the module docstring.

    Parameters
    ----------
    scenario
        The ride and the simulator (or an already reduced problem).
    solver, form, accuracy
        As for :func:`qpwash.pipeline.solve` (``form`` ``None``: the backend's preferred form).
    settings
        :class:`MPCSettings`.
    offline
        Also solve the whole ride at once with the same backend, for ``J_offline``.
    native
        Use the backend's session (update interface) where :mod:`qpwash.mpc_sessions` has one.
    """
    from .solvers import preferred_form

    if settings is None:
        raise InputError("run_mpc needs MPCSettings (the horizon)")
    backend = get_backend(solver)
    kind = resolve_form(backend, form or preferred_form(backend))
    check_window_form(solver, kind)
    profile = get_profile(accuracy) if isinstance(accuracy, str) else accuracy
    problem = scenario if isinstance(scenario, WashoutProblem) else build_problem(scenario)
    n, dt, K = problem.n, problem.dt, settings.every
    window = round(settings.horizon_s / dt) + 1
    assert backend.solve is not None
    base = kind.split("-")[0]
    dense = kind == "condensed-dense"

    session = make_session(solver, profile) if native else None

    def solve_window(wp: WashoutProblem, plan: FloatArray | None) -> tuple[Any, Any, float, bool]:
        qp = build_form(wp, base, dense=dense)
        if session is not None:
            result, used = session.solve(qp, _initial_point(qp, plan) if session.takes_initial else None)
            return qp, result, float(result.solve_time_s), used
        start = _initial_point(qp, plan) if solver in WARM_START else None
        solve = backend.solve
        assert solve is not None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = solve(qp, profile, initvals=start) if start is not None else solve(qp, profile)
        return qp, result, float(result.solve_time_s), start is not None

    # Warm-up: one window (imports, compiled kernels, caches), not timed.
    warm = _window_problem(problem, 0, min(window, n), np.zeros(8), np.zeros(3), settings.preview)
    qp_w, res_w, _, _ = solve_window(warm, None)
    if res_w.x is not None:
        certify(warm, qp_w.to_inputs(res_w.x), qp_w.limit_multipliers(res_w.y, res_w.z, res_w.z_box))

    u_closed = np.zeros((n, 2))
    x_e, p = np.zeros(8), np.zeros(3)
    plan: FloatArray | None = None
    solve_times, step_times, iterations, statuses = [], [], [], []
    fallbacks = warm_started = certified = 0
    worst_excess = 0.0
    k0 = 0
    while k0 < n:
        t0 = time.perf_counter()
        size = min(window, n - k0)
        wp = _window_problem(problem, k0, size, x_e, p, settings.preview)
        shifted = None
        if plan is not None:
            shifted = np.zeros((size, 2))
            keep = min(len(plan) - K, size)
            if keep > 0:
                shifted[:keep] = plan[K : K + keep]
        qp, result, solve_s, used = solve_window(wp, shifted)
        warm_started += int(used)
        status = result.status
        u_plan = qp.to_inputs(result.x) if result.x is not None else None
        if u_plan is not None:
            lam = qp.limit_multipliers(result.y, result.z, result.z_box)
            cert = certify(wp, u_plan, lam)
            certified += int(status is Status.OPTIMAL and cert.passes(profile.eps_abs))
            worst_excess = max(worst_excess, cert.excess_rel)
            if status is Status.OPTIMAL and cert.excess_rel > profile.eps_abs:
                status = Status.INACCURATE
        if status is not Status.OPTIMAL or u_plan is None:
            fallbacks += 1  # the shifted previous plan is feasible by the terminal condition
            u_plan = shifted if shifted is not None else np.zeros((size, 2))
        apply = np.zeros((min(K, n - k0), 2))  # zero past the plan (K > window): at rest by the terminal row
        m = min(len(u_plan), len(apply))
        apply[:m] = u_plan[:m]
        u_closed[k0 : k0 + len(apply)] = apply
        x_e, p = _step_states(problem, apply, k0, x_e, p)
        plan = np.asarray(u_plan, dtype=float)
        step_times.append(time.perf_counter() - t0)
        solve_times.append(solve_s)
        iterations.append(result.iterations)
        statuses.append(str(status))
        k0 += K
    trajectory = evaluate(problem, u_closed)
    out = MPCResult(
        trajectory=trajectory,
        settings=settings,
        solver=solver,
        form=kind,
        accuracy=profile.name,
        window=window,
        steps=len(step_times),
        solve_time_s=np.asarray(solve_times),
        step_time_s=np.asarray(step_times),
        iterations=iterations,
        statuses=statuses,
        fallbacks=fallbacks,
        warm_started=warm_started,
        extras={
            "certified_steps": certified,
            "max_window_excess_rel": worst_excess,
            "session_setups": session.setups if session is not None else None,
            "session_updates": session.updates if session is not None else None,
        },
    )
    if offline:
        out.J_offline, out.offline_status = _offline(problem, solver, kind, profile)
    return out


def _offline(problem: Any, solver: str, kind: str, profile: AccuracyProfile | str) -> tuple[float, str]:
    """``(J_offline, offline_status)``: the whole ride at once (module docstring, offline reference)."""
    from .pipeline import solve

    by = ""
    if kind == "condensed-dense" and problem.N > DENSE_OFFLINE_MAX_N:
        solver, kind = OFFLINE_REFERENCE
        by = f" (by {solver}:{kind}: the dense condensed form of N = {problem.N} is not built)"
    full = solve(problem, solver, kind, profile)
    cost = full.trajectory.cost if full.trajectory is not None else math.nan
    return cost, str(full.status) + by


def run_mpc6(
    problem: Any,
    solver: str,
    form: str | None = None,
    accuracy: str | AccuracyProfile = "mid",
    settings: MPCSettings | None = None,
    *,
    offline: bool = True,
    native: bool = True,
) -> MPCResult:
    """The receding horizon on a six-DOF problem: each pair's windows, the steps' latencies summed.

    Parameters
    ----------
    problem
        A :class:`~qpwash.sixdof.SixDofProblem` (or a :class:`~qpwash.scenario6.Scenario6`)
        without coupling rows.
    solver, form, accuracy, settings, offline, native
        As for :func:`run_mpc`; ``offline`` solves the six-DOF problem whole.
    """
    from .scenario6 import Scenario6
    from .sixdof import build_problem6, evaluate6

    if isinstance(problem, Scenario6):
        problem = build_problem6(problem)
    if problem.coupling is not None:
        raise InputError(
            "qpwash mpc does not take a coupled workspace (hexapod legs, cylinder): it couples the pairs' "
            "windows, which are solved apart"
        )
    parts = [
        run_mpc(p, solver, form, accuracy, settings, offline=False, native=native) for p in problem.problems
    ]
    first = parts[0]
    u_closed = problem.join([np.asarray(r.trajectory.u_s) for r in parts])
    statuses = [
        next((s for s in step if s != str(Status.OPTIMAL)), str(Status.OPTIMAL))
        for step in zip(*(r.statuses for r in parts), strict=True)
    ]
    iterations = [
        None if None in step else sum(int(i) for i in step if i is not None)
        for step in zip(*(r.iterations for r in parts), strict=True)
    ]

    def total(key: str) -> int | None:
        values = [r.extras.get(key) for r in parts]
        return None if any(v is None for v in values) else sum(int(v) for v in values if v is not None)

    out = MPCResult(
        trajectory=evaluate6(problem, u_closed),
        settings=first.settings,
        solver=solver,
        form=first.form,
        accuracy=first.accuracy,
        window=first.window,
        steps=first.steps,
        solve_time_s=np.sum([r.solve_time_s for r in parts], axis=0),
        step_time_s=np.sum([r.step_time_s for r in parts], axis=0),
        iterations=iterations,
        statuses=statuses,
        fallbacks=sum(r.fallbacks for r in parts),
        warm_started=sum(r.warm_started for r in parts),
        extras={
            "certified_steps": total("certified_steps"),
            "max_window_excess_rel": max(float(r.extras["max_window_excess_rel"]) for r in parts),
            "session_setups": total("session_setups"),
            "session_updates": total("session_updates"),
            "pairs": {
                pair: {
                    "J_mpc": float(r.trajectory.cost),
                    "fallbacks": r.fallbacks,
                    "solve_latency_s": latency_stats(r.solve_time_s),
                    "step_latency_s": latency_stats(r.step_time_s),
                }
                for pair, r in zip(problem.pairs, parts, strict=True)
            },
        },
    )
    if offline:
        out.J_offline, out.offline_status = _offline(problem, solver, first.form, accuracy)
    return out
