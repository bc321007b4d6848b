r"""The receding horizon's window of coupled pairs: hexapod legs and the cylinder, one joint solve.

Coupled workspace rows (:mod:`qpwash.workspace`) tie the pairs they read
within every sample, so at every control step those pairs are **one** window,
a :class:`~qpwash.sixdof.SixDofProblem` of just those pairs
(:meth:`~qpwash.sixdof.SixDofProblem.window`: each pair's start ``x0, p0``,
the terminal condition on each pair, the coupled rows at every sample and at
the state after the last input), solved by one backend call: ``fftcg`` and
``fftcg_stored`` on the operator form (one interior point over the coupled
pairs, :mod:`qpwash.solvers.ipm`), PIQP, Clarabel and OSQP on the lifted (or
condensed) form, which carry the rows after the pairs' (:mod:`qpwash.forms.stacked`).
Pairs no row reads stay separate 2-DOF windows (:mod:`qpwash.mpc`).

Legs, one linearisation per step
--------------------------------
The legs are linearised per sample about the plan the platform follows (the
last plan applied, or after a fallback or a deadline miss the plan before it,
shifted by the samples applied since and extended by zeros: the platform
stays where that plan left it; :meth:`CoupledWindow.followed_pose`), the pose the new plan
will be near; at the first step about the current pose held. This is one
Gauss-Newton step per control step, a real-time iteration. A refused plan is
not linearised about at the next step: the platform follows the previous
plan (the fallback), and rows linearised about the refused one could leave
it outside (on the first 60 s of c1722, H = 1 s, that cascaded from one
refused plan into 250 fallbacks). ``relinearise``
(:attr:`qpwash.mpc.MPCSettings.relinearise`) allows up to that many more
solves within a step: while a plan breaks the exact legs, the legs are
linearised about that plan and the window solved again (stops at the first
plan whose exact legs hold); a leg row at a sample where that linearisation
leaves the followed plan (the start) with less than half the slack of its own
linearisation is linearised about the followed plan instead
(:meth:`CoupledWindow._keep_hint_inside`), so the start stays inside.

Margins (tighten, never widen)
------------------------------
Every coupled row is tightened as the pairs' limits are
(:func:`qpwash.mpc.tightening`: the backend's tolerance, absolute, and the
rounding margin relative to the row's half width). The legs' rows are
tightened further by :data:`LEG_MARGIN_REL` of the stroke: the linearisation
error of leg ``i`` at a pose ``q`` near the linearisation pose ``q_0`` is at
most ``1/2 kappa_i |q - q_0|^2`` (``kappa_i`` the norm of the leg's Hessian,
:meth:`~qpwash.hexapod.HexapodGeometry.leg_hessian`), so the margin holds the
exact legs inside the stroke for every plan that moves no pose coordinate
more than ``sqrt(2 margin / kappa)`` from the shifted plan (:func:`leg_margin`
reports that step). A real-time iteration at 100 Hz moves the plan by much
less between steps; a plan that moves more is caught by the exact check.
Sample ``j`` of a window is tightened by :data:`RAMP_REL` ``j`` of each row's
width more (the window's tail is speculative), so that the previous plan
shifted, which met a tighter row one sample later, starts strictly inside.
For the in-house interior points (the operator form), which start strictly
inside, no row is tightened so far that the previous plan shifted (the hint)
leaves it: each cut is at most the hint's slack less
``min(slack / 2, g, HINT_KEEP_REL width)``, with ``g`` the ramp's step, so the
hint stays strictly inside every row, and a window has a start. (A cap at
half the hint's slack halved the cut at every step a row stayed active, down
to rounding: 304 fallbacks of 1001 for want of a start on the first 10 s of
c1722 at H = 1 s; one of ``g`` did the same at the window's last samples,
where the hint holds its last pose: ``results/mpc_hexapod/README.md``.) A
smaller margin where the cap binds is covered by the exact check. Every cut
is >= 0: a row is never widened.

The exact check
---------------
Every pose a plan would emit, from the state now to the state after its last
input, is recomputed from the pairs' exact platform states (the loop's
compensated sums) and checked against the *true* limits: each pair's box, the
exact leg lengths (:func:`qpwash.hexapod.exact_leg_report`) within the
stroke, and the cylinder's rows. A plan that breaks any is not applied: the
loop falls back to the previous plan, whose poses passed the same check, and
says why (``fallback_reasons``). The rows of the window's first sample read
the current pose, a constant that was emitted and checked already: they are
left out (``F = 0``), never widened.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .certificate import Certificate
from .forms import build_form
from .forms.stacked import stacked_form
from .hexapod import HexapodGeometry, exact_leg_report
from .sixdof import SixDofProblem, certify6
from .solvers import AccuracyProfile, Status
from .workspace import CouplingRows, coupling_rows, pose_of_pairs

__all__ = ["HINT_KEEP_REL", "LEG_MARGIN_REL", "RAMP_REL", "CoupledWindow", "StepAnswer", "leg_margin"]

FloatArray = NDArray[np.float64]

LEG_MARGIN_REL = 1e-4
"""The legs' rows of a window are tightened by this fraction of the stroke (module docstring)."""


