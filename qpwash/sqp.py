"""The sequential QP of a hexapod: exact legs, their curvature, a trust region and a step test.

The QP sees the six legs linearised about a pose. After a solve the exact
(nonlinear) leg lengths of the answer are recomputed, the legs linearised
about the answer's pose and the QP solved again, until a re-linearisation at
the answer leaves it in place.

**Second order.** Each re-solve carries the legs' curvature as a stage-wise
weight on the pose (:mod:`qpwash.pose_weight`): the Lagrangian Hessian
``sum_i lambda_i Hess l_i(q_k)`` of the legs, with the multipliers of the
previous solve, added to the QP's cost as
``1/2 sum_k (q_k - qbar_k)^T W_k (q_k - qbar_k)`` about the linearisation pose
``qbar``. Without it the QP ignores the legs' curvature and nothing damps a
step in a direction the cost hardly sees (the platform's x-y position during
a long sustained tilt: the whole JSBSim c1722 ride then cycles with period 2,
3.2 mm over a stroke, ``results/sixdof/hexapod-c1722-sqp-trace.txt``). The
weight is the QP's, never the reported ``J`` (the washout cost);
``qp_minimised`` in ``extras`` says what the last QP minimised.

The Hessian is indefinite: a lower stroke limit is a concave constraint, and
its negative curvature along the leg's sphere is the room the tangent plane
does not see. Its positive semidefinite part (``psd``) keeps every QP convex
but gives linear convergence only (it overestimates the curvature where it
removed some); all of it (``exact``) gives Newton's quadratic convergence,
but a QP that may be nonconvex. The scenario's ``curvature`` chooses
(:data:`qpwash.scenario6.CURVATURES`): ``auto`` (the default) tries the exact
curvature and, when that re-solve does not end ``optimal`` and no region can
be set first (below), solves the same linearisation again with the PSD part
(counted in ``sqp_fallbacks``); ``exact``, ``psd`` and ``off`` use one kind.
Every six-DOF form takes the
weight (:data:`qpwash.forms.stacked.POSE_WEIGHT_FORMS`; the operator form's
``fftcg`` as a stage cost of its Riccati recursion,
:mod:`qpwash.solvers.ipm.pose_cost`); one that did not would have
``curvature = "off"``. The certificate of a QP with
a nonconvex weight has no certified lower bound (:func:`qpwash.sixdof.certify6`).

**Acceptance: an exact l1 merit** (a trust-region SQP in the manner of
Fletcher's Sl1QP). A trial is judged by
``phi = J + rho sum_k sum_i e_ik``, ``e_ik`` the exact excess of leg ``i`` at
sample ``k`` beyond ``LEG_TOLERANCE_M`` (an excess within the tolerance is
not penalised: the legs hold there), with ``rho`` at least ``PENALTY`` times
the largest leg multiplier seen (it never falls). The QP's model of ``phi``
is its own cost (``J`` and the pose weight) plus ``rho`` times the excess of
the *linearised* legs; the trial is accepted if ``phi`` fell by at least
``ETA`` of the decrease the model predicted (:class:`Ratio`). ``J`` is the
same quadratic in the model and in ``phi``, so the model's error is the legs'
alone and is per sample: ``rho`` times the exact legs' excess beyond the
linearised ones, less the pose weight's term there (:attr:`Ratio.error`).
Where the model predicts no decrease beyond noise (rounding, or the trial's
own duality gap: the answer is then its QP's up to that), a trial is accepted
if ``phi`` does not rise beyond it, or if it is ``optimal`` with its legs
holding (the linearised rows' exact feasibility, which may cost ``J``). The
merit replaces two older rules: that a trial while the legs are over must cut
the worst excess to ``ACCEPT`` of the current one (it rejected, on the c1722
head with a short stroke, a step to a KKT point 5e-5 lower in J), and that a
trial whose legs hold is accepted whatever its J (at N = 1e5 it took a trial
1.3e-3 higher and stopped there, ``results/hexapod/sqp3/trace-N1e5-fftcg-cap.txt``).
A second-order correction (the rows shifted by the legs' linearisation error
at the trial) and an acceptance of a trial whose excess is its own
second-order term were tried and dropped (``results/hexapod/sqp3/README.md``).

**Trust region, per sample.** ``delta`` is a half width per sample, none at
first. A trial the merit rejects gets a region on the samples that carry 90 %
of its model's positive error (:meth:`Ratio.blame`) and those within
``SPREAD_S`` of them, ``SHRINK`` times the smaller of the region there and
the trial's largest step within ``SPREAD_S``; elsewhere it stays as it was.
Each sample's legs read only its own pose, so the model's error is local: a
region over the whole ride would throttle every spot for the one that failed
(at N = 1e5 the failures are a few short runs of samples in turn). Once a
re-solve was accepted, a sample without a region has rows ``CAP`` times the
last accepted step wide (at least ``CAP_FLOOR_M``, at most ``FREE_M``): a step
that grows by more than that in one re-solve (a jump to a far KKT point of
the QP's nonconvex model, 3e-2 m after steps of 7e-4 m at N = 1e5) is held
before it is judged. An accepted trial whose ratio is at least ``GOOD``
doubles the rows near where they held its step (the region's samples, and
the cap's that held it); a trial without an answer (a region too small to
undo the current excess makes the QP infeasible, or leaves fftcg no strictly
feasible start) doubles the region where it is set (the cap's rows if none
is), and the cap stays ``CAP`` times the last accepted step. The rows are
``|q(k) - q_c(k)| <= delta_k`` on the pose (angles: ``delta_k`` over the
platform joint radius). Rest lies outside the region, so the trial carries
the current answer as a start for interior points that need one (:attr:`qpwash.sixdof.SixDofProblem.start`).

**Region first.** An exact-curvature QP that does not end ``optimal`` but has
an answer whose exact legs exceed the target is judged a rejected trial: the
region is set where they fail (as above) and the exact QP solved again,
instead of falling back to the PSD part. Where the exact QP went to a far KKT
point of a nonconvex corner of the workspace, the region keeps it near the
linearisation, where the PSD part would trade Newton's rate for a linear
one. With the per-sample region and fftcg's barrier method (an exact QP now ends
``optimal`` where Mehrotra's path stalled) the N = 1e5 random ride reached
legs 2.5e-6 m over and exact-leg KKT stationarity 3.6e-5 after 8 re-solves
(``results/hexapod/sqp3/README.md``), against 3.7e-6 m and 0.12 after 10
with a region over the whole ride; not converged in 10. Without an answer
within trust rows, the region widens (above) with no PSD attempt (it would meet
the same rows); without an answer and without trust rows, or with legs that
fail nowhere, ``auto`` falls back to the PSD part. Any other
re-solve that ends without ``optimal`` but with an answer is judged like any
other (its answer is a linearisation point; it is returned only if no optimal
one follows).

**Stops** (``sqp_stop``, one of :data:`STOPS`):

* ``step test``: converged. The last accepted re-solve, linearised at the
  previous answer, moved the pose by at most ``STEP_TOLERANCE_M`` (angles
  times the joint radius), its legs hold within ``LEG_TOLERANCE_M``, it is
  ``optimal`` and no trust row held its step. The first solve (about the
  neutral pose) is never a step test: a converged loop has re-solved once at
  least.
* ``no progress``: ``STALLS`` accepted re-solves in a row with the legs
  holding, the region holding the step (and growing) and J falling by less
  than ``STALL`` (relative);
* ``not optimal``: ``POOR`` re-solves in a row, with the legs holding, end
  without ``optimal`` (the backend, not the linearisation, is then the limit);
* ``region floor``: the region shrank below ``MIN_TRUST_M`` at some sample;
* ``no move``: a rejected trial did not move;
* ``budget``: the scenario's ``relinearise`` re-solves are spent (0: off);
* ``failed``: the first solve, or a re-solve without a region, gave no answer.

The outcome returned is the last accepted one, with in ``extras``: ``legs``
(its exact legs), ``sqp_iterations`` (re-solves, rejected ones included),
``sqp_rejected``, ``sqp_last_step_m`` (the largest pose change of the last
accepted re-solve from its linearisation point [m]; ``None`` without one),
``sqp_penalty`` (the merit's final ``rho`` [J/m]),
``trust_region_m`` (the region's narrowest half width [m]; ``None`` when never
used), ``trust_samples`` (how many samples carry a region), ``trust_active``
(the answer's step reached the region at some sample: then the answer of a
restricted QP),
``sqp_stop``, ``sqp_stop_detail`` (the stop in words, with its numbers),
``curvature`` (the mode used), ``sqp_fallbacks``, ``pose_weight`` (the returned
answer's QP: ``exact``, ``psd`` or ``None``), ``qp_minimised`` and ``pose_weight_term`` (the weight's
value at the answer), and ``kkt_exact`` (:func:`exact_kkt`: the KKT residual
of the exact-leg problem at the answer).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from scipy.ndimage import maximum_filter1d

from .forms.stacked import POSE_WEIGHT_FORMS
from .outcome import SolveOutcome
from .pose_weight import PoseWeight, leg_curvature
from .sixdof import SixDofProblem, certify6
from .solvers import Status
from .workspace import exact_legs

__all__ = [
    "ACCEPT",
    "CAP",
    "CAP_FLOOR_M",
    "ETA",
    "FREE_M",
    "GOOD",
    "LEG_TOLERANCE_M",
    "MIN_TRUST_M",
    "NOISE",
    "PENALTY",
    "POOR",
    "SHRINK",
    "SPREAD_S",
    "STALL",
    "STALLS",
    "STEP_TOLERANCE_M",
    "STOPS",
    "Ratio",
    "Trial",
    "exact_kkt",
    "sequential_qp",
]

LEG_TOLERANCE_M = 1e-6
"""Exact leg excess [m] up to which a hexapod solve's legs hold."""

