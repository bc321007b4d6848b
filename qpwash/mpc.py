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
The in-house ``fftcg`` and ``fftcg_stored`` (:data:`OPERATOR_WINDOWS`) keep a
window session (:class:`~qpwash.mpc_sessions.FftcgSession`): the window's form
built in O(n), its limits graded along it (never wider; the input applied now
within the limits), the previous plan shifted as the strictly feasible start;
``native=False`` solves each window stateless on the operator form from its own
start (a braking input or a phase-one LP).

Offline reference
-----------------
``J_offline`` is the same backend's solve of the whole ride at once, except
for a backend on the dense condensed form beyond :data:`DENSE_OFFLINE_MAX_N`
samples: that form is O(N^2) memory (N = 6000: several GiB, beyond the
runner's memory limit, where DAQP died of SIGSEGV, issue 22), so the
reference is :data:`OFFLINE_REFERENCE`'s and ``offline_status`` names it.

Latency is wall time in this process, measured after one warm-up window: the
backend's own solve call, and the whole step (building the window's problem
and form, the solve, the exact check of the plan, the state update). Each
plan's certificate is computed after the step's clock: it is an audit
(``certified_steps``), and what is emitted does not depend on it.

Six degrees of freedom
----------------------
Without a coupled workspace the six-DOF QP is three independent 2-DOF QPs
(:mod:`qpwash.sixdof`), and so is every window: :func:`run_mpc6` runs the
receding horizon of each pair and joins them. A control step then solves the
three pairs' windows, so its latency is the sum of theirs at that step; the
closed loop is judged on the six-DOF problem (:func:`qpwash.sixdof.evaluate6`)
and compared with the offline six-DOF solve.