RAMP_REL = 1e-6
"""Sample ``j`` of a window has its coupled rows tightened by ``j`` times this fraction of their width more.

The previous plan shifted is then strictly inside the next window's rows (its sample ``j + 1``
met a tighter row), so an interior point can start from it where a row was active (module
docstring): 1e-4 of a row's width at the end of a 1 s window at 100 Hz.
"""


HINT_KEEP_REL = 1e-8
"""The previous plan shifted is kept this fraction of a row's width inside it (at most half its slack).

Not the ramp's step: at the samples the shifted plan holds its last pose (zeros appended) the same
row met the same cut one step before, so a keep of the ramp's step took that much of the cut away
at every step (the whole c1722 ride at H = 1 s: from 63.5 s on, a leg row at the window's end was
cut down to 3e-12 m and every window after fell back, 13 547 in a row). 100 times the depth an
interior point starts from (:mod:`qpwash.solvers.ipm.start`).
"""


def leg_margin(hexapod: HexapodGeometry, pose: FloatArray | None = None) -> dict[str, float]:
    """The legs' margin [m] and the pose step [m] up to which it bounds the linearisation error.

    ``kappa`` is the largest norm of a leg's Hessian (:meth:`~qpwash.hexapod.HexapodGeometry.leg_hessian`,
    one leg weighted 1) at ``pose`` (default: neutral); the margin covers a step of
    ``sqrt(2 margin / kappa)`` in every pose coordinate together (angles in radians).
    """
    q = np.zeros(6) if pose is None else np.asarray(pose, dtype=float)
    kappa = 0.0
    for i in range(6):
        w = np.zeros(6)
        w[i] = 1.0
        kappa = max(kappa, float(np.linalg.norm(hexapod.leg_hessian(q, w), 2)))
    margin = LEG_MARGIN_REL * hexapod.stroke
    return {"margin_m": margin, "kappa": kappa, "step": math.sqrt(2.0 * margin / kappa)}


@dataclasses.dataclass
class StepAnswer:
    """What one coupled window gave at one step: a plan per pair (``None``: fall back) and why not.

    ``audit`` holds each solve's window, form, answer and inputs, for the certificate the loop computes
    after the step's clock (:meth:`CoupledWindow.certified`): what is emitted does not depend on it.
    """

    plans: list[FloatArray | None]
    reason: str
    solve_time_s: float
    iterations: int
    status: str
    warm_started: int
    solves: int
    audit: list[tuple[SixDofProblem, Any, Any, FloatArray]] = dataclasses.field(default_factory=list)