STEP_TOLERANCE_M = 1e-6
"""The step test: a re-linearisation at the answer moves no platform joint by more than this [m]."""

ACCEPT = 0.9
"""Region first: an exact QP that does not end ``optimal`` fails on the samples whose legs exceed this
fraction of the current worst excess (the tolerance once the legs hold)."""

SHRINK = 0.25
"""A rejected trial's trust region: this fraction of its step (the largest within ``SPREAD_S``)."""

MIN_TRUST_M = 1e-9
"""A trust region below this [m] at any sample ends the loop (the pose's rows would be rounding noise)."""

SPREAD_S = 0.25
"""A region covers the samples whose exact legs failed and those within this time of them [s] (in whole
samples rounded up, at least one)."""

FREE_M = 1.0
"""The trust row's half width [m] at a sample without a region (once some sample has one): wider than
any pose step of a simulator's hexapod, so it never binds."""

STALL = 1e-9
"""Once the legs hold, a step held by the region that lowers J by less than this (relative) ends the loop."""

CAP = 4.0
"""Once a re-solve was accepted, the trust row's half width where no region is set is at most this many
times its step (the largest over the ride): a step that grows by more than this in one re-solve is
held before it is judged."""

CAP_FLOOR_M = 1e-3
"""``CAP`` never narrows a sample's rows below this [m]: a row much narrower than the answer's noise
would perturb an interior point's answer (its barrier) without holding anything."""