Hexapod legs and the cylinder
-----------------------------
A coupled workspace (:mod:`qpwash.workspace`) ties the pairs its rows read
within every sample: at every step those pairs are **one** window, solved
jointly (:class:`qpwash.mpc_coupled.CoupledWindow`: ``fftcg`` and
``fftcg_stored`` on the operator form, PIQP, Clarabel and OSQP on the lifted
or condensed form), while a pair no row reads (yaw-heave beside the cylinder
alone) stays a 2-DOF window. The legs are linearised per sample about the
last plan solved, shifted (one linearisation per step, a real-time iteration;
at the first step about the current pose held), and up to
:attr:`MPCSettings.relinearise` more times about the step's own plan while
it breaks the exact legs. The legs' rows are tightened by a margin (a
fraction of the stroke) and every coupled row by a ramp along the window,
never widened; every pose a plan would emit is recomputed from the exact
states and checked with the exact legs (:func:`qpwash.hexapod.exact_leg_report`)
and the cylinder's rows, and a plan that breaks one falls back to the
previous plan, which passed the same check. The summary's ``legs`` are the
exact legs of the emitted closed loop (``leg_excess_m``: 0) and the
cylinder's excess is part of ``emitted_excess_rel``; :mod:`qpwash.mpc_coupled`
says how the margins are chosen. The offline reference is the scenario's
sequential QP (its ``relinearise``).
"""

from __future__ import annotations

import gc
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
from .hexapod import exact_leg_report
from .mpc_coupled import CoupledWindow
from .mpc_sessions import FftcgSession, make_session
from .problem import WashoutProblem, build_problem
from .scenario import Scenario
from .simulator import integrate_from
from .solvers import AccuracyProfile, Status, get_backend, get_profile, resolve_form
from .solvers.cpu import instruction_set, piqp_build
from .trajectory import Trajectory, evaluate
from .workspace import coupling_rows, pose_of_pairs

__all__ = [
    "DENSE_OFFLINE_MAX_N",
    "MAX_RELINEARISE",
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

MAX_RELINEARISE = 10
"""The most re-linearisations of the legs one control step may make (:attr:`MPCSettings.relinearise`)."""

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
    deadline_s
        The time a step may take [s] (from its start, before the window is
        built, to the checked plan): a step that takes longer applies the
        previous plan's next inputs and counts as a miss. ``None`` (the
        default): the control period ``K dt``; ``math.inf``: none (every step
        waits for its solve, and the misses are only counted).
    relinearise
        On a hexapod, how many times a step may linearise the legs again about
        its own plan and solve the window again while the plan breaks the exact
        legs (:mod:`qpwash.mpc_coupled`), an integer in 0 .. :data:`MAX_RELINEARISE`
        (default 0: one linearisation per step, a real-time iteration).
    """

    horizon_s: float
    every: int = 1
    preview: str = "perfect"
    deadline_s: float | None = None
    relinearise: int = 0

    def __post_init__(self) -> None:
        h = self.horizon_s
        if isinstance(h, bool) or not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
            raise InputError(f"horizon must be a finite number of seconds > 0, got {self.horizon_s!r}")
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise InputError(f"every must be an integer >= 1, got {self.every!r}")
        if self.preview not in PREVIEWS:
            raise InputError(f"preview must be one of {', '.join(PREVIEWS)}, got {self.preview!r}")
        d = self.deadline_s
        if d is not None and (isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0):
            raise InputError(f"deadline must be a number of seconds > 0 (or inf), got {d!r}")
        r = self.relinearise
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= MAX_RELINEARISE:
            raise InputError(f"relinearise must be an integer in 0..{MAX_RELINEARISE}, got {r!r}")

    def deadline(self, dt: float) -> float:
        """The deadline of a step [s]: ``deadline_s``, or the control period ``K dt`` when it is ``None``."""
        return self.every * dt if self.deadline_s is None else float(self.deadline_s)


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
    misses: int = 0
    """Steps whose plan came after the deadline: the previous plan's inputs were applied."""
    emitted_excess_rel: float = 0.0
    """Largest relative excess of a limit by an emitted input or a platform state it produced (0: none)."""
    J_offline: float = math.nan
    offline_status: str = ""
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def deadline_s(self) -> float:
        """The deadline of one step [s] (:meth:`MPCSettings.deadline`; ``inf``: none)."""
        dt = float(self.trajectory.t[1] - self.trajectory.t[0]) if len(self.trajectory.t) > 1 else math.nan
        return self.settings.deadline(dt)

    @property
    def budget_s(self) -> float:
        """The control period ``K dt`` [s]: the time a real-time loop has for one step."""
        dt = float(self.trajectory.t[1] - self.trajectory.t[0]) if len(self.trajectory.t) > 1 else math.nan
        return self.settings.every * dt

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
            "fallback_reasons": self.extras.get("fallback_reasons", {}),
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
            "budget_s": self.budget_s,
            "solve_latency_s": latency_stats(self.solve_time_s),
            "step_latency_s": latency_stats(self.step_time_s),
            "deadline_misses": self.misses,
            "deadline_miss_rate": self.misses / self.steps if self.steps else math.nan,
            "over_budget_steps": int(np.sum(self.step_time_s > self.budget_s)),
            "emitted_excess_rel": self.emitted_excess_rel,
            "cpu_isa": instruction_set(),
            "piqp_build": piqp_build(),
            "iterations": {
                "median": float(np.median(iters)) if iters else None,
                "max": int(max(iters)) if iters else None,
            },
            **({"pairs": self.extras["pairs"]} if "pairs" in self.extras else {}),
            **self._workspace(),
        }

    def _workspace(self) -> dict[str, Any]:
        """The coupled window's entries of :meth:`summary` (none without coupled rows)."""
        if not self.extras.get("coupled_pairs"):
            return {}
        legs = self.extras.get("legs")
        return {
            "coupled_pairs": self.extras["coupled_pairs"],
            "relinearise": self.settings.relinearise,
            "leg_margin_m": self.extras.get("leg_margin_m"),
            "legs": legs,
            "leg_excess_m": legs["worst"] if legs else None,
            "refused_plan_legs_m": self.extras.get("refused_plan_legs_m"),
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


def _prepare(backend: Any, form: Any) -> float:
    """``backend.prepare`` of a window's form, said to stand for the loop's windows.

    The edge windows prepared before the loop start at rest, which by its values is not a window;
    the loop's later windows are (the in-house interior point compiles their steps).
    """
    return float(backend.prepare(form, windows=True))


def _initial_point(qp: Any, plan: FloatArray | None) -> FloatArray | None:
    """The shifted plan in the form's variables (condensed / operator: u; lifted: stages by simulation)."""
    if plan is None:
        return None
    if qp.form == "lifted":
        return qp.from_inputs(plan)
    return np.ascontiguousarray(plan).reshape(-1)


ROUNDING_MARGIN = 1e-10
"""Relative tightening of every window's limits: the loop recomputes the platform states by its own
(compensated) sums over the whole ride, a backend by its own over the window; they differ in the last
bits (about 1e-14 relative over a few hundred samples), which must not put an emitted state a bit
beyond a limit."""


def tightening(solver: str, profile: AccuracyProfile) -> tuple[float, float]:
    """How much a window's limits are tightened for ``solver``: ``(absolute, relative)``.

    The in-house interior points (:data:`OPERATOR_WINDOWS`) keep every iterate
    strictly inside every limit (their slacks are recomputed from the inputs):
    only the rounding margin :data:`ROUNDING_MARGIN`. Any other backend's answer
    may exceed a limit by its tolerance, the profile's ``eps_abs`` (absolute):
    its windows are solved within the limits less that as well
    (:meth:`~qpwash.simulator.SimulatorLimits.tightened`). A limit is never widened.
    """
    return (0.0 if solver in OPERATOR_WINDOWS else profile.eps_abs), ROUNDING_MARGIN


class _Plant:
    """One 2-DOF pair of the loop: its problem, its states, its plan and what was emitted.

    The platform's kinematics are carried by the compensated running sums of
    :func:`~qpwash.simulator.integrate_from`, so that the states the loop checks
    are, bit for bit, those :func:`~qpwash.trajectory.evaluate` recomputes from
    the closed loop (and from the CSV written of it).
    """

    def __init__(self, problem: WashoutProblem, margin: tuple[float, float]) -> None:
        self.problem = problem
        tight = problem.limits.tightened(*margin)  # the windows are cut from this: the limits less the margin
        self.window_problem = WashoutProblem(problem.model, problem.u_a, tight, problem.Q, problem.R)
        self.lim = problem.limit_vector()
        self.x_e = np.zeros(problem.model.A.shape[0])
        self.sums, self.comp = np.zeros(3), np.zeros(3)
        self.plan: FloatArray | None = None
        self.u_closed = np.zeros((problem.n, 2))
        self.solve_times: list[float] = []

    @property
    def p(self) -> FloatArray:
        """The platform state ``(theta, v, d)`` now."""
        dt = self.problem.dt
        total = self.sums + self.comp
        return np.array([total[0] * dt, total[1] * dt, total[2]])

    def shifted(self, K: int, size: int) -> FloatArray | None:
        """The previous plan without its first ``K`` inputs, extended by zeros to ``size``."""
        if self.plan is None:
            return None
        out = np.zeros((size, 2))
        keep = min(len(self.plan) - K, size)
        if keep > 0:
            out[:keep] = self.plan[K : K + keep]
        return out

    def quantities(self, apply: FloatArray, k0: int) -> FloatArray:
        """The limited quantities (rows, 5) if ``apply`` is emitted from sample ``k0``.

        Columns ``theta_dot, a, theta, v, d`` at samples ``k0 .. k0 + m`` (``m`` inputs; the
        last row is the state the last input produces, input columns 0), cut at the ride's end.
        """
        n = self.problem.n
        m = len(apply)
        theta, v, d = np.empty(m + 1), np.empty(m + 1), np.empty(m + 1)
        sums, comp = self.sums.copy(), self.comp.copy()
        extended = np.vstack([apply, np.zeros((1, 2))])
        integrate_from(extended, self.problem.dt, sums, comp, theta, v, d)
        rows = min(m + 1, n - k0)
        return np.column_stack([extended[:rows], theta[:rows], v[:rows], d[:rows]])

    def excess(self, apply: FloatArray, k0: int) -> float:
        """Largest relative excess of a limit if ``apply`` is emitted from sample ``k0`` (0: none)."""
        y = self.quantities(apply, k0)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.abs(y) / self.lim - 1.0
        return float(max(0.0, np.max(np.where(np.isfinite(self.lim), rel, -np.inf), initial=-np.inf)))

    def emit(self, apply: FloatArray, k0: int, plan: FloatArray) -> None:
        """Apply ``apply`` from sample ``k0`` and keep ``plan`` as the plan the next window shifts."""
        m = len(apply)
        self.u_closed[k0 : k0 + m] = apply
        A, B, u_a = self.problem.model.A, self.problem.model.B, self.problem.u_a
        for j in range(m):
            self.x_e = A @ self.x_e + B @ (apply[j] - u_a[k0 + j])
        theta, v, d = np.empty(m), np.empty(m), np.empty(m)  # apart: the kernel reads v after writing d
        integrate_from(np.ascontiguousarray(apply), self.problem.dt, self.sums, self.comp, theta, v, d)
        self.plan = np.asarray(plan, dtype=float)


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
    problem = scenario if isinstance(scenario, WashoutProblem) else build_problem(scenario)
    out, plants = _receding_horizon([problem], solver, form, accuracy, settings, native=native)
    out.trajectory = evaluate(problem, plants[0].u_closed)
    if offline:
        out.J_offline, out.offline_status = _offline(problem, out.solver, out.form, out.accuracy)
    return out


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
    """The receding horizon on a six-DOF problem: every pair's window solved at every step.

    Parameters
    ----------
    problem
        A :class:`~qpwash.sixdof.SixDofProblem` (or a :class:`~qpwash.scenario6.Scenario6`); with
        coupling rows (hexapod legs, cylinder) the pairs they read are one window
        (:mod:`qpwash.mpc_coupled`).
    solver, form, accuracy, settings, offline, native
        As for :func:`run_mpc`; ``offline`` solves the six-DOF problem whole.
    """
    from .scenario6 import Scenario6
    from .sixdof import build_problem6, evaluate6

    if isinstance(problem, Scenario6):
        problem = build_problem6(problem)
    out, plants = _receding_horizon(
        problem.problems, solver, form, accuracy, settings, native=native, six=problem
    )
    out.trajectory = evaluate6(problem, problem.join([plant.u_closed for plant in plants]))
    if problem.coupling is not None:
        out.emitted_excess_rel = max(out.emitted_excess_rel, _emitted_workspace(problem, out))
    out.extras["pairs"] = {
        pair: {
            "J_mpc": float(evaluate(plant.problem, plant.u_closed).cost),
            "fallbacks": out.extras["fallbacks_by_pair"][i],
            "solve_latency_s": latency_stats(np.asarray(plant.solve_times)),
        }
        for i, (pair, plant) in enumerate(zip(problem.pairs, plants, strict=True))
    }
    if offline:
        out.J_offline, out.offline_status = _offline(problem, out.solver, out.form, out.accuracy)
    return out


def _emitted_workspace(problem: Any, out: MPCResult) -> float:
    """The closed loop's poses against the true workspace: ``extras["legs"]`` and the cylinder's excess.

    Recomputed from the emitted trajectory (each pair's ``theta`` and ``d``): the exact legs
    (:func:`qpwash.hexapod.exact_leg_report`; ``legs`` in the summary) and the relative excess of the
    cylinder's rows (returned, 0 when every pose is inside).
    """
    traj: Any = out.trajectory  # a Trajectory6
    quantities = [np.column_stack([t.u_s, t.theta, t.v, t.d]) for t in traj.parts]
    pose = pose_of_pairs(problem.pairs, quantities, len(traj.t))
    ws = problem.workspace
    if ws.hexapod is not None:
        out.extras["legs"] = exact_leg_report(ws.hexapod, pose).as_dict()
    cylinder = coupling_rows(None, cylinder_radius=ws.cylinder_radius, sides=ws.cylinder_sides)
    return 0.0 if cylinder is None else cylinder.excess_rel(pose)


def _offline(problem: Any, solver: str, kind: str, accuracy: str | AccuracyProfile) -> tuple[float, str]:
    """``(J_offline, offline_status)``: the whole ride at once (module docstring, offline reference)."""
    from .pipeline import solve

    by = ""
    if kind == "condensed-dense" and problem.N > DENSE_OFFLINE_MAX_N:
        solver, kind = OFFLINE_REFERENCE
        by = f" (by {solver}:{kind}: the dense condensed form of N = {problem.N} is not built)"
    full = solve(problem, solver, kind, accuracy)
    cost = full.trajectory.cost if full.trajectory is not None else math.nan
    return cost, str(full.status) + by


def _receding_horizon(
    problems: list[WashoutProblem],
    solver: str,
    form: str | None,
    accuracy: str | AccuracyProfile,
    settings: MPCSettings | None,
    *,
    native: bool,
    six: Any = None,
) -> tuple[MPCResult, list[_Plant]]:
    """The loop: every K samples, each pair's window from its states now, then the checks, then emit.

    One step, timed whole from its start: build and solve each pair's window,
    judge each plan (status, certificate, and the exact limits of all it would
    emit); if the step is past its deadline, every pair emits its previous
    plan's next inputs (a miss); else a pair whose plan failed emits its
    previous plan's (a fallback). The previous plan is always feasible (its
    terminal row), so what is emitted is within every limit; that is checked
    too, and the largest excess reported (``emitted_excess_rel``, 0).

    ``six``, a six-DOF problem with coupling rows: the pairs they read are one
    :class:`~qpwash.mpc_coupled.CoupledWindow` (one solve, one fallback for all of them).
    """
    from .solvers import preferred_form

    if settings is None:
        raise InputError("run_mpc needs MPCSettings (the horizon)")
    backend = get_backend(solver)
    kind = resolve_form(backend, form or preferred_form(backend))
    check_window_form(solver, kind)
    profile = get_profile(accuracy) if isinstance(accuracy, str) else accuracy
    first = problems[0]
    n, dt, K = first.n, first.dt, settings.every
    window = round(settings.horizon_s / dt) + 1
    deadline = settings.deadline(dt)
    base = kind.split("-")[0]
    dense = kind == "condensed-dense"
    margin = tightening(solver, profile)
    plants = [_Plant(p, margin) for p in problems]
    sessions = [make_session(solver, profile, K) if native else None for _ in plants]
    solve = backend.solve
    assert solve is not None
    coupled = None
    if six is not None and six.coupling is not None:
        # fftcg's session builds the coupled pairs' window forms too (O(n), no FFT).
        builder = next((s for s in sessions if isinstance(s, FftcgSession)), None)
        coupled = CoupledWindow(
            six,
            plants,
            solve,
            base,
            profile,
            margin,
            settings.relinearise,
            warm_start=solver in WARM_START,
            pair_form=None if builder is None or base != "operator" else builder.form,
        )
        sessions = [None if i in coupled.index else s for i, s in enumerate(sessions)]
    members = set(coupled.index) if coupled is not None else set()
    counted_by = {i: coupled.index[0] for i in members} if coupled is not None else {}

    def solve_window(i: int, wp: WashoutProblem, plan: FloatArray | None) -> tuple[Any, Any, bool]:
        session = sessions[i]
        # A session that builds its windows' forms itself (fftcg: O(n), no FFT) is given the problem.
        qp = session.form(wp) if isinstance(session, FftcgSession) else build_form(wp, base, dense=dense)
        if session is not None:
            result, used = session.solve(qp, _initial_point(qp, plan) if session.takes_initial else None)
            return qp, result, used
        start = _initial_point(qp, plan) if solver in WARM_START else None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = solve(qp, profile, initvals=start) if start is not None else solve(qp, profile)
        return qp, result, start is not None

    # Whatever the windows' solves compile (the first windows' and the last ones', without a
    # terminal condition) is compiled or loaded before any step's clock.
    compile_s = 0.0
    if backend.prepare is not None and coupled is not None:
        compile_s += coupled.prepare(lambda form: _prepare(backend, form), window, n, settings.preview)
    if backend.prepare is not None:
        for i, plant in enumerate(plants):
            if i in members:
                continue
            for k0 in sorted({0, max(n - window, 0)}):
                edge = _window_problem(
                    plant.window_problem, k0, min(window, n - k0), plant.x_e, plant.p, settings.preview
                )
                compile_s += _prepare(backend, build_form(edge, base, dense=dense))
    # The cyclic collector would pause a step for 50-100 ms now and then (a full collection over
    # every object the imports and compiled kernels left: 82 ms, once in the 2001 steps of the 20 s
    # random ride at H = 2 s, against a p99 of 3 ms). What exists before the warm-up is frozen out
    # of its reach (gc.freeze), as a real-time loop would; the warm-up then runs on what the full
    # collection left in the caches, not the first step.
    gc.collect()
    gc.freeze()
    try:
        # Warm-up: one window per pair (imports, compiled kernels, caches, sessions), not timed.
        if coupled is not None:  # not timed either: the coupled window's first step, then forgotten
            coupled.step(0, min(window, n), K, n, settings.preview)
            coupled.reset()
        for i, plant in enumerate(plants):
            if i in members:
                continue
            warm = _window_problem(
                plant.window_problem, 0, min(window, n), plant.x_e, plant.p, settings.preview
            )
            qp_w, res_w, _ = solve_window(i, warm, None)
            if res_w.x is not None:
                u_w = qp_w.to_inputs(res_w.x)
                certify(warm, u_w, qp_w.limit_multipliers(res_w.y, res_w.z, res_w.z_box))
                plant.excess(u_w, 0)  # the exact check's kernels too (loaded in the first step before)

        solve_times, step_times, iterations, statuses = [], [], [], []
        fallbacks = [0] * len(plants)
        reasons: dict[str, int] = {}
        warm_started = certified = misses = 0
        worst_window = worst_emitted = 0.0
        k0 = 0
        while k0 < n:
            t0 = time.perf_counter()
            size = min(window, n - k0)
            m = min(K, n - k0)
            step_solve, step_iter, step_status = 0.0, 0, str(Status.OPTIMAL)
            plans: list[FloatArray | None] = [None] * len(plants)
            why: list[str] = [""] * len(plants)
            audit: list[tuple[WashoutProblem, Any, Any, FloatArray, Status]] = []
            for i, plant in enumerate(plants):
                if i in members:
                    continue
                wp = _window_problem(plant.window_problem, k0, size, plant.x_e, plant.p, settings.preview)
                qp, result, used = solve_window(i, wp, plant.shifted(K, size))
                warm_started += int(used)
                plant.solve_times.append(float(result.solve_time_s))
                step_solve += float(result.solve_time_s)
                step_iter = step_iter + int(result.iterations) if result.iterations is not None else step_iter
                status = result.status
                u_plan = qp.to_inputs(result.x) if result.x is not None else None
                reason = ""
                if u_plan is None:
                    reason = f"no plan ({status})"
                else:
                    audit.append((wp, qp, result, u_plan, status))
                    if status is not Status.OPTIMAL:
                        reason = str(status)
                    elif plant.excess(u_plan, k0) > 0:  # the whole plan: a later step may fall back on it
                        status, reason = Status.INACCURATE, "the plan exceeds a limit"
                if reason:
                    step_status = str(status) if step_status == str(Status.OPTIMAL) else step_status
                plans[i] = None if reason else u_plan
                why[i] = reason
            if coupled is not None:
                answer = coupled.step(k0, size, K, n, settings.preview)
                step_solve += answer.solve_time_s
                step_iter += answer.iterations
                warm_started += answer.warm_started
                for i, plan in zip(coupled.index, answer.plans, strict=True):
                    plans[i], why[i] = plan, answer.reason
                if answer.reason:
                    step_status = answer.status if step_status == str(Status.OPTIMAL) else step_status
            late = time.perf_counter() - t0 > deadline
            misses += int(late)
            for i, plant in enumerate(plants):
                shifted = plant.shifted(K, size)
                fallback = shifted if shifted is not None else np.zeros((size, 2))  # at rest: stays at rest
                plan = plans[i]
                if late or plan is None:
                    if not late and counted_by.get(i, i) == i:  # a coupled window falls back once
                        fallbacks[i] += 1
                        reasons[why[i]] = reasons.get(why[i], 0) + 1
                    plan = fallback
                apply = _first(plan, m)
                worst_emitted = max(worst_emitted, plant.excess(apply, k0))
                plant.emit(apply, k0, plan)
            step_times.append(time.perf_counter() - t0)
            # The certificates audit the plans; what is emitted does not depend on them: after the clock.
            for wp, qp, result, u_plan, status in audit:
                cert = certify(wp, u_plan, qp.limit_multipliers(result.y, result.z, result.z_box))
                certified += int(status is Status.OPTIMAL and cert.passes(profile.eps_abs))
                worst_window = max(worst_window, cert.excess_rel)
            if coupled is not None:
                passed, worst = coupled.certified(answer)
                certified += passed
                worst_window = max(worst_window, worst)
            solve_times.append(step_solve)
            iterations.append(step_iter)
            statuses.append("deadline" if late else step_status)
            k0 += K
    finally:
        gc.unfreeze()

    out = MPCResult(
        trajectory=None,
        settings=settings,
        solver=solver,
        form=kind,
        accuracy=profile.name,
        window=window,
        steps=len(step_times),
        solve_time_s=np.asarray(solve_times),
        step_time_s=np.asarray(step_times),
        iterations=list(iterations),
        statuses=statuses,
        fallbacks=sum(fallbacks),
        warm_started=warm_started,
        misses=misses,
        emitted_excess_rel=worst_emitted,
        extras={
            "certified_steps": certified,
            "compile_time_s": compile_s,
            "max_window_excess_rel": worst_window,
            "fallbacks_by_pair": fallbacks,
            "fallback_reasons": reasons,
            "coupled_pairs": list(coupled.pairs) if coupled is not None else [],
            "relinearise": settings.relinearise,
            "leg_margin_m": coupled.leg_margin_m if coupled is not None else None,
            "refused_plan_legs_m": coupled.worst_plan_legs_m if coupled is not None else None,
            "window_tightening": {"absolute": margin[0], "relative": margin[1]},
            "session_setups": _total(s.setups if s is not None else None for s in sessions),
            "session_updates": _total(s.updates if s is not None else None for s in sessions),
        },
    )
    return out, plants


def _first(plan: FloatArray, m: int) -> FloatArray:
    """The first ``m`` inputs of ``plan`` (zeros past its end: at rest, by its terminal row)."""
    out = np.zeros((m, 2))
    k = min(m, len(plan))
    out[:k] = plan[:k]
    return out


def _total(values: Any) -> int | None:
    """The sum of ``values``, or ``None`` if any is ``None``."""
    items = list(values)
    return None if any(v is None for v in items) else sum(int(v) for v in items)
