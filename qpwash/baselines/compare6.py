"""QP, LQR and classical washout on a six-DOF ride: the baselines per pair, judged together.

The six-DOF QP is solved whole (:mod:`qpwash.sixdof`); the LQR and the
classical washout are per-axis designs, so each is built and tuned per pair
(pitch-surge, roll-sway mirrored, yaw-heave without tilt coordination) on that
pair's 2-DOF problem, and their inputs are joined and judged by
:func:`qpwash.sixdof.evaluate6` on the same six-DOF problem as the QP: the costs
are directly comparable. With a coupled workspace (hexapod, cylinder) the
per-axis tuning does not see the legs, so each baseline's joined command is
re-tuned on them: first scaled down as a whole until the exact legs and the
cylinder hold (:func:`workspace_scale`), then each input channel's gain is
lowered or raised back (never above 1) to the lowest J at which they still hold
(:func:`workspace_tune`). The QP's own solve re-linearises its legs
(``relinearise``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..pipeline import LEG_TOLERANCE_M, SolveOutcome, solve
from ..ride import Ride
from ..scenario import Scenario
from ..scenario6 import Scenario6
from ..sixdof import SixDofProblem, Trajectory6, build_problem6, evaluate6
from ..solvers import Status
from ..vestibular import GRAVITY
from ..watchdog import solve_with_watchdog
from ..workspace import coupling_rows, exact_legs
from .classical import ClassicalWashout, classical_parameters, classical_washout
from .lqr import LQRParameters, LQRWashout, lqr_parameters, lqr_washout

__all__ = ["Comparison6", "WorkspaceTuning", "compare6", "workspace_scale", "workspace_tune"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Comparison6:
    """The three methods on one six-DOF scenario; the baselines per pair."""

    scenario: Scenario6
    problem: SixDofProblem
    qp: SolveOutcome
    lqr: tuple[LQRWashout, ...]
    classical: tuple[ClassicalWashout, ...]
    lqr_trajectory: Trajectory6
    classical_trajectory: Trajectory6
    times: dict[str, float]
    workspace_scales: dict[str, float] = dataclasses.field(default_factory=dict)
    workspace_tunings: dict[str, WorkspaceTuning] = dataclasses.field(default_factory=dict)

    def trajectories(self) -> dict[str, Trajectory6]:
        """Trajectory of each method that has one."""
        out = {"qp": self.qp.trajectory, "lqr": self.lqr_trajectory, "classical": self.classical_trajectory}
        return {k: v for k, v in out.items() if v is not None}

    @property
    def ratios_valid(self) -> bool:
        """Whether the J ratios compare with the optimal QP (its judged status is ``optimal``)."""
        return self.qp.trajectory is not None and self.qp.status is Status.OPTIMAL

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: cost per method and per pair, the tuning per pair, ratios of J."""
        trajs = self.trajectories()
        per_pair = {name: {p: _cost(t.part(p)) for p in self.problem.pairs} for name, t in trajs.items()}
        j_qp = self.qp.trajectory.cost if self.qp.trajectory is not None else None
        qp_summary = self.qp.summary()
        return {
            "name": self.scenario.name,
            "dof": 6,
            "pairs": list(self.problem.pairs),
            "N": self.scenario.N,
            "dt": self.scenario.dt,
            "limits": self.scenario.limits.as_dict(),
            "qp_status": qp_summary["status"],
            "ratios_valid": self.ratios_valid,
            "methods": {
                "qp": {
                    "status": qp_summary["status"],
                    "solver": self.qp.solver,
                    "form": self.qp.form,
                    "accuracy": self.qp.accuracy,
                    "cost": j_qp,
                    "max_violation_rel": qp_summary["max_violation_rel"],
                    "message": self.qp.message,
                },
                "lqr": {
                    "cost": self.lqr_trajectory.cost,
                    "workspace_scale": self.workspace_scales.get("lqr", 1.0),
                    **self._tuning("lqr"),
                    "max_violation_rel": self.lqr_trajectory.max_violation_rel,
                    "per_pair": [w.summary() for w in self.lqr],
                },
                "classical": {
                    "cost": self.classical_trajectory.cost,
                    "workspace_scale": self.workspace_scales.get("classical", 1.0),
                    **self._tuning("classical"),
                    "max_violation_rel": self.classical_trajectory.max_violation_rel,
                    "per_pair": [w.summary() for w in self.classical],
                },
            },
            "cost_per_pair": per_pair,
            "ratios": {
                f"J_{name}/J_qp": (trajs[name].cost / j_qp if j_qp else None) for name in ("lqr", "classical")
            },
            "times": self.times,
        }

    def _tuning(self, name: str) -> dict[str, Any]:
        tuning = self.workspace_tunings.get(name)
        return {} if tuning is None else {"workspace_tuning": tuning.summary()}


