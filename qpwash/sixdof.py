"""Six degrees of freedom reduced to independent 2-DOF washout problems, and mapped back.

The six-DOF model (:mod:`qpwash.vestibular6`, :mod:`qpwash.simulator6`) has
no coupling between its planes, and with diagonal weights and per-DOF box
limits neither has the washout QP. It is therefore exactly the sum of three
2-DOF problems of :class:`~qpwash.problem.WashoutProblem`, one per *pair* of
inputs, each solved by every form, backend and certificate that already
exist:

=============  ======================  ===================================  ============
pair           inputs, :data:`INPUTS`  its 2-DOF problem                    quantities
=============  ======================  ===================================  ============
pitch-surge    ``theta_dot, a_x``      pitch canal, x otolith, head offset  theta, v_x, x
roll-sway      ``phi_dot, a_y``        roll canal, y otolith, mirrored:     phi, v_y, y
                                       inputs ``(-phi_dot, a_y)``
yaw-heave      ``psi_dot, a_z``        yaw canal, z otolith, no tilt        psi, v_z, z
                                       (``g = 0``) and no lever arm
=============  ======================  ===================================  ============

The roll-sway pair is the pitch-surge problem of its own canal and otolith on
the mirrored ride ``S u``, ``S = diag(-1, 1)``: ``f_y = a_y - g phi + R
phi_ddot`` is ``f_x = a_x + g theta - R theta_ddot`` with ``theta = -phi``
(exact, :mod:`qpwash.vestibular6`). Yaw and heave share one 2-DOF problem
whose otolith has no tilt input, so the yaw rate and the heave acceleration
are decoupled inside it; its angle ``theta`` is ``psi`` and its displacement
``d`` is ``z``.

Only the pairs that the ride moves become variables: a pair whose ride is zero
has the optimum ``u = 0`` (symmetric limits, zero cost), unless a coupling
limit (a hexapod workspace) ties it to the others. A problem whose only pair
is pitch-surge is the 2-DOF problem array for array.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .certificate import Certificate, _Terms, certificate_terms, combine, limit_quantities
from .discretize import discretize
from .hexapod import HexapodGeometry
from .pose_weight import PoseWeight
from .problem import WashoutProblem
from .scenario6 import Scenario6, Workspace6
from .simulator6 import Limits6
from .trajectory import Trajectory, evaluate
from .vestibular import GRAVITY
from .vestibular6 import INPUTS, SENSED
from .workspace import POSE_SOURCE, CouplingRows, coupling_rows, pose_of_pairs, stack_rows, trust_rows

__all__ = [
    "PAIRS",
    "PAIR_INPUTS",
    "PAIR_QUANTITIES",
    "SixDofProblem",
    "Trajectory6",
    "build_problem6",
    "certify6",
    "evaluate6",
]

FloatArray = NDArray[np.float64]

PAIRS = ("pitch-surge", "roll-sway", "yaw-heave")
"""The independent 2-DOF problems of a six-DOF problem, in this order."""

PAIR_INPUTS: dict[str, tuple[int, int]] = {"pitch-surge": (1, 3), "roll-sway": (0, 4), "yaw-heave": (2, 5)}
"""Indices into :data:`~qpwash.vestibular6.INPUTS` (and :data:`~qpwash.vestibular6.SENSED`) of each pair."""

PAIR_SIGNS: dict[str, tuple[float, float]] = {
    "pitch-surge": (1.0, 1.0),
    "roll-sway": (-1.0, 1.0),
    "yaw-heave": (1.0, 1.0),
}
"""The mirror ``S``: the pair's 2-DOF input is ``S`` times its six-DOF channels (and back)."""

PAIR_QUANTITIES: dict[str, tuple[str, ...]] = {
    "pitch-surge": ("theta_dot", "a_x", "theta", "v_x", "x"),
    "roll-sway": ("phi_dot", "a_y", "phi", "v_y", "y"),
    "yaw-heave": ("psi_dot", "a_z", "psi", "v_z", "z"),
}
"""The six-DOF names of each pair's five limited quantities (2-DOF ``theta_dot, a_x, theta, v, d``)."""