PENALTY = 2.0
"""The merit's penalty ``rho`` is at least this many times the largest leg multiplier seen."""

ETA = 1e-4
"""A trial is accepted if the merit falls by at least this fraction of the decrease the QP predicted."""

GOOD = 0.25
"""A ratio of actual to predicted decrease at least this good lets the region grow where it held the step.

A quarter, not the textbook's three quarters: the model's penalty credits the QP for removing the
current excess while the exact legs of the trial carry their own second-order excess again, so near a
solution with legs at a limit the ratio settles near a half (the Maratos effect, seen on the c1722 head
with a short stroke: 0.4-0.5 on every held step, and a region that never grew)."""

NOISE = 1e-12
"""Merit changes below this, relative to ``max(1, |J|)``, or below the trial's own duality gap (its
certificate's ``gap``: the trial is its QP's answer only up to it), are noise: a trial whose predicted
decrease is noise is accepted if the merit does not rise beyond it."""

STALLS = 3
"""The ``no progress`` stop needs this many accepted re-solves in a row held by the region, J falling
by less than ``STALL``."""

POOR = 2
"""The ``not optimal`` stop: this many re-solves in a row, with the legs holding, end without
``optimal``."""

_ATTEMPTS: dict[str, tuple[bool | None, ...]] = {
    "auto": (False, True),
    "exact": (False,),
    "psd": (True,),
    "off": (None,),
}
"""Per ``curvature``, the weights a re-solve tries in turn (``convexify`` False: exact, True: PSD)."""

STOPS = ("step test", "no progress", "not optimal", "region floor", "no move", "budget", "failed")
"""Why a sequential QP ended (``extras["sqp_stop"]``); only ``step test`` is convergence."""