class CoupledWindow:
    """The pairs that coupled rows read, solved as one window at every step (module docstring).

    Parameters
    ----------
    problem
        The six-DOF problem (with its workspace: hexapod and/or cylinder).
    plants
        The loop's plants, one per active pair of ``problem`` (:class:`qpwash.mpc._Plant`:
        states, tightened window problem, plan, exact limit quantities).
    solve, kind, profile
        The backend's solve call, the form's kind (``operator``, ``lifted``, ``condensed``),
        the accuracy profile.
    margin
        ``(absolute, relative)`` tightening of every row (:func:`qpwash.mpc.tightening`).
    relinearise
        Re-linearisations allowed per step when a plan breaks the exact legs.
    warm_start
        Whether the backend takes the shifted plan as an initial point (``initvals``).
    pair_form
        Builds one pair's window form (the operator kind's O(n) window form of the in-house
        interior point, :meth:`qpwash.mpc_sessions.FftcgSession.form`: no FFT); built once per
        step, whatever the re-linearisations. ``None``: :func:`qpwash.forms.build_form`'s.
    """

    def __init__(
        self,
        problem: SixDofProblem,
        plants: list[Any],
        solve: Any,
        kind: str,
        profile: AccuracyProfile,
        margin: tuple[float, float],
        relinearise: int,
        *,
        warm_start: bool = False,
        pair_form: Any = None,
    ) -> None:
        assert problem.coupling is not None and problem.workspace is not None
        ws = problem.workspace
        self.pairs = problem.coupling.pairs
        self.index = [problem.pairs.index(p) for p in self.pairs]
        self.plants = [plants[i] for i in self.index]
        self.template = SixDofProblem(
            pairs=self.pairs,
            problems=tuple(p.window_problem for p in self.plants),
            u_a=problem.u_a,
            limits=problem.limits,
        )
        self.hexapod = ws.hexapod
        self.radius, self.sides = ws.cylinder_radius, ws.cylinder_sides
        self.cylinder = coupling_rows(None, cylinder_radius=self.radius, sides=self.sides)
        self.solve_call, self.kind, self.profile = solve, kind, profile
        self.margin, self.relinearise, self.warm_start = margin, int(relinearise), warm_start
        self.pair_form = pair_form
        self.interior = kind == "operator"  # the in-house interior points start strictly inside
        self.leg_margin_m = 0.0 if self.hexapod is None else LEG_MARGIN_REL * self.hexapod.stroke
        self.worst_plan_legs_m = 0.0  # the largest exact leg excess of a plan that was refused

    def reset(self) -> None:
        """Forget the plans solved so far (after the warm-up window): the loop starts afresh."""
        self.worst_plan_legs_m = 0.0

    # ------------------------------------------------------------------ rows
    def rows_about(self, pose0: FloatArray, hint: FloatArray | None = None) -> CouplingRows | None:
        """The window's coupled rows (rows, m, 6): legs linearised about ``pose0`` (rows, 6), tightened.

        ``hint``, the poses (rows, 6) of the previous plan shifted: no row is tightened by more
        than the hint's slack in it less ``min(slack / 2, g, HINT_KEEP_REL width)`` (``g`` the
        ramp's step), so the hint stays strictly inside every row it was strictly inside (module
        docstring). ``None`` for a window of one sample without a terminal condition (the ride's
        last): its only pose is the current one, so no row reads a variable.
        """
        if pose0.shape[0] < 2:
            return None
        c = coupling_rows(self.hexapod, pose0=pose0, cylinder_radius=self.radius, sides=self.sides)
        assert c is not None
        F, lo, hi = (np.array(a, dtype=float) for a in c.at(pose0.shape[0]))
        if hint is not None and self.hexapod is not None and not np.array_equal(pose0, hint):
            self._keep_hint_inside(F, lo, hi, c.labels, hint)
        absolute, relative = self.margin
        cut = absolute + relative * 0.5 * (hi - lo)
        legs = np.array([label.startswith("leg") for label in c.labels])
        cut[:, legs] += self.leg_margin_m
        gain = RAMP_REL * (hi - lo)  # how much tighter the same row was one sample later
        cut += np.arange(pose0.shape[0])[:, None] * gain
        cut_lo, cut_hi = cut, cut
        if hint is not None:
            values = np.einsum("nij,nj->ni", F, hint)
            below, above = values - lo, hi - values
            keep = np.minimum(gain, HINT_KEEP_REL * (hi - lo))
            cut_lo = np.minimum(cut, np.maximum(below - np.minimum(0.5 * below, keep), 0.0))
            cut_hi = np.minimum(cut, np.maximum(above - np.minimum(0.5 * above, keep), 0.0))
        lo, hi = lo + cut_lo, hi - cut_hi
        # The first sample's pose is the current one (emitted and checked): constant rows, left out.
        F[0], lo[0], hi[0] = 0.0, -1.0, 1.0
        return CouplingRows(F=F, lo=lo, hi=hi, labels=c.labels)

    def _keep_hint_inside(
        self, F: FloatArray, lo: FloatArray, hi: FloatArray, labels: tuple[str, ...], hint: FloatArray
    ) -> None:
        """Where the legs linearised about another pose pinch ``hint``, linearise them about it (in place).

        A leg's row at one sample may be linearised about any pose: about ``hint`` (the previous
        plan shifted, whose exact legs passed the check) it reads the hint's exact leg length, so
        the hint is inside it. Each leg row at each sample that leaves the hint less than half
        the slack its own linearisation does (outside it, about a plan refused) is replaced by the
        hint's; the others keep the given linearisation (module docstring).
        """
        legs = np.flatnonzero([label.startswith("leg") for label in labels])
        own = coupling_rows(self.hexapod, pose0=hint)
        assert own is not None
        F_h, lo_h, hi_h = (np.asarray(a) for a in own.at(hint.shape[0]))
        F_h, lo_h, hi_h = F_h[:, :6], lo_h[:, :6], hi_h[:, :6]  # the legs' rows come first
        v = np.einsum("nij,nj->ni", F[:, legs], hint)
        v_h = np.einsum("nij,nj->ni", F_h, hint)
        slack = np.minimum(v - lo[:, legs], hi[:, legs] - v)
        slack_h = np.minimum(v_h - lo_h, hi_h - v_h)
        swap = slack < 0.5 * slack_h
        if not np.any(swap):
            return
        k, i = np.nonzero(swap)
        F[k, legs[i]], lo[k, legs[i]], hi[k, legs[i]] = F_h[k, i], lo_h[k, i], hi_h[k, i]

    def pose_now(self) -> FloatArray:
        """The platform pose (6,) now, from the plants' exact states."""
        quantities = [np.concatenate([[0.0, 0.0], p.p])[None] for p in self.plants]
        return pose_of_pairs(self.pairs, quantities, 1)[0]

    def exact_pose(self, parts: list[FloatArray], k0: int) -> FloatArray:
        """The poses (rows, 6) that emitting ``parts`` (one plan per pair) from ``k0`` would produce."""
        quantities = [p.quantities(u, k0) for p, u in zip(self.plants, parts, strict=True)]
        return pose_of_pairs(self.pairs, quantities, quantities[0].shape[0])

    def breaks(self, pose: FloatArray) -> tuple[str, float]:
        """Why ``pose`` (rows, 6) breaks the exact legs or the cylinder (``""``: not), and the legs' worst."""
        legs = 0.0
        if self.hexapod is not None:
            legs = exact_leg_report(self.hexapod, pose).worst
            if legs > 0.0:
                return "the plan breaks the exact legs", legs
        if self.cylinder is not None and self.cylinder.excess_rel(pose) > 0.0:
            return "the plan leaves the cylinder", legs
        return "", legs

    def followed_pose(self, base: SixDofProblem, guess: FloatArray | None) -> FloatArray | None:
        """The poses (rows, 6) of the plan the platform follows, shifted here (``None``: the first step).

        ``guess`` is the plants' plans shifted (:meth:`qpwash.mpc._Plant.shifted`), joined: the
        last plan applied, or after a fallback or a deadline miss the plan before it, extended by
        zeros (the platform stays where it leaves it), started from the state now. The legs are
        linearised about it, and the in-house interior points start from it.
        """
        return None if guess is None else base.pose(guess)

    def window_at(self, k0: int, size: int, n: int, preview: str) -> SixDofProblem:
        """The window of samples ``k0 .. k0 + size - 1`` from the states now, without coupled rows yet."""
        u_a = self.template.u_a
        ride = u_a[k0 : k0 + size] if preview != "hold" else np.repeat(u_a[k0 : k0 + 1], size, axis=0)
        return self.template.window(
            np.ascontiguousarray(ride),
            x0=[p.x_e for p in self.plants],
            p0=[p.p for p in self.plants],
            terminal=k0 + size < n,
        )

    def prepare(self, prepare: Any, window: int, n: int, preview: str) -> float:
        """Compile what the first and the ride's last windows need (``backend.prepare``), before any clock."""
        seconds = 0.0
        for k0 in sorted({0, max(n - window, 0), n - 1}):
            base = self.window_at(k0, min(window, n - k0), n, preview)
            rows = self.rows_about(np.tile(self.pose_now(), (base.rows, 1)))
            seconds += prepare(build_form(dataclasses.replace(base, coupling=rows), self.kind))
        return seconds

    # ------------------------------------------------------------------ one step
    def step(self, k0: int, size: int, K: int, n: int, preview: str) -> StepAnswer:
        """Solve the window of samples ``k0 .. k0 + size - 1`` and check its plan."""
        base = self.window_at(k0, size, n, preview)
        shifted = [p.shifted(K, size) for p in self.plants]
        guess = None if any(s is None for s in shifted) else base.join(shifted)
        followed = self.followed_pose(base, guess)
        pose0 = np.tile(self.pose_now(), (base.rows, 1)) if followed is None else followed
        hint = followed if self.interior else None
        out = StepAnswer([None] * len(self.plants), "", 0.0, 0, str(Status.OPTIMAL), 0, 0)
        forms = None if self.pair_form is None else tuple(self.pair_form(p) for p in base.problems)
        for _ in range(1 + (self.relinearise if self.hexapod is not None else 0)):
            window = dataclasses.replace(base, coupling=self.rows_about(pose0, hint), start=guess)
            qp = (
                build_form(window, self.kind)
                if forms is None
                else stacked_form(window, self.kind, parts=forms)
            )
            start = qp.from_inputs(guess) if self.warm_start and guess is not None else None
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                result = (
                    self.solve_call(qp, self.profile, initvals=start)
                    if start is not None
                    else self.solve_call(qp, self.profile)
                )
            out.solves += 1
            out.warm_started += int(start is not None)
            out.solve_time_s += float(result.solve_time_s or (time.perf_counter() - t0))
            out.iterations += int(result.iterations or 0)
            if result.x is None:
                out.status, out.reason = str(result.status), f"no plan ({result.status})"
                return out
            if out.reason and result.status is not Status.OPTIMAL:
                return out  # a re-linearisation that did not solve: the plan before it broke the legs
            u6 = qp.to_inputs(result.x)
            out.audit.append((window, qp, result, u6))
            if result.status is not Status.OPTIMAL:
                out.status = str(result.status)
                out.reason = _reason(str(result.status), result.message)
                return out
            parts = window.split(u6)
            if any(p.excess(u, k0) > 0 for p, u in zip(self.plants, parts, strict=True)):
                out.status, out.reason = str(Status.INACCURATE), "the plan exceeds a limit"
                return out
            why, legs = self.breaks(self.exact_pose(parts, k0))
            if not why:
                out.plans, out.reason = list(parts), ""
                return out
            self.worst_plan_legs_m = max(self.worst_plan_legs_m, legs)
            out.status, out.reason = str(Status.INACCURATE), why
            pose0 = window.pose(u6)  # linearise about this plan, if another attempt is allowed
        return out

    def certified(self, answer: StepAnswer) -> tuple[int, float]:
        """A step's audit: its solves that ended ``optimal`` with a passing certificate, and the worst excess.

        Each window's own certificate (:func:`qpwash.sixdof.certify6`, with the coupled rows'
        multipliers), computed after the step's clock by the loop.
        """
        passed, worst = 0, 0.0
        for window, qp, result, u6 in answer.audit:
            lams = qp.limit_multipliers(result.y, result.z, result.z_box)
            cert: Certificate = certify6(window, u6, lams, qp.coupling_multipliers(result.z))
            passed += int(result.status is Status.OPTIMAL and cert.passes(self.profile.eps_abs))
            worst = max(worst, cert.excess_rel)
        return passed, worst


def _reason(status: str, message: str | None) -> str:
    """A fallback reason from a status and the backend's message: its last clause, without its iteration."""
    if not message:
        return status
    last = re.sub(r"^iteration \d+: ", "", message.split("; ")[-1].strip())
    return f"{status}: {last.split(':')[0].split(';')[0].split(' (')[0]}"  # no numbers: a vocabulary