# Sign of each quantity in the pair's 2-DOF variables (the angle follows the rate).
_QUANTITY_SIGNS = {pair: (s[0], s[1], s[0], s[1], s[1]) for pair, s in PAIR_SIGNS.items()}

# Output columns per pair: the pitch-surge pair keeps the 2-DOF names of qpwash.trajectory.
_COLUMNS = {
    "pitch-surge": ("theta_dot", "a_x", "theta_s", "v_s", "d_s", "q_hat", "a_hat"),
    "roll-sway": ("phi_dot", "a_y", "phi_s", "v_y_s", "y_s", "p_hat", "f_y_hat"),
    "yaw-heave": ("psi_dot", "a_z", "psi_s", "v_z_s", "z_s", "r_hat", "f_z_hat"),
}


@dataclass(frozen=True, eq=False)
class SixDofProblem:
    """A six-DOF washout problem as independent 2-DOF problems (module docstring).

    Parameters
    ----------
    pairs
        The active pairs, in :data:`PAIRS` order.
    problems
        One 2-DOF problem per active pair (mirrored for roll-sway).
    u_a
        The real motion (N+1, 6) in :data:`~qpwash.vestibular6.INPUTS` order.
    limits
        The six-DOF limits the pairs' limits come from.
    coupling
        Coupled workspace rows on the pose (:mod:`qpwash.workspace`), or ``None``.
    workspace
        Where the coupling rows come from (hexapod, cylinder, how many
        sequential-QP re-linearisations a solve may make), or ``None``.
    start
        A six-DOF input (N+1, 6) an interior point may start from when the
        platform at rest is not strictly inside the coupled rows (the
        sequential QP's trust region excludes it); a hint, not a constraint:
        backends that start elsewhere ignore it.
    pose_weight
        A term ``1/2 sum_k (q_k - c_k)^T W_k (q_k - c_k)`` on the pose added to
        the QP's cost (:mod:`qpwash.pose_weight`: the legs' curvature of a
        sequential QP), or ``None``. It is the QP's, not the judged cost's:
        :func:`evaluate6` reports the washout ``J`` alone, :func:`certify6`
        judges the QP with it.
    """

    pairs: tuple[str, ...]
    problems: tuple[WashoutProblem, ...]
    u_a: FloatArray
    limits: Limits6
    coupling: CouplingRows | None = None
    workspace: Workspace6 | None = None
    start: FloatArray | None = None
    pose_weight: PoseWeight | None = None

    def __post_init__(self) -> None:
        if not self.pairs or len(self.pairs) != len(self.problems):
            raise ValueError("a six-DOF problem needs one 2-DOF problem per active pair, and at least one")
        for pair in self.pairs:
            if pair not in PAIRS:
                raise ValueError(f"unknown pair {pair!r}")
        if self.coupling is not None and not set(self.coupling.pairs) <= set(self.pairs):
            raise ValueError(f"the coupling rows read pairs {self.coupling.pairs}, not all active")
        n = {p.n for p in self.problems} | {self.u_a.shape[0]}
        if len(n) != 1:
            raise ValueError(f"the pairs' problems must have the ride's length, got {sorted(n)}")
        if self.start is not None and np.shape(self.start) != self.u_a.shape:
            shape = np.shape(self.start)
            raise ValueError(f"a start must have the ride's shape {self.u_a.shape}, got {shape}")
        if self.pose_weight is not None and self.pose_weight.n != self.u_a.shape[0]:
            raise ValueError(f"a pose weight must have {self.u_a.shape[0]} samples, got {self.pose_weight.n}")

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return self.problems[0].dt

    @property
    def N(self) -> int:
        """Index of the last sample."""
        return int(self.u_a.shape[0] - 1)

    @property
    def n(self) -> int:
        """Number of samples, N + 1."""
        return int(self.u_a.shape[0])

    @property
    def at_rest(self) -> bool:
        """Whether every pair starts at rest with no terminal condition."""
        return all(p.at_rest for p in self.problems)

    @property
    def terminal(self) -> bool:
        """Whether the pairs have a terminal condition (a receding-horizon window's)."""
        return self.problems[0].terminal

    @property
    def rows(self) -> int:
        """Samples with rows: N+1, or N+2 with a terminal condition (the state after the last input)."""
        return self.n + int(self.terminal)

    def window(
        self,
        u_a: FloatArray,
        *,
        x0: list[FloatArray | None] | None = None,
        p0: list[FloatArray | None] | None = None,
        terminal: bool = False,
        coupling: CouplingRows | None = None,
    ) -> SixDofProblem:
        """The same pairs, limits, weights and coupled rows over another ride, from another start.

        Each pair is the window of its 2-DOF problem (:meth:`~qpwash.problem.WashoutProblem.window`)
        from its vestibular error state ``x0[p]`` and platform state ``p0[p] = (theta, v, d)`` (in
        the pair's own, mirrored, variables), with the terminal condition on each pair. The coupled
        rows hold at every sample of the window and, with ``terminal``, at the state after its
        last input: ``coupling`` gives them for those samples (rows the same at every sample are
        reused when omitted). The window's problem is judged by :func:`certify6`.

        Parameters
        ----------
        u_a
            The six-DOF ride over the window (n, 6).
        x0, p0
            Per active pair, the start (``None``: at rest).
        terminal
            Whether each pair ends at rest in velocity with its angle and displacement (and the
            coupled rows) inside their limits.
        coupling
            The coupled rows for the window's samples; default: this problem's if they are the
            same at every sample.
        """
        u_a = np.asarray(u_a, dtype=float)
        if u_a.ndim != 2 or u_a.shape[1] != 6:
            raise ValueError(f"a six-DOF window's ride must have shape (n, 6), got {u_a.shape}")
        size = len(self.pairs)
        x0s = list(x0) if x0 is not None else [None] * size
        p0s = list(p0) if p0 is not None else [None] * size
        if len(x0s) != size or len(p0s) != size:
            raise ValueError(
                f"x0 and p0 need one entry per active pair ({size}), got {len(x0s)} and {len(p0s)}"
            )
        if coupling is None and self.coupling is not None:
            if self.coupling.F.ndim == 3:
                raise ValueError(
                    "per-sample coupled rows must be given for the window's samples (coupling=...)"
                )
            coupling = self.coupling
        rides = [u_a[:, list(PAIR_INPUTS[p])] * np.array(PAIR_SIGNS[p]) for p in self.pairs]
        problems = tuple(
            prob.window(np.ascontiguousarray(ride), x0=x, p0=q, terminal=terminal)
            for prob, ride, x, q in zip(self.problems, rides, x0s, p0s, strict=True)
        )
        return SixDofProblem(
            pairs=self.pairs,
            problems=problems,
            u_a=u_a,
            limits=self.limits,
            coupling=coupling,
            workspace=None,
        )

    @property
    def hexapod(self) -> HexapodGeometry | None:
        """The hexapod whose exact legs are checked after a solve, or ``None``."""
        return None if self.workspace is None else self.workspace.hexapod

    def relinearised(
        self, pose: FloatArray, trust: float | FloatArray | None = None, weight: PoseWeight | None = None
    ) -> SixDofProblem:
        """The problem with its legs linearised about ``pose`` (N+1, 6), one step of a sequential QP.

        ``trust`` [m], if given (one width, or one per sample of ``pose``), adds
        trust-region rows ``|q(k) - pose(k)| <= trust_k`` on every pose coordinate
        the legs read (angles: ``trust_k`` over the platform joint radius;
        :func:`qpwash.workspace.trust_rows`).
        ``weight`` is the QP's pose weight (the legs' curvature about ``pose``,
        :func:`qpwash.pose_weight.leg_curvature`); without it there is none.
        """
        ws = self.workspace
        if ws is None or ws.hexapod is None:
            raise ValueError("only a problem with a hexapod can be re-linearised")
        coupling = coupling_rows(
            ws.hexapod, pose0=pose, cylinder_radius=ws.cylinder_radius, sides=ws.cylinder_sides
        )
        assert coupling is not None  # a hexapod always gives rows
        if trust is not None:
            rows = trust_rows(pose, trust, ws.hexapod.platform_radius, coupling.read)
            coupling = stack_rows(coupling, rows, self.n)
        return dataclasses.replace(
            self,
            coupling=coupling,
            workspace=dataclasses.replace(ws, relinearise=ws.relinearise - 1),
            pose_weight=weight,
        )

    def pose(self, u: FloatArray) -> FloatArray:
        """The platform pose (:attr:`rows`, 6) of a six-DOF input, by the exact kinematics of each pair.

        A window's starts at its pairs' ``p0``; with a terminal condition its last row is the pose
        after the last input.
        """
        quantities = [limit_quantities(p, up) for p, up in zip(self.problems, self.split(u), strict=True)]
        return pose_of_pairs(self.pairs, quantities, self.rows)

    def split(self, u: FloatArray) -> list[FloatArray]:
        """The pairs' 2-DOF inputs (N+1, 2) of a six-DOF input (N+1, 6)."""
        u = np.asarray(u, dtype=float)
        if u.shape != self.u_a.shape:
            raise ValueError(f"u must have shape {self.u_a.shape}, got {u.shape}")
        return [u[:, list(PAIR_INPUTS[p])] * np.array(PAIR_SIGNS[p]) for p in self.pairs]

    def join(self, parts: list[FloatArray]) -> FloatArray:
        """The six-DOF input (N+1, 6) of the pairs' 2-DOF inputs (inactive channels 0)."""
        u = np.zeros(self.u_a.shape)
        for pair, part in zip(self.pairs, parts, strict=True):
            u[:, list(PAIR_INPUTS[pair])] = np.asarray(part, dtype=float) * np.array(PAIR_SIGNS[pair])
        return u