class Ratio(NamedTuple):
    """A trial judged by the exact l1 merit ``phi = J + rho sum_k sum_i excess_ik`` (module docstring).

    Attributes
    ----------
    actual
        ``phi(current) - phi(trial)``, the exact legs.
    predicted
        The decrease the QP's model of ``phi`` predicted: its cost (``J`` and the pose weight) and
        the penalty on the *linearised* legs at the trial.
    error
        Each sample's share (rows,) of ``predicted - actual``: the penalty of the exact legs beyond
        that of the linearised ones, less the pose weight's term there.
    noise
        Merit changes below this are rounding.
    """

    actual: float
    predicted: float
    error: np.ndarray
    noise: float

    @property
    def rounding(self) -> bool:
        """Whether the model predicts no decrease beyond rounding."""
        return self.predicted <= self.noise

    @property
    def value(self) -> float:
        """``actual / predicted`` (``nan`` where the prediction is rounding)."""
        return math.nan if self.rounding else self.actual / self.predicted

    def accepts(self) -> bool:
        """The merit fell by ``ETA`` of a prediction, or (none predicted) rose by no more than rounding."""
        return self.actual >= -self.noise if self.rounding else self.actual >= ETA * self.predicted

    def blame(self) -> np.ndarray:
        """The samples (rows,) bool that carry 90 % of the model's positive error (all, if none is)."""
        positive = np.maximum(self.error, 0.0)
        total = float(positive.sum())
        if total <= 0.0:
            return np.ones(self.error.shape, dtype=bool)
        order = np.argsort(-positive, kind="stable")
        count = int(np.searchsorted(np.cumsum(positive[order]), 0.9 * total)) + 1
        mask = np.zeros(self.error.shape, dtype=bool)
        mask[order[:count]] = True
        return mask


class Trial(NamedTuple):
    """One re-solve of :func:`sequential_qp`, as its ``callback`` sees it.

    Attributes
    ----------
    number
        1 for the first re-solve.
    problem
        The re-linearised problem (its pose weight and trust rows included).
    outcome
        The judged solve.
    step_m
        Its largest pose change from the linearisation point [m] (angles
        times the joint radius); ``nan`` without an answer.
    legs_m
        Its exact legs' worst excess [m]; ``nan`` without an answer.
    accepted
        Whether the loop took it as the next linearisation point.
    merit
        How the merit judged it (:class:`Ratio`); ``None`` for a trial not judged by it (an exact
        QP that did not end ``optimal``, or no answer).
    """

    number: int
    problem: SixDofProblem
    outcome: SolveOutcome
    step_m: float
    legs_m: float
    accepted: bool
    merit: Ratio | None = None

    @property
    def ratio(self) -> float:
        """The merit's actual over predicted decrease; ``nan`` where not judged by it, or predicted noise."""
        return math.nan if self.merit is None else self.merit.value


