"""Motion-simulator limits (Cho et al., Eq. 11) and the platform kinematics.

The platform starts at rest, ``theta(0) = v(0) = d(0) = 0``, and its input
``u_s(k) = [theta_dot(k), a_x(k)]`` is held constant over each sample period
``dt`` (zero-order hold). The recursions under Eq. 14 are then exact:

.. math::
    \\theta(k+1) = \\theta(k) + \\dot\\theta(k)\\,dt, \\qquad
    v(k+1) = v(k) + a_x(k)\\,dt, \\qquad
    d(k+1) = d(k) + v(k)\\,dt + \\tfrac12 a_x(k)\\,dt^2 .

Limits apply to the samples ``k = 0..N``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .errors import ModelError

__all__ = [
    "LIMIT_NAMES",
    "SIMULATOR_PRESETS",
    "SimulatorLimits",
    "integrate_from",
    "platform_states",
    "simulator_preset",
]

LIMIT_NAMES = ("theta_dot", "a_x", "theta", "v", "d")
"""Names of the limited quantities, in the order used throughout qpwash."""


@dataclass(frozen=True)
class SimulatorLimits:
    """Symmetric limits of a pitch/surge motion platform, in SI units.

    Parameters
    ----------
    theta_dot_max
        Maximum pitch rate [rad/s], > 0 (``inf`` for none).
    a_max
        Maximum surge acceleration [m/s^2], > 0.
    theta_max
        Maximum pitch angle [rad], > 0.
    v_max
        Maximum surge velocity [m/s], > 0.
    d_max
        Maximum surge displacement [m], > 0.
    head_offset
        Height ``R_sz`` of the rider's head above the centre of rotation [m];
        it enters the otolith input through ``-R_sz * theta_ddot``.
    """

    theta_dot_max: float
    a_max: float
    theta_max: float
    v_max: float
    d_max: float
    head_offset: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ModelError(f"simulator parameter {f.name!r} must be a number, got {value!r}")
            if math.isnan(value):
                raise ModelError(f"simulator parameter {f.name!r} must not be NaN")
            if f.name == "head_offset":
                if not math.isfinite(value):
                    raise ModelError(f"simulator parameter 'head_offset' must be finite, got {value}")
            elif not value > 0:
                raise ModelError(
                    f"simulator limit {f.name!r} must be > 0 (use inf for no limit), got {value}"
                )
            object.__setattr__(self, f.name, float(value))

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a plain dictionary."""
        return asdict(self)

    def tightened(self, margin: float, rel: float = 0.0) -> SimulatorLimits:
        """The limits less ``margin`` (absolute) and ``rel`` of themselves, each by at most 1e-3 of itself.

        Infinite limits stay infinite. A receding horizon solves its windows
        within these, so that what it emits is within the true limits exactly
        although a backend's answer may exceed a window's limit by its tolerance
        and the loop recomputes the states by other sums (:mod:`qpwash.mpc`).
        """
        if not (margin >= 0 and math.isfinite(margin) and 0 <= rel < 1e-3):
            raise ModelError(f"margin must be finite and >= 0 and rel in [0, 1e-3), got {margin}, {rel}")
        values = {}
        for f in fields(self):
            limit = getattr(self, f.name)
            if f.name != "head_offset" and math.isfinite(limit):
                values[f.name] = limit - min(margin + rel * limit, 1e-3 * limit)
        return replace(self, **values)

    def limit(self, name: str) -> float:
        """Return the limit of quantity ``name`` (one of :data:`LIMIT_NAMES`)."""
        return {
            "theta_dot": self.theta_dot_max,
            "a_x": self.a_max,
            "theta": self.theta_max,
            "v": self.v_max,
            "d": self.d_max,
        }[name]


SIMULATOR_PRESETS: dict[str, SimulatorLimits] = {
    # Eclipse-II working sample (Cho et al., Sec. 4.2); the paper gives no head offset.
    "eclipse-ii": SimulatorLimits(
        theta_dot_max=2.0,
        a_max=0.98,
        theta_max=math.inf,
        v_max=0.2,
        d_max=0.0372,
        head_offset=0.0,
    ),
}
"""Named simulator limit sets."""


def simulator_preset(name: str) -> SimulatorLimits:
    """Return the preset ``name``, or raise :class:`ModelError` naming the choices."""
    try:
        return SIMULATOR_PRESETS[name]
    except KeyError:
        from ._util import did_you_mean

        raise ModelError(
            f"unknown simulator preset {name!r}{did_you_mean(name, SIMULATOR_PRESETS)}"
        ) from None


def platform_states(
    u: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Integrate the platform kinematics from rest.

    Parameters
    ----------
    u
        Platform input, shape (N+1, 2): columns ``theta_dot`` [rad/s], ``a_x`` [m/s^2].
    dt
        Sample period [s].

    Returns
    -------
    theta, v, d
        Pitch angle [rad], velocity [m/s] and displacement [m] at ``k = 0..N``.
    """
    u = np.ascontiguousarray(u, dtype=float)
    theta = np.empty(len(u))
    v = np.empty(len(u))
    d = np.empty(len(u))
    _integrate(u, float(dt), theta, v, d)
    return theta, v, d


@njit(cache=True)
def _integrate(u, dt, theta, v, d):  # pragma: no cover - compiled
    """Compensated (Neumaier) running sums of the kinematics from rest (:func:`integrate_from`)."""
    sums = np.zeros(3)
    comp = np.zeros(3)
    integrate_from(u, dt, sums, comp, theta, v, d)


@njit(cache=True)
def integrate_from(u, dt, sums, comp, theta, v, d):  # pragma: no cover - compiled
    """The kinematics over the inputs ``u`` from the running sums ``(sums, comp)``, updated in place.

    ``theta[k], v[k], d[k]`` are the states at the sample of ``u[k]`` (before it
    acts); after the call ``sums + comp`` hold the sums after the last input, so
    the next block goes on from there bit for bit as one call over both blocks
    would (a receding horizon carries them: :mod:`qpwash.mpc`). The sums are
    compensated (Neumaier): ``d`` is a double sum, whose plain rounding reaches
    1e-7 of the displacement limit over N = 1e7 samples. ``theta = sums[0] dt``,
    ``v = sums[1] dt`` and ``d = sums[2]`` (each with its compensation).
    """
    for k in range(u.shape[0]):
        theta[k] = (sums[0] + comp[0]) * dt
        v[k] = (sums[1] + comp[1]) * dt
        d[k] = sums[2] + comp[2]
        incr = (v[k] * dt + 0.5 * u[k, 1] * dt * dt, u[k, 0], u[k, 1])
        for i, x in ((2, incr[0]), (0, incr[1]), (1, incr[2])):
            t = sums[i] + x
            if abs(sums[i]) >= abs(x):
                comp[i] += (sums[i] - t) + x
            else:
                comp[i] += (x - t) + sums[i]
            sums[i] = t