def pair_problem(scenario: Scenario6, pair: str) -> WashoutProblem:
    """The 2-DOF problem of one pair of a six-DOF scenario (module docstring)."""
    i, j = PAIR_INPUTS[pair]
    yaw_heave = pair == "yaw-heave"
    head = 0.0 if yaw_heave else scenario.limits.head_offset
    model = discretize(
        scenario.vestibular.plane_model(pair), scenario.dt, head, gravity=0.0 if yaw_heave else GRAVITY
    )
    u_a = scenario.ride.u[:, [i, j]] * np.array(PAIR_SIGNS[pair])
    u_a.setflags(write=False)
    return WashoutProblem(
        model=model,
        u_a=u_a,
        limits=scenario.limits.plane_limits(pair),
        Q=np.array([scenario.Q[i], scenario.Q[j]]),
        R=np.array([scenario.R[i], scenario.R[j]]),
    )


def active_pairs(scenario: Scenario6, coupling: CouplingRows | None = None) -> tuple[str, ...]:
    """The pairs whose ride channels are not all zero or that a coupling row reads (pitch-surge if none)."""
    u = scenario.ride.u
    used = set(coupling.pairs) if coupling is not None else set()
    active = tuple(p for p in PAIRS if p in used or np.any(u[:, list(PAIR_INPUTS[p])] != 0.0))
    return active or ("pitch-surge",)