def sequential_qp(
    problem: SixDofProblem,
    outcome: SolveOutcome,
    solve_once: Callable[[SixDofProblem], SolveOutcome],
    *,
    callback: Callable[[Trial], None] | None = None,
) -> SolveOutcome:
    """Re-linearise and re-solve a hexapod problem until the step test holds (module docstring).

    Parameters
    ----------
    problem
        The six-DOF problem with a hexapod, as first solved (legs linearised about the neutral pose).
    outcome
        Its first solve (its ``form`` decides whether the QP takes the legs' curvature).
    solve_once
        One judged solve of a (re-linearised) problem.
    callback
        Called with every re-solve's :class:`Trial` (a trace), after the loop judged it.
    """
    assert problem.workspace is not None and problem.hexapod is not None and problem.coupling is not None
    budget = problem.workspace.relinearise
    radius = problem.hexapod.platform_radius
    curvature = problem.workspace.curvature
    if outcome.form.split("-")[0] not in POSE_WEIGHT_FORMS:
        curvature = "off"  # the form takes no pose weight (yet)
    legs_at = [i for i, label in enumerate(problem.coupling.labels) if label.startswith("leg ")]
    spent = _times(outcome)
    best, best_problem = outcome, problem
    solves = rejected = fallbacks = stalls = poor = 0
    delta = np.full(problem.rows, math.inf)  # the region's half width per sample [m]; inf: none
    spread = max(1, math.ceil(SPREAD_S / problem.dt - 1e-9))
    trust_active = False
    last_step: float | None = None
    rho = _penalty(0.0, outcome, legs_at)
    stop, detail = "failed", "the first solve gave no answer"
    if outcome.trajectory is not None:
        pose = problem.pose(outcome.trajectory.u_s)
        legs = exact_legs(problem.hexapod, pose)
        outcome.extras["legs"] = legs.as_dict()
        while True:
            holds = legs.worst <= LEG_TOLERANCE_M
            if (
                holds
                and best.status is Status.OPTIMAL
                and not trust_active
                and last_step is not None
                and last_step <= STEP_TOLERANCE_M
            ):
                stop = "step test"
                detail = (
                    f"converged: a re-linearisation at the answer moved it by {last_step:.2g} m "
                    f"<= {STEP_TOLERANCE_M:g} m, the exact legs hold ({legs.worst:.2g} m), optimal, "
                    "no trust row active"
                )
                break
            if solves >= budget:
                stop = "budget"
                detail = f"{budget} re-solves spent" if budget else "re-linearisation off (relinearise = 0)"
                break
            widths = _widths(delta, last_step)
            start = None if widths is None else best.trajectory.u_s  # rest is outside the trust region
            target = _target(holds, legs.worst)
            lam = None if curvature == "off" else _leg_multipliers(best, legs_at)
            region_first = False
            for convexify in _ATTEMPTS[curvature] if lam is not None else (None,):
                weight = None
                if convexify is not None and lam is not None:
                    weight = leg_curvature(problem.hexapod, pose, lam, convexify=convexify)
                trial_problem = problem.relinearised(pose, widths, weight)
                trial = solve_once(dataclasses.replace(trial_problem, start=start))
                solves += 1
                spent = [a + b for a, b in zip(spent, _times(trial), strict=True)]
                if trial.status is Status.OPTIMAL or convexify is not False or solves >= budget:
                    break
                if not _answered(trial) and widths is not None:
                    break  # no answer within the rows: widened below (the PSD part would meet the same rows)
                # The exact curvature's QP did not end optimal. Region first: where its answer's exact
                # legs fail, set the region there and solve the exact QP again (module docstring).
                moved = _moved(problem, trial, pose, radius)
                if _answered(trial):
                    f_pose = problem.pose(trial.trajectory.u_s)
                    failed = _near(_sample_excess(problem, f_pose) > target, spread)
                    if failed.any():
                        if callback is not None:
                            callback(Trial(solves, trial_problem, trial, *moved, False))
                        rejected += 1
                        delta = _shrunk(delta, failed, _steps(f_pose - pose, radius), spread)
                        region_first = True
                        break
                fallbacks += 1  # nowhere to set a region: its PSD part, same pose
                if callback is not None:
                    callback(Trial(solves, trial_problem, trial, *moved, False))
            if region_first:
                if float(np.min(delta)) < MIN_TRUST_M:
                    stop, detail = "region floor", f"stalled: the trust region shrank below {MIN_TRUST_M:g} m"
                    break
                continue
            if not _answered(trial):
                if callback is not None:
                    callback(Trial(solves, trial_problem, trial, math.nan, math.nan, False))
                if widths is None:
                    stop = "failed"
                    detail = f"a re-solve ended {trial.status} without an answer: {trial.message}"
                    break
                rejected += 1
                # A region too small to undo the current excess: widen it where it is set (the cap is
                # CAP times the last step whatever happens here), or the cap's rows if none is set.
                delta = 2.0 * delta if np.isfinite(delta).any() else 2.0 * widths
                continue
            t_pose = problem.pose(trial.trajectory.u_s)
            t_legs = exact_legs(problem.hexapod, t_pose)
            steps = _steps(t_pose - pose, radius)
            step = float(np.max(steps, initial=0.0))
            poor = poor + 1 if holds and trial.status is not Status.OPTIMAL else 0
            rho = _penalty(rho, trial, legs_at)
            ratio = _ratio(problem, trial_problem, best, trial, pose, t_pose, rho)
            # Where the model sees nothing to gain (the answer is its QP's own, up to noise), a trial whose
            # legs hold is accepted even if J rose: it is the linearised rows' exact feasibility (the
            # current legs may be over within the tolerance), and the step test then judges it.
            accept = ratio.accepts() or (
                ratio.rounding and trial.status is Status.OPTIMAL and t_legs.worst <= LEG_TOLERANCE_M
            )
            if callback is not None:
                callback(Trial(solves, trial_problem, trial, step, t_legs.worst, accept, ratio))
            if poor >= POOR:  # the backend, not the linearisation, is the limit: no region helps
                if accept:
                    pose, legs, best, best_problem, last_step = t_pose, t_legs, trial, trial_problem, step
                    best.extras["legs"] = legs.as_dict()
                else:
                    rejected += 1
                stop = "not optimal"
                detail = f"legs hold, but the re-solves end {trial.status}, not optimal"
                break
            if accept:
                gain = best.trajectory.cost - trial.trajectory.cost
                held = np.zeros(problem.rows, bool) if widths is None else steps >= 0.99 * widths
                trust_active = bool(held.any())
                pose, legs, best, best_problem, last_step = t_pose, t_legs, trial, trial_problem, step
                best.extras["legs"] = legs.as_dict()
                stalled = (
                    legs.worst <= LEG_TOLERANCE_M
                    and trust_active
                    and gain <= STALL * abs(trial.trajectory.cost)
                )
                stalls = stalls + 1 if stalled else 0
                if stalls >= STALLS:
                    stop = "no progress"
                    detail = (
                        f"legs hold; the trust region held {STALLS} steps in a row, growing, "
                        "but J no longer falls"
                    )
                    break
                if trust_active and (ratio.value >= GOOD or ratio.rounding):
                    assert widths is not None  # the model held where the region held: let it grow there
                    grow = _near(held, spread) & (np.isfinite(delta) | held)  # not the cap's neighbours
                    delta = np.where(grow, 2.0 * widths, delta)
            else:
                rejected += 1
                if step <= 1e-12:
                    stop, detail = "no move", "stalled: a trial that does not move leaves the merit higher"
                    break
                # Rejected: the region is set where the QP's model of the merit was wrong (the legs'
                # linearisation and curvature are per sample: the model's error is local).
                delta = _shrunk(delta, _near(ratio.blame(), spread), steps, spread)
                if float(np.min(delta)) < MIN_TRUST_M:
                    stop, detail = "region floor", f"stalled: the trust region shrank below {MIN_TRUST_M:g} m"
                    break
    weight = best_problem.pose_weight
    extras: dict[str, Any] = {
        "sqp_iterations": solves,
        "sqp_rejected": rejected,
        "sqp_fallbacks": fallbacks,
        "sqp_last_step_m": last_step,
        "sqp_penalty": rho,
        "trust_region_m": float(np.min(delta)) if np.isfinite(delta).any() else None,
        "trust_samples": int(np.isfinite(delta).sum()),
        "trust_active": trust_active,
        "sqp_stop": stop,
        "sqp_stop_detail": detail,
        "curvature": curvature,
        "qp_minimised": _minimised(weight),
        "pose_weight": None if weight is None else ("psd" if weight.convex else "exact"),
        "pose_weight_term": None,
        "kkt_exact": None,
    }
    if best.trajectory is not None:
        if weight is not None:
            extras["pose_weight_term"] = weight.value(problem.pose(best.trajectory.u_s))
        extras["kkt_exact"] = exact_kkt(problem, best)
    best.extras.update(extras)
    if solves:
        best.build_time_s, best.setup_time_s, best.solve_time_s, best.compile_time_s = spent
    return best


