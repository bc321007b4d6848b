"""Classical washout (Conrad & Schmidt; Reid & Nahon structure), linearised for pitch/surge.

Three channels act on the real ride ``[omega_a, a_a]`` (pitch rate [rad/s],
linear surge acceleration [m/s^2]); small angles throughout:

* translational: a third-order high-pass of the linear acceleration,

  .. math:: a_{hp} = K_x \\frac{s^2}{s^2 + 2\\zeta_x\\omega_x s + \\omega_x^2}
            \\frac{s}{s + \\omega_b}\\, a_a

  (``omega_b = 0`` gives the second-order filter without return to zero);
* tilt coordination: a low-pass of the real specific force
  ``f = a_a + g theta_a - R_sz theta_ddot_a`` (Eq. 4), as a tilt command

  .. math:: \\theta_{cmd} = \\frac{K_\\theta}{g}
            \\frac{\\omega_{lp}^2}{s^2 + 2\\zeta_{lp}\\omega_{lp} s + \\omega_{lp}^2}
            \\Big(a_a + \\big(\\tfrac{g}{s} - R_{sz} s\\big)\\omega_a\\Big),

  followed by a rate limit ``|theta_dot_tc| <= tilt_rate_max``;
* rotational: a second-order high-pass of the pitch rate,

  .. math:: \\dot\\theta_{hp} = K_\\theta \\frac{s^2}{s^2 + 2\\zeta_\\theta\\omega_\\theta s
            + \\omega_\\theta^2}\\, \\omega_a .

The command is ``u_s = [theta_dot_hp + theta_dot_tc, a_hp]``. The linear
filters are applied to the held ride by their exact ZOH discretisation
(:func:`~._lti.zoh_filter`). The rate limiter tracks the next sample of the
(strictly proper, hence causal) tilt command,
``theta_dot_tc(k) = clip((theta_cmd(k+1) - theta_tc(k)) / dt, +-tilt_rate_max)``,
so ``theta_tc = theta_cmd`` whenever the limit is not active.

Tuning
------
The translational channel moves only ``a_x, v, d`` and the rotational and tilt
channels only ``theta_dot, theta``, so each group gets its own gain scale
``kappa`` in ``(0, 1]`` found by :func:`~.tuning.tune_gain` (``max_gain = 1``:
the filter never amplifies beyond ``K_x``, ``K_theta``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from ..errors import InputError, ScenarioError
from ..problem import WashoutProblem, build_problem
from ..scenario import Scenario
from ..trajectory import Trajectory, evaluate
from ..vestibular import GRAVITY
from ._lti import zoh_filter
from .tables import table_overrides
from .tuning import TuningResult, tune_gain

__all__ = [
    "ROTATIONAL_LIMITS",
    "TRANSLATIONAL_LIMITS",
    "ClassicalParameters",
    "ClassicalWashout",
    "classical_parameters",
    "classical_washout",
]

Array = NDArray[np.float64]

TRANSLATIONAL_LIMITS = ("a_x", "v", "d")
"""Limits moved by the translational channel."""
ROTATIONAL_LIMITS = ("theta_dot", "theta")
"""Limits moved by the rotational and tilt channels."""


@dataclass(frozen=True)
class ClassicalParameters:
    """Filter parameters of the classical washout, SI units.

    Defaults are illustrative, inside the ranges of published implementations
    (translation and tilt as in the shoarai/GGGGYZ washout, 2.5 rad/s and
    5 rad/s with zeta = 1; a 3 deg/s tilt rate; rotation at the low end of
    0.5-1 rad/s); Reid & Nahon's own values could not be read.

    Parameters
    ----------
    K_x
        Translational gain before tuning [-], > 0.
    omega_x, zeta_x
        Translational high-pass natural frequency [rad/s] > 0 and damping [-] > 0.
    omega_b
        Return-to-zero break frequency [rad/s], >= 0.
    omega_lp, zeta_lp
        Tilt-coordination low-pass frequency [rad/s] > 0 and damping [-] > 0.
    tilt_rate_max
        Tilt-rate limit [rad/s], > 0 (``inf`` for none).
    K_theta
        Rotational and tilt gain before tuning [-], > 0.
    omega_theta, zeta_theta
        Rotational high-pass frequency [rad/s] > 0 and damping [-] > 0.
    tolerance, scale_rtol, max_trials
        Tuning options, as for :class:`~.lqr.LQRParameters`.
    """

    K_x: float = 1.0
    omega_x: float = 2.5
    zeta_x: float = 1.0
    omega_b: float = 0.5
    omega_lp: float = 5.0
    zeta_lp: float = 1.0
    tilt_rate_max: float = math.radians(3.0)
    K_theta: float = 1.0
    omega_theta: float = 0.5
    zeta_theta: float = 1.0
    tolerance: float = 1e-9
    scale_rtol: float = 1e-3
    max_trials: int = 60

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"{f.name!r} must be a number, got {value!r}")
            if f.name == "max_trials":
                if not isinstance(value, int) or value < 3:
                    raise InputError(f"'max_trials' must be an integer >= 3, got {value!r}")
                continue
            if math.isnan(value):
                raise InputError(f"{f.name!r} must not be NaN")
            if f.name == "tolerance":
                ok, rng = 0 <= value < 1, "in [0, 1)"
            elif f.name == "scale_rtol":
                ok, rng = 0 < value <= 1, "in (0, 1]"
            elif f.name == "omega_b":
                ok, rng = 0 <= value < math.inf, "finite and >= 0"
            elif f.name == "tilt_rate_max":
                ok, rng = value > 0, "> 0 (inf for no limit)"
            else:
                ok, rng = 0 < value < math.inf, "finite and > 0"
            if not ok:
                raise InputError(f"{f.name!r} must be {rng}, got {value}")
            object.__setattr__(self, f.name, float(value))

    def as_dict(self) -> dict[str, Any]:
        """Plain dictionary."""
        return asdict(self)


def _siso(num: ArrayLike, den: ArrayLike, u: Array, dt: float) -> Array:
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")  # a zero lead (R_sz = 0) would warn
    A, B, C, D = signal.tf2ss(num, den)
    return zoh_filter(A, B, C, D, u[:, None], dt)[:, 0]


def _channels(
    problem: WashoutProblem, p: ClassicalParameters, head_offset: float, gravity: float = GRAVITY
) -> dict[str, Array]:
    """Unit-gain channel outputs; the tilt command has one extra sample (k = N+1).

    With ``gravity = 0`` (the yaw-heave pair of six DOF) there is no tilt
    coordination: the tilt command is zero.
    """
    dt = problem.dt
    omega, acc = problem.u_a[:, 0], problem.u_a[:, 1]
    hp2 = [1.0, 2 * p.zeta_x * p.omega_x, p.omega_x**2]
    if p.omega_b > 0:
        a_hp = _siso([1.0, 0.0, 0.0, 0.0], np.polymul(hp2, [1.0, p.omega_b]), acc, dt)
    else:
        a_hp = _siso([1.0, 0.0, 0.0], hp2, acc, dt)
    lp = [1.0, 2 * p.zeta_lp * p.omega_lp, p.omega_lp**2]
    w2 = p.omega_lp**2
    # One padded sample: the low-pass is strictly proper, so y(N+1) needs u up to N only.
    pad = np.append(omega, 0.0), np.append(acc, 0.0)
    if gravity:
        f_lp = np.add(
            _siso([w2], lp, pad[1], dt),
            _siso([-head_offset * w2, 0.0, gravity * w2], np.polymul(lp, [1.0, 0.0]), pad[0], dt),
        )
        theta_cmd = f_lp / gravity
    else:
        theta_cmd = np.zeros(pad[0].size)
    th_hp = _siso([1.0, 0.0, 0.0], [1.0, 2 * p.zeta_theta * p.omega_theta, p.omega_theta**2], omega, dt)
    return {"a_hp": a_hp, "theta_cmd": theta_cmd, "theta_dot_hp": th_hp}


def _rate_limited(command: Array, rate: float, dt: float) -> Array:
    """Rates ``theta_dot(k)``, k = 0..N, that track ``command(k+1)`` from rest."""
    out = np.empty(command.size - 1)
    theta = 0.0
    for k in range(out.size):
        r = min(max((command[k + 1] - theta) / dt, -rate), rate)
        out[k] = r
        theta += r * dt
    return out


@dataclass(frozen=True, eq=False)
class ClassicalWashout:
    """A tuned classical washout and its judged trajectory.

    Attributes
    ----------
    parameters
        Parameters before tuning.
    kappa_x, kappa_theta
        Accepted gain scales of the translational and of the rotational/tilt channels.
    tuning_x, tuning_theta
        The two searches.
    trajectory
        The combined command judged by :func:`~qpwash.trajectory.evaluate`.
    """

    parameters: ClassicalParameters
    kappa_x: float
    kappa_theta: float
    tuning_x: TuningResult
    tuning_theta: TuningResult
    trajectory: Trajectory

    @property
    def trials(self) -> int:
        """Filter evaluations of both searches."""
        return self.tuning_x.trials + self.tuning_theta.trials

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "parameters": self.parameters.as_dict(),
            "kappa_x": self.kappa_x,
            "kappa_theta": self.kappa_theta,
            "trials": self.trials,
            "tuning_x": self.tuning_x.as_dict(),
            "tuning_theta": self.tuning_theta.as_dict(),
        }


def classical_parameters(scenario: Scenario | Any) -> ClassicalParameters:
    """The scenario's classical-washout parameters: its ``[classical]`` table over the defaults.

    Raises
    ------
    ScenarioError
        For a bad ``[classical]`` table: one line naming the scenario's file and the key.
    """
    table = scenario.baselines.get("classical", {})
    overrides = table_overrides(table, ClassicalParameters, "classical", scenario.source)
    try:
        return ClassicalParameters(**overrides)
    except InputError as exc:
        raise ScenarioError(f"{scenario.source}: [classical] {exc}") from None


def classical_washout(
    scenario: Scenario,
    params: ClassicalParameters | None = None,
    *,
    problem: WashoutProblem | None = None,
    gravity: float = GRAVITY,
) -> ClassicalWashout:
    """Filter the ride with the classical washout, each channel group tuned to its limits.

    Parameters
    ----------
    scenario
        The ride, limits and head offset.
    params
        Filter parameters; by default those of the scenario's ``[classical]`` table.
    problem
        The scenario's :class:`~qpwash.problem.WashoutProblem`, if already built.
    gravity
        Tilt-coordination gain (0: no tilt coordination, the yaw-heave pair of six DOF).
    """
    if params is None:
        params = classical_parameters(scenario)
    problem = problem if problem is not None else build_problem(scenario)
    ch = _channels(problem, params, scenario.limits.head_offset, gravity)
    dt = problem.dt
    zeros = np.zeros(problem.n)

    def command(kx: float, kt: float) -> Array:
        gain_t = kt * params.K_theta
        rate = _rate_limited(gain_t * ch["theta_cmd"], params.tilt_rate_max, dt)
        return np.column_stack([gain_t * ch["theta_dot_hp"] + rate, kx * params.K_x * ch["a_hp"]])

    def search(trial: Callable[[float], Trajectory], limits: tuple[str, ...]) -> TuningResult:
        return tune_gain(
            trial,
            limits=limits,
            max_gain=1.0,
            tolerance=params.tolerance,
            scale_rtol=params.scale_rtol,
            max_trials=params.max_trials,
        )

    tx = search(
        lambda k: evaluate(problem, np.column_stack([zeros, k * params.K_x * ch["a_hp"]])),
        TRANSLATIONAL_LIMITS,
    )
    tt = search(lambda k: evaluate(problem, command(0.0, k)), ROTATIONAL_LIMITS)
    traj = evaluate(problem, command(tx.gain, tt.gain))
    return ClassicalWashout(params, tx.gain, tt.gain, tx, tt, traj)