def build_problem6(scenario: Scenario6) -> SixDofProblem:
    """Reduce a :class:`~qpwash.scenario6.Scenario6` to its active pairs' 2-DOF problems."""
    workspace = scenario.workspace
    coupling = coupling_rows(
        workspace.hexapod,
        cylinder_radius=workspace.cylinder_radius,
        sides=workspace.cylinder_sides,
    )
    pairs = active_pairs(scenario, coupling)
    return SixDofProblem(
        pairs=pairs,
        problems=tuple(pair_problem(scenario, p) for p in pairs),
        u_a=np.asarray(scenario.ride.u),
        limits=scenario.limits,
        coupling=coupling,
        workspace=workspace,
    )


def certify6(
    problem: SixDofProblem,
    u: FloatArray,
    lams: list[FloatArray | None] | None,
    coupling_lam: FloatArray | None = None,
) -> Certificate:
    """The yardstick (:mod:`qpwash.certificate`) of a six-DOF answer: one certificate for all pairs.

    Parameters
    ----------
    problem
        The six-DOF problem.
    u
        Six-DOF input (N+1, 6).
    lams
        Per active pair, the signed multipliers (N+1, 5) of its limit rows
        (its 2-DOF variables), or ``None`` without multipliers.
    coupling_lam
        Signed multipliers (rows, m) of the coupling rows (positive where the
        upper bound is active; ``rows`` is :attr:`SixDofProblem.rows`); required
        when the problem has coupling rows and ``lams`` is given.

    Coupling rows enter as in :mod:`qpwash.certificate`: their multipliers'
    share ``F^T lambda_c`` on the pose is added to the pairs' angle and
    displacement multipliers in the stationarity residual, their
    complementarity to the total, and their largest excess (relative to the
    half width of each row) to the excess. A pose weight
    (:attr:`SixDofProblem.pose_weight`) is part of the judged QP: its value
    is added to the cost and its gradient ``W_k (q_k - c_k)`` to the pose's
    share, so the certificate is that of the QP the backend solved (its
    ``cost`` is then ``J`` plus the term, not ``J``). A weight that is not
    convex (``PoseWeight.convex`` false) leaves no certified lower bound
    (weak duality needs a convex QP): the gap measure is then qpsolvers' gap.
    """
    parts = problem.split(u)
    coupling = problem.coupling
    weight = problem.pose_weight
    has = lams is not None and (coupling is None or coupling_lam is not None)
    pair_lams: list[FloatArray | None] = list(lams) if has and lams is not None else [None] * len(parts)
    extras: list[FloatArray | None] = [None] * len(parts)
    terms = []
    if coupling is not None or weight is not None:
        pose = problem.pose(u)
        compl = 0.0 if coupling is None else math.inf
        share = np.zeros((problem.rows, 6))  # a window's terminal row sample has no pose weight
        if weight is not None:
            share[: problem.n] = weight.gradient(pose[: problem.n])
        if has and coupling is not None and coupling_lam is not None:
            lam_c = np.asarray(coupling_lam, dtype=float)
            compl = coupling.complementarity(pose, lam_c)
            share += coupling.pose_adjoint(lam_c)
        if has:
            for j, (pair, column, sign) in enumerate(POSE_SOURCE):
                if pair in problem.pairs:
                    i = problem.pairs.index(pair)
                    previous = extras[i]
                    extra = np.zeros((problem.rows, 5)) if previous is None else previous
                    extra[:, column] += sign * share[:, j]
                    extras[i] = extra
        terms.append(
            _Terms(
                cost=0.0 if weight is None else weight.value(pose[: problem.n]),
                excess_rel=0.0 if coupling is None else coupling.excess_rel(pose),
                has_multipliers=has,
                finite=bool(has and math.isfinite(compl)),
                stationarity=0.0,
                complementarity=compl,
                r_dot_u=0.0,
                slack=0.0 if weight is None or weight.convex else math.inf,  # weak duality needs convexity
            )
        )
    for p, up, lam, share_p in zip(problem.problems, parts, pair_lams, extras, strict=True):
        terms.append(certificate_terms(p, up, lam, extra_adjoint=share_p))
    return combine(terms)