def _cost(trajectory: Any) -> float | None:
    return None if trajectory is None else float(trajectory.cost)


def pair_scenario(scenario: Scenario6, problem: SixDofProblem, pair: str) -> Scenario:
    """The 2-DOF scenario of one pair (its model, limits, weights and mirrored ride), for the baselines."""
    p = problem.problems[problem.pairs.index(pair)]
    return Scenario(
        ride=Ride(scenario.dt, p.u_a[:, 0], p.u_a[:, 1], name=f"{scenario.ride.name}-{pair}"),
        vestibular=scenario.vestibular.plane_model(pair),
        limits=p.limits,
        Q=p.Q,
        R=p.R,
        name=f"{scenario.name}-{pair}",
        baselines=scenario.baselines,
        source=scenario.source,
    )


YAW_ANGLE_WEIGHT = 1.0 / math.pi**2
"""LQR weight on the yaw angle when it has no limit: without tilt nothing else sees that
integrator, and the Riccati equation has no stabilising solution with weight 0."""


def _lqr_params(scenario: Scenario, gravity: float) -> LQRParameters:
    params = lqr_parameters(scenario)
    if gravity == 0.0 and params.R_d[2] == 0.0:
        params = dataclasses.replace(params, R_d=(params.R_d[0], params.R_d[1], YAW_ANGLE_WEIGHT))
    return params


