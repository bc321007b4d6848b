"""LQR optimal washout (Sivan et al.; Telban & Cardullo), the paper's baseline (Cho et al., Sec. 2).

Signals (pitch/surge, small angles, SI units)
---------------------------------------------
* simulator input ``u_s = [theta_dot_s, a_s]`` [rad/s, m/s^2], simulator
  states ``x_d = [v_s, d_s, theta_s]`` with ``x_d' = A_d x_d + B_d u_s``;
* the real ride ``[omega_a, a_a]`` (pitch rate, *linear* surge acceleration)
  and its pitch angle ``theta_a``; the otolith feels the specific force
  ``f = a + g theta - R_sz theta_ddot`` (Eq. 4).

Both vestibular copies are the SCC (3 states) and the otolith of the a_x
channel (2 states) of :meth:`~qpwash.vestibular.VestibularModel.state_space`,
driven by ``[theta_dot, f~]`` with ``f~ = a + g theta``. The derivative term
``-R_sz theta_ddot`` is removed by the change of state
``x~_o = x_o + R_sz B_o theta_dot``, which gives

.. math::
    x_v' = A_v x_v + B_v [\\dot\\theta, \\tilde f]^T, \\quad
    \\hat y = C_v x_v + D_v [\\dot\\theta, \\tilde f]^T, \\quad
    B_v = \\begin{bmatrix} B_s & 0 \\\\ -R_{sz} A_o B_o & B_o \\end{bmatrix}, \\;
    D_v = \\begin{bmatrix} D_s & 0 \\\\ -R_{sz} C_o B_o & 0 \\end{bmatrix}.

Input-noise filter and the pitfall
----------------------------------
The ride is modelled as filtered white noise, ``x_n = [theta_a, omega_a, a_a]``
with ``theta_a = w_r / (s + omega_r)^2`` (rotational break frequency
``omega_r``; ``omega_a = theta_a'``) and ``a_a = w_t / (s + omega_t)``
(translational break frequency ``omega_t``). The aircraft copy is fed its
specific force ``f~_a = a_a + g theta_a`` computed from the noise states, so
it has no tilt integrator of its own: an integrator of ``omega_a`` (a random
walk ``theta_a``) would be an unstable mode that ``u_s`` cannot reach, and
the ARE would have no stabilising solution (the pitfall of
``shared/reference/vestibular_lqr.md``, Sec. 2.2). Unlike a first-order
filter on ``f~_a`` alone, this keeps the correlation between ``omega_a`` and
``f~_a`` that the real ride has.

With ``x_e = x_vs - x_va`` and ``x = [x_e, x_d, x_n]``:

.. math::
    x_e' = A_v x_e + B_v u_s + G_d x_d - B_v M x_n, \\qquad
    e = C_v x_e + D_v u_s - D_v M x_n,

``M = [[0, 1, 0], [g, 0, 1]]``, ``G_d = g [0; B_o]`` in the column of
``theta_s``. The cost ``E[e'Qe + x_d' R_d x_d + u_s' R u_s]`` has the cross
term ``N = C_1' Q D_1`` (the SCC is biproper), and

.. math::
    A^T P + P A - (P B + N) \\tilde R^{-1} (B^T P + N^T) + \\tilde Q = 0, \\qquad
    u_s = -K x = -K_1 x_e - K_2 x_d - K_3 x_n .

The washout filter
------------------
Setting ``x_n`` to the measured ride (``theta_a`` is integrated from
``omega_a`` inside the filter) gives ``u_s = W(s) [omega_a, a_a]^T``, realised
with state ``z = [x_e, x_d, theta_a]`` (:attr:`LQRDesign.filter`). Its
transfer matrix equals

.. math::
    W(s) = [I + K_1 \\Phi_v B_v + (K_1 \\Phi_v G_d + K_2) \\Phi_d B_d]^{-1}
           [K_1 \\Phi_v B_v M - K_3]\\, T_n(s), \\quad
    T_n(s) = \\begin{bmatrix} 1/s & 0 \\\\ 1 & 0 \\\\ 0 & 1 \\end{bmatrix},

with ``Phi_v = (sI - A_v)^-1``, ``Phi_d = (sI - A_d)^-1``. It is applied to
the held ride by its exact ZOH discretisation (:func:`~._lti.zoh_filter`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
import scipy.linalg as la
from numpy.typing import NDArray

from ..discretize import CHANNEL_STATES
from ..errors import InputError, QpwashError, ScenarioError
from ..problem import WashoutProblem, build_problem
from ..scenario import Scenario
from ..simulator import LIMIT_NAMES, SimulatorLimits
from ..trajectory import Trajectory, evaluate
from ..vestibular import GRAVITY, VestibularModel
from ._lti import zoh_filter
from .tables import table_overrides
from .tuning import TuningResult, tune_gain

__all__ = [
    "MAX_GAIN",
    "DesignError",
    "LQRDesign",
    "LQRParameters",
    "LQRWashout",
    "design_lqr",
    "lqr_parameters",
    "lqr_washout",
]

Matrix = NDArray[np.float64]

MAX_GAIN = 1e6
"""Largest tuning gain ``1/rho`` tried: the weights are never scaled below 1e-6."""


class DesignError(QpwashError, RuntimeError):
    """The Riccati equation has no stabilising solution for these weights."""


def _positive_vector(name: str, value: Any, n: int, *, strict: tuple[bool, ...]) -> tuple[float, ...]:
    try:
        if isinstance(value, (str, bytes)):
            raise TypeError
        vec = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{name!r} must be a sequence of {n} numbers, got {value!r}") from None
    if len(vec) != n or any(isinstance(v, bool) for v in value):
        raise InputError(f"{name!r} must have {n} numbers, got {value!r}")
    for i, (v, positive) in enumerate(zip(vec, strict, strict=True)):
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            bound = "> 0" if positive else ">= 0"
            raise InputError(f"{name!r}[{i}] must be finite and {bound}, got {v}")
    return vec


@dataclass(frozen=True)
class LQRParameters:
    """Weights, break frequencies and tuning options of the LQR washout.

    The published values of Telban & Cardullo and of Cho et al. could not be
    read; the defaults of :meth:`for_limits` are illustrative.

    Parameters
    ----------
    Q
        Weight on the sensation error ``[q_hat, a_hat]`` [1/(rad/s)^2, 1/(m/s^2)^2], >= 0.
    R
        Weight on ``u_s = [theta_dot, a_x]`` [1/(rad/s)^2, 1/(m/s^2)^2], > 0
        (the otolith is strictly proper, so ``R[1] > 0`` keeps ``R~`` invertible).
    R_d
        Weight on ``x_d = [v, d, theta]`` [1/(m/s)^2, 1/m^2, 1/rad^2], >= 0 with
        ``R_d[1] > 0`` (displacement is not seen by the vestibular error, so an
        unweighted ``d`` makes the ARE singular).
    omega_r
        Rotational break frequency of the input-noise filter [rad/s], > 0.
    omega_t
        Translational break frequency [rad/s], > 0.
    tolerance
        Largest accepted relative limit violation in the tuning [-], in [0, 1).
    scale_rtol
        Relative width at which the tuning bisection stops [-], in (0, 1].
    max_trials
        Trial budget of the tuning, >= 3.
    """

    Q: tuple[float, float]
    R: tuple[float, float]
    R_d: tuple[float, float, float]
    omega_r: float = 2.0
    omega_t: float = 0.5
    tolerance: float = 1e-9
    scale_rtol: float = 1e-3
    max_trials: int = 60

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _positive_vector("Q", self.Q, 2, strict=(False, False)))
        object.__setattr__(self, "R", _positive_vector("R", self.R, 2, strict=(True, True)))
        object.__setattr__(self, "R_d", _positive_vector("R_d", self.R_d, 3, strict=(False, True, False)))
        for f in fields(self):
            if f.name in ("Q", "R", "R_d"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"{f.name!r} must be a number, got {value!r}")
            if f.name == "max_trials":
                if not isinstance(value, int) or value < 3:
                    raise InputError(f"'max_trials' must be an integer >= 3, got {value!r}")
                continue
            ok = {
                "omega_r": 0 < value < math.inf,
                "omega_t": 0 < value < math.inf,
                "tolerance": 0 <= value < 1,
                "scale_rtol": 0 < value <= 1,
            }[f.name]
            if not ok:
                rng = {"tolerance": "in [0, 1)", "scale_rtol": "in (0, 1]"}.get(f.name, "finite and > 0")
                raise InputError(f"{f.name!r} must be {rng}, got {value}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def for_limits(cls, Q: Any, limits: SimulatorLimits, **overrides: Any) -> LQRParameters:
        """Limit-normalised (Bryson) defaults, then ``overrides``.

        ``R = [1/theta_dot_max^2, 1/a_max^2]`` and
        ``R_d = [1/v_max^2, 1/d_max^2, 1/theta_max^2]``; an infinite limit gives
        weight 0, which is rejected where a positive weight is required (give
        that weight explicitly). The tuning scales ``R`` and ``R_d`` together,
        so only their shape matters.
        """

        def inv2(x: float) -> float:
            return 0.0 if math.isinf(x) else 1.0 / x**2

        base: dict[str, Any] = {
            "Q": tuple(float(q) for q in Q),
            "R": (inv2(limits.theta_dot_max), inv2(limits.a_max)),
            "R_d": (inv2(limits.v_max), inv2(limits.d_max), inv2(limits.theta_max)),
        }
        base.update(overrides)
        return cls(**base)

    def scaled(self, rho: float) -> LQRParameters:
        """The same parameters with ``R`` and ``R_d`` multiplied by ``rho`` > 0."""
        R_d = (rho * self.R_d[0], rho * self.R_d[1], rho * self.R_d[2])
        return replace(self, R=(rho * self.R[0], rho * self.R[1]), R_d=R_d)

    def as_dict(self) -> dict[str, Any]:
        """Plain dictionary (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True, eq=False)