@dataclass(frozen=True, eq=False)
class Trajectory6:
    """A six-DOF trajectory: each active pair's :class:`~qpwash.trajectory.Trajectory`.

    ``cost`` is the sum, ``violation`` and ``relative_violation`` are keyed by
    the six-DOF quantity names (:data:`PAIR_QUANTITIES`) of the active pairs.
    """

    pairs: tuple[str, ...]
    parts: tuple[Trajectory, ...]
    u_s: FloatArray
    u_a: FloatArray
    cost: float
    violation: dict[str, float]
    relative_violation: dict[str, float]

    @property
    def t(self) -> FloatArray:
        """Sample times [s]."""
        return self.parts[0].t

    @property
    def max_violation_rel(self) -> float:
        """Largest relative violation over all limits."""
        return max(self.relative_violation.values())

    def part(self, pair: str) -> Trajectory | None:
        """The trajectory of one pair (``None`` if it is not active)."""
        return self.parts[self.pairs.index(pair)] if pair in self.pairs else None

    def columns(self) -> dict[str, FloatArray]:
        """Output CSV columns: the 2-DOF ones for pitch-surge, the same kinds for each other active pair.

        Every column is in six-DOF signs (the roll-sway pair mirrored back).
        The pitch-surge columns are always there (zeros when the pair is not active).
        """
        out: dict[str, FloatArray] = {"t": self.t}
        zeros = np.zeros(self.u_s.shape[0])
        for pair in PAIRS:
            traj = self.part(pair)
            if traj is None and pair != "pitch-surge":
                continue
            rate, acc, angle, v, d, sensed_rate, sensed_force = _COLUMNS[pair]
            s_rate = PAIR_SIGNS[pair][0]
            i, j = PAIR_INPUTS[pair]
            out[f"{rate}_a"], out[f"{acc}_a"] = self.u_a[:, i], self.u_a[:, j]
            out[f"{rate}_s"], out[f"{acc}_s"] = self.u_s[:, i], self.u_s[:, j]
            if traj is None:
                for name in (angle, v, d, f"{sensed_rate}_a", f"{sensed_force}_a"):
                    out[name] = zeros
                out[f"{sensed_rate}_s"] = out[f"{sensed_force}_s"] = zeros
                continue
            out[angle], out[v], out[d] = s_rate * traj.theta + 0.0, traj.v, traj.d  # + 0.0: no -0
            out[f"{sensed_rate}_a"], out[f"{sensed_force}_a"] = s_rate * traj.y_a[:, 0] + 0.0, traj.y_a[:, 1]
            out[f"{sensed_rate}_s"], out[f"{sensed_force}_s"] = s_rate * traj.y_s[:, 0] + 0.0, traj.y_s[:, 1]
        return out