def _ratio(
    problem: SixDofProblem,
    trial_problem: SixDofProblem,
    current: SolveOutcome,
    trial: SolveOutcome,
    pose: np.ndarray,
    t_pose: np.ndarray,
    rho: float,
) -> Ratio:
    """The merit's actual and predicted decrease from ``current`` (at ``pose``) to ``trial`` (at ``t_pose``).

    ``J`` is the same quadratic in the model and in the merit, so the model's error is the legs' alone:
    per sample, ``rho`` times the exact excess beyond the linearised one, less the pose weight's term.
    """
    assert problem.hexapod is not None and current.trajectory is not None and trial.trajectory is not None
    geometry = problem.hexapod
    linear = geometry.leg_lengths(pose) + np.einsum("nij,nj->ni", geometry.jacobian(pose), t_pose - pose)
    excess_now = _leg_excess(problem, geometry.leg_lengths(pose))
    excess = _leg_excess(problem, geometry.leg_lengths(t_pose))
    excess_linear = _leg_excess(problem, linear)
    weight = trial_problem.pose_weight
    term = np.zeros(problem.rows)
    if weight is not None:
        d = t_pose - weight.centre
        term = 0.5 * np.einsum("ni,nij,nj->n", d, weight.W, d)
    change = current.trajectory.cost - trial.trajectory.cost
    actual = change + rho * float(np.sum(excess_now) - np.sum(excess))
    predicted = change - float(np.sum(term)) + rho * float(np.sum(excess_now) - np.sum(excess_linear))
    noise = NOISE * max(1.0, abs(current.trajectory.cost))
    if trial.certificate is not None and math.isfinite(trial.certificate.gap):
        noise = max(noise, trial.certificate.gap)  # the trial is its QP's answer only up to its gap
    return Ratio(actual, predicted, rho * (excess - excess_linear) - term, noise)