class LQRDesign:
    """The augmented system, the ARE solution and the washout filter of one weight set.

    Attributes
    ----------
    A, B, Qx, Rt, N
        Augmented system (11 states: 5 ``x_e``, 3 ``x_d``, 3 ``x_n``) and the
        cost ``x'Qx x + 2 x'N u + u'Rt u``.
    P, K
        Stabilising ARE solution and gain ``K = Rt^-1 (B'P + N')`` (2, 11).
    blocks
        ``A_v, B_v, C_v, D_v, G_d, A_d, B_d, M, A_n`` of the construction.
    filter
        ``(A_F, B_F, C_F, D_F)``: ``W(s)`` from ``[omega_a, a_a]`` to ``u_s``,
        state ``[x_e, x_d, theta_a]``.
    """

    A: Matrix
    B: Matrix
    Qx: Matrix
    Rt: Matrix
    N: Matrix
    P: Matrix
    K: Matrix
    blocks: dict[str, Matrix]
    filter: tuple[Matrix, Matrix, Matrix, Matrix]

    @property
    def gains(self) -> tuple[Matrix, Matrix, Matrix]:
        """``(K_1, K_2, K_3)`` acting on ``x_e``, ``x_d`` and ``x_n``."""
        return self.K[:, :5], self.K[:, 5:8], self.K[:, 8:]

    def closed_loop_poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of ``A - B K`` [1/s]."""
        return np.asarray(la.eigvals(self.A - self.B @ self.K))

    def are_residual(self) -> float:
        """Relative Frobenius norm of the ARE residual [-]."""
        PBN = self.P @ self.B + self.N
        res = self.A.T @ self.P + self.P @ self.A - PBN @ np.linalg.solve(self.Rt, PBN.T) + self.Qx
        scale = 2 * np.linalg.norm(self.A.T @ self.P) + np.linalg.norm(self.Qx)
        return float(np.linalg.norm(res) / scale)

    def frequency_response(self, s: complex) -> NDArray[np.complex128]:
        """``W(s) = C_F (sI - A_F)^-1 B_F + D_F`` from the realisation (2, 2)."""
        A_F, B_F, C_F, D_F = self.filter
        return np.asarray(C_F @ np.linalg.solve(s * np.eye(A_F.shape[0]) - A_F, B_F) + D_F)


def _blocks(
    vestibular: VestibularModel, head_offset: float, omega_r: float, omega_t: float, gravity: float = GRAVITY
) -> dict[str, Matrix]:
    A, B, C, D = vestibular.state_space(0.0)
    scc, oto = CHANNEL_STATES[(0, 0)], CHANNEL_STATES[(1, 1)]
    As, Bs, Cs, Ds = A[scc, scc], B[scc, 0:1], C[0:1, scc], D[0:1, 0:1]
    Ao, Bo, Co = A[oto, oto], B[oto, 1:2], C[1:2, oto]
    Rz = head_offset
    Av = la.block_diag(As, Ao)
    Bv = np.zeros((5, 2))
    Bv[:3, 0:1] = Bs
    Bv[3:, 0:1] = -Rz * Ao @ Bo
    Bv[3:, 1:2] = Bo
    Cv = la.block_diag(Cs, Co)
    Dv = np.array([[Ds[0, 0], 0.0], [-Rz * (Co @ Bo)[0, 0], 0.0]])
    Gd = np.zeros((5, 3))
    Gd[3:, 2:3] = gravity * Bo
    Ad = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    Bd = np.array([[0.0, 1.0], [0.0, 0.0], [1.0, 0.0]])
    M = np.array([[0.0, 1.0, 0.0], [gravity, 0.0, 1.0]])
    An = np.array([[0.0, 1.0, 0.0], [-(omega_r**2), -2.0 * omega_r, 0.0], [0.0, 0.0, -omega_t]])
    return {"A_v": Av, "B_v": Bv, "C_v": Cv, "D_v": Dv, "G_d": Gd, "A_d": Ad, "B_d": Bd, "M": M, "A_n": An}


def design_lqr(
    vestibular: VestibularModel, head_offset: float, params: LQRParameters, gravity: float = GRAVITY
) -> LQRDesign:
    """Build the augmented system, solve the ARE with the cross term and realise ``W(s)``.

    Parameters
    ----------
    vestibular
        Vestibular model (both copies).
    head_offset
        ``R_sz`` [m].
    params
        Weights and break frequencies (used as given: no tuning here).
    gravity
        Tilt-coordination gain ``g`` [m/s^2]; 0 for the yaw-heave pair of a
        six-DOF problem (:mod:`qpwash.sixdof`), which has no tilt.

    Raises
    ------
    DesignError
        If :func:`scipy.linalg.solve_continuous_are` finds no stabilising solution.
    """
    b = _blocks(vestibular, head_offset, params.omega_r, params.omega_t, gravity)
    Av, Bv, Cv, Dv, Gd, Ad, Bd, M, An = (
        b[k] for k in ("A_v", "B_v", "C_v", "D_v", "G_d", "A_d", "B_d", "M", "A_n")
    )
    BvM, DvM = Bv @ M, Dv @ M
    n = 11
    A = np.zeros((n, n))
    A[:5, :5], A[:5, 5:8], A[:5, 8:] = Av, Gd, -BvM
    A[5:8, 5:8] = Ad
    A[8:, 8:] = An
    B = np.vstack([Bv, Bd, np.zeros((3, 2))])
    C1 = np.hstack([Cv, np.zeros((2, 3)), -DvM])
    Q, R, Rd = np.diag(params.Q), np.diag(params.R), np.diag(params.R_d)
    Qx = C1.T @ Q @ C1
    Qx[5:8, 5:8] += Rd
    N = C1.T @ Q @ Dv
    Rt = Dv.T @ Q @ Dv + R
    try:
        P = la.solve_continuous_are(A, B, Qx, Rt, s=N)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(
            f"LQR: no stabilising ARE solution for R = {params.R}, R_d = {params.R_d}: {exc}"
        ) from None
    K = np.linalg.solve(Rt, B.T @ P + N.T)
    K1, K2, K3 = K[:, :5], K[:, 5:8], K[:, 8:]

    # Filter state z = [x_e, x_d, theta_a]; x_n = E z + F u with u = [omega_a, a_a].
    E = np.zeros((3, 9))
    E[0, 8] = 1.0
    F = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    Bs = np.vstack([Bv, Bd, np.zeros((1, 2))])  # where u_s enters
    Nz = np.vstack([-BvM, np.zeros((4, 3))])  # where x_n enters
    A0 = np.zeros((9, 9))
    A0[:5, :5], A0[:5, 5:8], A0[5:8, 5:8] = Av, Gd, Ad
    B0 = Nz @ F
    B0[8, 0] = 1.0  # theta_a' = omega_a
    Kz = np.hstack([K1, K2, np.zeros((2, 1))]) + K3 @ E
    A_F = A0 + Nz @ E - Bs @ Kz
    B_F = B0 - Bs @ K3 @ F
    C_F = -Kz
    D_F = -K3 @ F
    return LQRDesign(A=A, B=B, Qx=Qx, Rt=Rt, N=N, P=P, K=K, blocks=b, filter=(A_F, B_F, C_F, D_F))


@dataclass(frozen=True, eq=False)
class LQRWashout:
    """A tuned LQR washout and its judged trajectory.

    Attributes
    ----------
    parameters
        The parameters before tuning.
    weight_scale
        ``rho`` of the accepted design: weights ``rho R`` and ``rho R_d``.
    design
        The accepted design.
    tuning
        The search (``gain = 1/rho``).
    """

    parameters: LQRParameters
    weight_scale: float
    design: LQRDesign
    tuning: TuningResult

    @property
    def trajectory(self) -> Trajectory:
        """The trajectory of the accepted design, judged by :func:`~qpwash.trajectory.evaluate`."""
        return self.tuning.trajectory

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: parameters, tuning, design checks."""
        tuned = self.parameters.scaled(self.weight_scale)
        return {
            "parameters": self.parameters.as_dict(),
            "weight_scale": self.weight_scale,
            "R_tuned": list(tuned.R),
            "R_d_tuned": list(tuned.R_d),
            "tuning": self.tuning.as_dict(),
            "closed_loop_max_real": float(np.max(self.design.closed_loop_poles().real)),
            "are_residual": self.design.are_residual(),
        }