def evaluate6(problem: SixDofProblem, u_s: FloatArray) -> Trajectory6:
    """Simulate a six-DOF input (N+1, 6) pair by pair and judge it (cost and violations)."""
    u_s = np.asarray(u_s, dtype=float)
    if not np.all(np.isfinite(u_s)):
        raise ValueError("u_s has non-finite entries")
    parts = tuple(evaluate(p, up) for p, up in zip(problem.problems, problem.split(u_s), strict=True))
    violation: dict[str, float] = {}
    relative: dict[str, float] = {}
    for pair, traj in zip(problem.pairs, parts, strict=True):
        for six, two in zip(PAIR_QUANTITIES[pair], ("theta_dot", "a_x", "theta", "v", "d"), strict=True):
            violation[six] = traj.violation[two]
            relative[six] = traj.relative_violation[two]
    return Trajectory6(
        pairs=problem.pairs,
        parts=parts,
        u_s=u_s,
        u_a=problem.u_a,
        cost=float(sum(t.cost for t in parts)),
        violation=violation,
        relative_violation=relative,
    )


def describe(problem: SixDofProblem) -> dict[str, Any]:
    """A JSON-ready description: the active pairs and their input channels."""
    return {
        "dof": 6,
        "pairs": list(problem.pairs),
        "inputs": [INPUTS[k] for p in problem.pairs for k in PAIR_INPUTS[p]],
        "sensed": [SENSED[k] for p in problem.pairs for k in PAIR_INPUTS[p]],
    }