def compare6(
    scenario: Scenario6,
    *,
    solver: str = "piqp",
    form: str | None = None,
    accuracy: str = "high",
    time_limit_s: float | None = None,
) -> Comparison6:
    """Run the six-DOF QP and the per-pair LQR and classical washouts (module docstring)."""
    problem = build_problem6(scenario)
    pairs = [pair_scenario(scenario, problem, pair) for pair in problem.pairs]
    for sc in pairs:  # validate every table before any work
        lqr_parameters(sc)
        classical_parameters(sc)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    if time_limit_s is None:
        qp = solve(problem, solver, form, accuracy)
    else:
        qp = solve_with_watchdog(problem, solver, form, accuracy, time_limit_s=time_limit_s)
    times["qp"] = time.perf_counter() - t0
    gravities = [0.0 if pair == "yaw-heave" else GRAVITY for pair in problem.pairs]
    t0 = time.perf_counter()
    lqr = tuple(
        lqr_washout(sc, _lqr_params(sc, g), problem=p, gravity=g)
        for sc, p, g in zip(pairs, problem.problems, gravities, strict=True)
    )
    times["lqr"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    classical = tuple(
        classical_washout(sc, problem=p, gravity=g)
        for sc, p, g in zip(pairs, problem.problems, gravities, strict=True)
    )
    times["classical"] = time.perf_counter() - t0
    scales: dict[str, float] = {}
    tunings: dict[str, WorkspaceTuning] = {}
    joined = {}
    for name, washouts in (("lqr", lqr), ("classical", classical)):
        u = problem.join([np.asarray(w.trajectory.u_s) for w in washouts])
        scales[name] = workspace_scale(problem, u)
        joined[name] = scales[name] * u
        if problem.coupling is not None:
            t0 = time.perf_counter()
            tunings[name] = workspace_tune(problem, u, start=scales[name])
            times[f"{name}_workspace_tuning"] = time.perf_counter() - t0
            joined[name] = tunings[name].gains * u
    lqr_traj = evaluate6(problem, joined["lqr"])
    classical_traj = evaluate6(problem, joined["classical"])
    return Comparison6(
        scenario, problem, qp, lqr, classical, lqr_traj, classical_traj, times, scales, tunings
    )


def _fits(problem: SixDofProblem, u: FloatArray) -> bool:
    """Whether ``u`` keeps the exact legs within their strokes and the pose inside the cylinder."""
    ws = problem.workspace
    assert ws is not None
    pose = problem.pose(u)
    if ws.hexapod is not None and exact_legs(ws.hexapod, pose).worst > LEG_TOLERANCE_M:
        return False
    if ws.cylinder_radius is not None:
        rows = coupling_rows(None, cylinder_radius=ws.cylinder_radius, sides=ws.cylinder_sides)
        assert rows is not None
        return rows.excess_rel(pose) <= 1e-12
    return True


def workspace_scale(problem: SixDofProblem, u: FloatArray, *, iterations: int = 40) -> float:
    """The largest factor ``s`` in [0, 1] (bisection) with which ``s u`` fits a coupled workspace.

    A baseline is tuned per pair on the box limits; a hexapod's legs and a
    cylinder couple the pairs, so its command is then scaled down as a whole
    (the platform pose from rest scales with it) until the exact legs and the
    cylinder hold: the baseline "tuned until the exact legs hold". 1 without a
    coupled workspace or when the command already fits.
    """
    if problem.coupling is None or _fits(problem, u):
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if _fits(problem, mid * u):
            lo = mid
        else:
            hi = mid
    return lo


@dataclass(frozen=True)
class WorkspaceTuning:
    """Per-channel gains of a baseline's command re-tuned on a coupled workspace.

    Attributes
    ----------
    gains
        Factor (6,) on each input channel (:data:`~qpwash.vestibular6.INPUTS`
        order), in [0, 1]; 0 for a channel the command does not use.
    cost_uniform, cost
        J of the command scaled as a whole (:func:`workspace_scale`) and with
        the per-channel gains; ``cost <= cost_uniform``.
    steps
        Gain steps taken (:func:`workspace_tune`).
    """

    gains: FloatArray
    cost_uniform: float
    cost: float
    steps: int

    def summary(self) -> dict[str, Any]:
        """JSON-ready: gains by channel name, both costs, the steps."""
        from ..vestibular6 import INPUTS

        return {
            "gains": {name: float(g) for name, g in zip(INPUTS, self.gains, strict=True)},
            "cost_uniform_scale": self.cost_uniform,
            "cost": self.cost,
            "steps": self.steps,
        }


def _quadratic(problem: SixDofProblem, u: FloatArray, channels: list[int]) -> tuple[FloatArray, FloatArray]:
    """``(g, A)`` with ``J(gains) = J(0) + g' s + s' A s`` on the channels (J is quadratic in them).

    The sensation error and the platform's inputs are linear in each channel's
    gain, so J is an exact quadratic; its coefficients come from
    ``1 + 2n + n(n-1)/2`` evaluations of the same judge (:func:`evaluate6`).
    """

    def cost(s: dict[int, float]) -> float:
        gains = np.zeros(u.shape[1])
        for i, v in s.items():
            gains[i] = v
        return evaluate6(problem, u * gains).cost

    n = len(channels)
    j0 = cost({})
    plus = [cost({c: 1.0}) for c in channels]
    minus = [cost({c: -1.0}) for c in channels]
    g = np.array([(p - m) / 2 for p, m in zip(plus, minus, strict=True)])
    A = np.diag([(p + m) / 2 - j0 for p, m in zip(plus, minus, strict=True)])
    for a in range(n):
        for b in range(a + 1, n):
            both = cost({channels[a]: 1.0, channels[b]: 1.0})
            A[a, b] = A[b, a] = (both - j0 - g[a] - g[b] - A[a, a] - A[b, b]) / 2
    return g, A


def _gain_step(
    problem: SixDofProblem, poses: FloatArray, gains: FloatArray, g: FloatArray, A: FloatArray, radius: float
) -> FloatArray | None:
    """One QP step on the gains: J's exact quadratic, the legs linearised about the current pose.

    ``poses`` (n_c, N+1, 6) is the pose of each used channel alone (the pose
    is linear in the gains). The step stays within ``radius`` of ``gains``
    and in [0, 1]; ``None`` when the small QP has no answer.
    """
    import qpsolvers

    ws = problem.workspace
    assert ws is not None
    pose = np.einsum("c,cnj->nj", gains, poses)
    rows = coupling_rows(ws.hexapod, pose0=pose, cylinder_radius=ws.cylinder_radius, sides=ws.cylinder_sides)
    assert rows is not None
    F, lo, hi = rows.at(pose.shape[0])
    G = np.einsum("nmj,cnj->nmc", F, poses).reshape(-1, gains.size)
    keep = np.any(G != 0.0, axis=1)
    G, lo, hi = G[keep], lo.reshape(-1)[keep], hi.reshape(-1)[keep]
    import scipy.sparse as sp

    x = qpsolvers.solve_qp(
        sp.csc_matrix(2 * A),
        g,
        G=sp.csc_matrix(np.vstack([G, -G])),
        h=np.concatenate([hi, -lo]),
        lb=np.maximum(gains - radius, 0.0),
        ub=np.minimum(gains + radius, 1.0),
        solver="clarabel",
    )
    return None if x is None else np.clip(np.asarray(x, dtype=float), 0.0, 1.0)


def _model(g: FloatArray, A: FloatArray, v: FloatArray) -> float:
    """J's quadratic in the gains, less its constant ``J(0)`` (:func:`_quadratic`)."""
    return float(g @ v + v @ A @ v)


def workspace_tune(
    problem: SixDofProblem,
    u: FloatArray,
    *,
    start: float | None = None,
    max_steps: int = 30,
    rtol: float = 1e-9,
) -> WorkspaceTuning:
    """Re-tune a baseline's command per input channel to the lowest J at which the exact legs hold.

    The gains ``s`` (one per used input channel, in [0, 1]) scale the
    command's channels; J is an exact quadratic in them (:func:`_quadratic`)
    and the pose is linear in them. From the command scaled as a whole
    (``start``, by default :func:`workspace_scale`), which fits, each step
    solves the small QP of J with the exact legs linearised about the current
    pose and the cylinder (:func:`_gain_step`, a trust region), and takes
    the longest of the steps 1, 1/2, 1/4, ... at which the exact legs and the
    cylinder hold and J falls; the region shrinks when none does. Every
    accepted gain vector fits and J never rises: the baseline tuned on the
    legs, judged like the QP (a local optimum: the fitting set is not convex
    in the gains). Gains stay <= 1, above which the per-pair box tuning would
    no longer hold.
    """
    scale = workspace_scale(problem, u) if start is None else float(start)
    channels = [i for i in range(u.shape[1]) if np.any(u[:, i] != 0.0)]
    gains = np.zeros(u.shape[1])
    gains[channels] = scale
    cost_uniform = evaluate6(problem, u * gains).cost
    if not channels or problem.coupling is None:
        return WorkspaceTuning(gains, cost_uniform, cost_uniform, 0)
    g, A = _quadratic(problem, u, channels)
    poses = np.stack([problem.pose(u * (np.arange(u.shape[1]) == c)) for c in channels])
    s = gains[channels].copy()
    model = partial(_model, g, A)

    def fits(v: FloatArray) -> bool:
        trial = np.zeros(u.shape[1])
        trial[channels] = v
        return _fits(problem, u * trial)

    radius, steps = 0.5, 0
    while steps < max_steps:
        steps += 1
        target = _gain_step(problem, poses, s, g, A, radius)
        if target is None:
            break
        accepted, gain = False, 0.0
        for t in 0.5 ** np.arange(8):
            trial = s + t * (target - s)
            if model(trial) < model(s) and fits(trial):
                gain = model(s) - model(trial)
                s, accepted = trial, True
                break
        if not accepted:
            radius /= 4
            if radius < 1e-6:
                break
        elif gain <= rtol * max(1.0, abs(cost_uniform)):
            break
    s = _coordinate_polish(s, g, A, fits)
    gains[channels] = s
    return WorkspaceTuning(gains, cost_uniform, evaluate6(problem, u * gains).cost, steps)


def _coordinate_polish(
    s: FloatArray,
    g: FloatArray,
    A: FloatArray,
    fits: Any,
    *,
    max_sweeps: int = 50,
    rtol: float = 1e-12,
    iterations: int = 40,
) -> FloatArray:
    """Coordinate sweeps on the gains: each to J's minimiser along it, or as far as the workspace holds.

    The last stage of :func:`workspace_tune`: the trust-region steps can stop
    short of a corner; here each gain in turn moves to the exact minimiser of
    the quadratic along it, clipped to [0, 1], or (bisection) to the last
    point on the way at which ``fits`` holds. J never rises.
    """
    s = s.copy()
    model = partial(_model, g, A)
    for _ in range(max_sweeps):
        before = model(s)
        for a in range(s.size):
            if A[a, a] <= 0.0:
                continue
            other = A[a] @ s - A[a, a] * s[a]
            trial = s.copy()
            trial[a] = float(np.clip(-(g[a] + 2 * other) / (2 * A[a, a]), 0.0, 1.0))
            if not fits(trial):
                lo, hi = s[a], trial[a]  # lo fits, hi does not
                for _ in range(iterations):
                    trial[a] = 0.5 * (lo + hi)
                    if fits(trial):
                        lo = trial[a]
                    else:
                        hi = trial[a]
                trial[a] = lo
            if model(trial) <= model(s):
                s = trial
        if before - model(s) <= rtol * max(1.0, abs(before)):
            break
    return s