def lqr_parameters(scenario: Scenario | Any) -> LQRParameters:
    """The scenario's LQR parameters: its ``[lqr]`` table over the limit-normalised defaults.

    ``scenario`` is a :class:`~qpwash.scenario.Scenario` or a six-DOF one (whose
    ``[lqr]`` applies to each pair: give it with a pair's ``Q`` and limits).

    Raises
    ------
    ScenarioError
        For a bad ``[lqr]`` table: one line naming the scenario's file and the key.
    """
    overrides = table_overrides(scenario.baselines.get("lqr", {}), LQRParameters, "lqr", scenario.source)
    try:
        return LQRParameters.for_limits(overrides.pop("Q", scenario.Q), scenario.limits, **overrides)
    except InputError as exc:
        hint = ""
        if ("'R'" in str(exc) and "R" not in overrides) or ("'R_d'" in str(exc) and "R_d" not in overrides):
            hint = " (the default is 1/limit^2 and a limit is infinite: set it in [lqr])"
        raise ScenarioError(f"{scenario.source}: [lqr] {exc}{hint}") from None


def lqr_washout(
    scenario: Scenario,
    params: LQRParameters | None = None,
    *,
    problem: WashoutProblem | None = None,
    gravity: float = GRAVITY,
) -> LQRWashout:
    """Design the LQR washout, tune ``rho`` until every limit holds, filter the ride.

    Parameters
    ----------
    scenario
        The ride, vestibular model, limits and weights.
    params
        LQR parameters; by default those of the scenario's ``[lqr]`` table.
    problem
        The scenario's :class:`~qpwash.problem.WashoutProblem`, if already built.
    gravity
        Tilt-coordination gain (0: no tilt, the yaw-heave pair of six DOF).

    Notes
    -----
    The tuning (:func:`~.tuning.tune_gain` on ``g = 1/rho``, ``g <= MAX_GAIN``)
    watches all five limits; every trial is judged by
    :func:`~qpwash.trajectory.evaluate`, so ``J`` is the QP's cost.
    """
    if params is None:
        params = lqr_parameters(scenario)
    problem = problem if problem is not None else build_problem(scenario)
    vestibular, offset = scenario.vestibular, scenario.limits.head_offset
    designs: dict[float, LQRDesign] = {}

    def trial(gain: float) -> Trajectory:
        design = design_lqr(vestibular, offset, params.scaled(1.0 / gain), gravity)
        designs[gain] = design
        return evaluate(problem, zoh_filter(*design.filter, problem.u_a, problem.dt))

    tuning = tune_gain(
        trial,
        limits=LIMIT_NAMES,
        max_gain=MAX_GAIN,
        tolerance=params.tolerance,
        scale_rtol=params.scale_rtol,
        max_trials=params.max_trials,
    )
    return LQRWashout(params, 1.0 / tuning.gain, designs[tuning.gain], tuning)