def _leg_excess(problem: SixDofProblem, lengths: np.ndarray) -> np.ndarray:
    """Each sample's summed leg excess beyond the tolerance (rows,) [m]: the merit's l1 penalty.

    An excess within ``LEG_TOLERANCE_M`` is not penalised: the legs hold there, and the exact legs'
    own second-order term along a short step (below the tolerance) must not outweigh the step's gain
    in ``J`` (the Maratos effect).
    """
    assert problem.hexapod is not None
    geometry = problem.hexapod
    over = np.maximum(lengths - geometry.l_max - LEG_TOLERANCE_M, 0.0)
    over += np.maximum(geometry.l_min - LEG_TOLERANCE_M - lengths, 0.0)
    return np.sum(over, axis=1)


def _penalty(rho: float, outcome: SolveOutcome, legs_at: list[int]) -> float:
    """The merit's penalty: never lower, at least ``PENALTY`` times ``outcome``'s largest leg multiplier."""
    lam = _leg_multipliers(outcome, legs_at)
    if lam is None or lam.size == 0:
        return rho
    return max(rho, PENALTY * float(np.max(np.abs(lam))))


def _widths(delta: np.ndarray, last_step: float | None) -> np.ndarray | None:
    """The trust rows' half widths (rows,) [m] for the next re-solve, or ``None`` for none.

    ``delta`` where a region is set; elsewhere ``CAP`` times the last accepted step (at least
    ``CAP_FLOOR_M``, at most ``FREE_M``) once a re-solve was accepted, ``FREE_M`` before that if some
    sample has a region.
    """
    if last_step is None and not np.isfinite(delta).any():
        return None
    free = FREE_M if last_step is None else min(FREE_M, max(CAP * last_step, CAP_FLOOR_M))
    return np.where(np.isfinite(delta), delta, free)


def exact_kkt(problem: SixDofProblem, outcome: SolveOutcome) -> dict[str, float] | None:
    """The KKT residual of the exact-leg problem at an answer, with the answer's multipliers.

    The legs are linearised about the answer's own pose (their rows are then
    the exact legs' values and Jacobian there), without a trust region and
    without a pose weight, and the answer is judged with the multipliers of the
    QP that produced it (the pairs' limit rows, the legs and the cylinder; a
    trust row's multiplier is dropped, so a region that held the step shows as
    a residual):

    * ``stationarity``, ``stationarity_rel``: ``||grad J + C^T lambda||_inf``
      with the exact legs' Jacobian, absolute and relative as the
      certificate's (:mod:`qpwash.certificate`);
    * ``leg_complementarity``: ``sum lambda^+ (l_max - l(q)) + lambda^- (l(q) - l_min)``
      over the legs and samples, exact lengths; ``complementarity``: that of
      every row (the pairs' limits, the legs, the cylinder), and
      ``complementarity_rel``: it over ``max(1, |J|)``;
    * ``excess_rel``: the largest excess of any row, relative (the legs'
      relative to half the stroke).

    ``None`` without an answer or multipliers.
    """
    if outcome.trajectory is None or outcome.limit_lam is None or outcome.coupling_lam is None:
        return None
    assert problem.hexapod is not None
    u = outcome.trajectory.u_s
    pose = problem.pose(u)
    exact = dataclasses.replace(problem.relinearised(pose), start=None)
    assert exact.coupling is not None
    lam_c = np.asarray(outcome.coupling_lam, dtype=float)[:, : exact.coupling.m]
    cert = certify6(exact, u, outcome.limit_lam, lam_c)
    legs_at = [i for i, label in enumerate(exact.coupling.labels) if label.startswith("leg ")]
    lengths = problem.hexapod.leg_lengths(pose)
    lam = lam_c[:, legs_at]
    leg_compl = float(
        np.sum(
            np.maximum(lam, 0.0) * (problem.hexapod.l_max - lengths)
            + np.maximum(-lam, 0.0) * (lengths - problem.hexapod.l_min)
        )
    )
    cost = outcome.trajectory.cost
    return {
        "stationarity": cert.stationarity,
        "stationarity_rel": cert.stationarity_rel,
        "leg_complementarity": leg_compl,
        "complementarity": cert.complementarity,
        "complementarity_rel": cert.complementarity / max(1.0, abs(cost)),
        "excess_rel": cert.excess_rel,
    }


def _minimised(weight: PoseWeight | None) -> str:
    """What the last QP minimised, in words (``extras["qp_minimised"]``)."""
    if weight is None:
        return "J (the washout cost)"
    part = "its positive semidefinite part" if weight.convex else "exact, not convexified"
    return (
        "J + 1/2 sum_k (q_k - qbar_k)' W_k (q_k - qbar_k): the washout cost and the legs' curvature "
        f"sum_i lambda_i Hess l_i about the linearisation pose qbar ({part})"
    )


def _moved(
    problem: SixDofProblem, trial: SolveOutcome, pose: np.ndarray, radius: float
) -> tuple[float, float]:
    """A trial's step from ``pose`` [m] and its exact legs' worst excess [m] (``nan`` without an answer)."""
    if not _answered(trial) or problem.hexapod is None:
        return math.nan, math.nan
    t_pose = problem.pose(trial.trajectory.u_s)
    return _step(t_pose - pose, radius), exact_legs(problem.hexapod, t_pose).worst


def _answered(outcome: SolveOutcome) -> bool:
    """Whether a re-solve gave an answer to judge: a trajectory, and not ``infeasible`` or ``error``.

    (A backend that fails may still hand back a trajectory, its start's: fftcg's rest when it finds no
    strictly feasible start, which a region narrower than the current excess can cause.)
    """
    return outcome.trajectory is not None and outcome.status not in (Status.INFEASIBLE, Status.ERROR)


def _leg_multipliers(outcome: SolveOutcome, legs_at: list[int]) -> np.ndarray | None:
    """The legs' signed multipliers (N+1, 6) of a solve, or ``None`` without them."""
    if outcome.coupling_lam is None:
        return None
    return np.ascontiguousarray(np.asarray(outcome.coupling_lam, dtype=float)[:, legs_at])


def _times(outcome: SolveOutcome) -> list[float]:
    times = (outcome.build_time_s, outcome.setup_time_s, outcome.solve_time_s, outcome.compile_time_s)
    return [t if np.isfinite(t) else 0.0 for t in times]


def _step(change: np.ndarray, radius: float) -> float:
    """The largest pose change [m]: translations as they are, angles times the joint radius."""
    return float(np.max(_steps(change, radius), initial=0.0))


def _steps(change: np.ndarray, radius: float) -> np.ndarray:
    """Each sample's largest pose change (rows,) [m]: translations as they are, angles times the radius."""
    scale = np.array([1.0, 1.0, 1.0, radius, radius, radius])
    return np.max(np.abs(change) * scale, axis=1)


def _sample_excess(problem: SixDofProblem, pose: np.ndarray) -> np.ndarray:
    """Each sample's worst exact leg excess (rows,) [m], 0 where every leg is within its stroke.

    Its largest value is :func:`qpwash.workspace.exact_legs`'s ``worst``.
    """
    assert problem.hexapod is not None
    lengths = problem.hexapod.leg_lengths(pose)
    over = np.maximum(lengths - problem.hexapod.l_max, problem.hexapod.l_min - lengths)
    return np.maximum(np.max(over, axis=1), 0.0)


def _near(mask: np.ndarray, spread: int) -> np.ndarray:
    """``mask`` (rows,) widened by ``spread`` samples on each side (a sample is near if one within is set)."""
    return maximum_filter1d(mask.astype(np.uint8), 2 * spread + 1, mode="constant").astype(bool)


def _target(holds: bool, worst: float) -> float:
    """The exact excess [m] a trial's legs must not exceed to be accepted (beyond it: a region)."""
    return LEG_TOLERANCE_M if holds else max(LEG_TOLERANCE_M, ACCEPT * worst)


def _shrunk(delta: np.ndarray, failed: np.ndarray, steps: np.ndarray, spread: int) -> np.ndarray:
    """The region ``delta`` (rows,) after a trial whose exact legs failed on the samples ``failed``.

    There ``SHRINK`` times the smaller of its half width and the trial's largest step within
    ``spread`` samples (``steps``, (rows,) [m]); elsewhere as it was.
    """
    local = maximum_filter1d(steps, 2 * spread + 1, mode="nearest")
    return np.where(failed, SHRINK * np.minimum(delta, local), delta)
