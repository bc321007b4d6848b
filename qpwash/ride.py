"""The real motion ``u_a``: builtin rides, seeded random rides and CSV files.

A :class:`Ride` holds the pitch rate [rad/s] and the surge acceleration
[m/s^2] sampled at ``t_k = k dt``, ``k = 0..N``. A :class:`Ride6` holds the
six channels of a six-DOF ride (:data:`RIDE6_CHANNELS`: the roll, pitch and
yaw rates, then the surge, sway and heave accelerations).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import RideError

__all__ = [
    "BUILTIN_RIDES",
    "RIDE6_ALIASES",
    "RIDE6_CHANNELS",
    "Ride",
    "Ride6",
    "builtin_ride",
    "n_samples",
    "random_attitude_ride",
    "random_ride",
    "random_ride6",
    "ride6_from_csv",
    "ride_from_csv",
]

MIN_SAMPLES = 3
"""Smallest accepted ride: N >= 2, i.e. three samples."""


def _first_samples(N: int, dt: float, duration: float) -> int:
    """How many samples the first ``duration`` seconds of a ride of ``N + 1`` samples hold (``N' + 1``)."""
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration):
        raise RideError(f"duration must be a finite number of seconds, got {duration!r}")
    n = round(duration / dt)
    if n < MIN_SAMPLES - 1:
        raise RideError(f"duration {duration:g} s is shorter than {MIN_SAMPLES - 1} samples of {dt:g} s")
    if n > N:
        raise RideError(f"duration {duration:g} s is longer than the ride ({N * dt:g} s, N = {N})")
    return n + 1


@dataclass(frozen=True, eq=False)
class Ride:
    """A sampled ride ``u_a``.

    Parameters
    ----------
    dt
        Sample period [s], finite and > 0.
    theta_dot
        Pitch rate at ``t_k = k dt`` [rad/s], shape (N+1,).
    a_x
        Surge (linear) acceleration at ``t_k`` [m/s^2], shape (N+1,).
    name
        Label used in reports.
    """

    dt: float
    theta_dot: NDArray[np.float64]
    a_x: NDArray[np.float64]
    name: str = "ride"
    _u: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise RideError(f"dt must be finite and > 0, got {self.dt!r}")
        thd = np.asarray(self.theta_dot, dtype=float)
        acc = np.asarray(self.a_x, dtype=float)
        if thd.ndim != 1 or acc.ndim != 1 or thd.shape != acc.shape:
            raise RideError(
                f"theta_dot and a_x must be 1-D of equal length, got shapes {thd.shape} and {acc.shape}"
            )
        if thd.size < MIN_SAMPLES:
            raise RideError(f"a ride needs at least {MIN_SAMPLES} samples (N >= 2), got {thd.size}")
        for label, arr in (("theta_dot", thd), ("a_x", acc)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise RideError(f"{label} has a non-finite sample at k = {bad[0]} ({arr[bad[0]]})")
        # One (N+1, 2) array holds the ride; the channels are read-only views of it.
        u = np.column_stack([thd, acc])
        u.setflags(write=False)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "theta_dot", u[:, 0])
        object.__setattr__(self, "a_x", u[:, 1])
        object.__setattr__(self, "_u", u)

    @property
    def N(self) -> int:
        """Index of the last sample (the ride has ``N + 1`` samples)."""
        return int(self.theta_dot.size - 1)

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``k dt`` [s]."""
        return np.arange(self.N + 1, dtype=np.float64) * self.dt

    @property
    def u(self) -> NDArray[np.float64]:
        """Input as a read-only (N+1, 2) array with columns ``theta_dot``, ``a_x`` (not a copy)."""
        return self._u

    def first(self, duration: float) -> Ride:
        """The first ``duration`` seconds of the ride: ``N' = round(duration / dt)``, at most ``N``.

        Raises
        ------
        RideError
            If ``duration`` is not finite, under two samples or longer than the ride.
        """
        n = _first_samples(self.N, self.dt, duration)
        return Ride(self.dt, self.theta_dot[:n], self.a_x[:n], name=self.name)


RIDE6_CHANNELS = ("phi_dot", "theta_dot", "psi_dot", "a_x", "a_y", "a_z")
"""Channels of a six-DOF ride, in :data:`qpwash.vestibular6.INPUTS` order (rad/s, m/s^2)."""

RIDE6_ALIASES = {"p": "phi_dot", "q": "theta_dot", "r": "psi_dot"}
"""Accepted CSV names of the body rates (small angles: body rates are the Euler-angle rates)."""


@dataclass(frozen=True, eq=False)
class Ride6:
    """A sampled six-DOF ride ``u_a``.

    Parameters
    ----------
    dt
        Sample period [s], finite and > 0.
    u
        Shape (N+1, 6), columns :data:`RIDE6_CHANNELS` at ``t_k = k dt``.
    name
        Label used in reports.
    """

    dt: float
    u: NDArray[np.float64]
    name: str = "ride"

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise RideError(f"dt must be finite and > 0, got {self.dt!r}")
        u = np.array(self.u, dtype=float)
        if u.ndim != 2 or u.shape[1] != len(RIDE6_CHANNELS):
            raise RideError(f"a six-DOF ride has shape (N+1, 6), got {u.shape}")
        if u.shape[0] < MIN_SAMPLES:
            raise RideError(f"a ride needs at least {MIN_SAMPLES} samples (N >= 2), got {u.shape[0]}")
        bad = np.argwhere(~np.isfinite(u))
        if bad.size:
            k, j = bad[0]
            raise RideError(f"{RIDE6_CHANNELS[j]} has a non-finite sample at k = {k} ({u[k, j]})")
        u.setflags(write=False)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "u", u)

    @classmethod
    def from_ride(cls, ride: Ride) -> Ride6:
        """The six-DOF ride of a pitch-surge ride (the other channels zero)."""
        u = np.zeros((ride.N + 1, len(RIDE6_CHANNELS)))
        u[:, 1] = ride.theta_dot
        u[:, 3] = ride.a_x
        return cls(ride.dt, u, name=ride.name)

    @property
    def N(self) -> int:
        """Index of the last sample (the ride has ``N + 1`` samples)."""
        return int(self.u.shape[0] - 1)

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``k dt`` [s]."""
        return np.arange(self.N + 1, dtype=np.float64) * self.dt

    def first(self, duration: float) -> Ride6:
        """The first ``duration`` seconds of the ride (see :meth:`Ride.first`)."""
        return Ride6(self.dt, self.u[: _first_samples(self.N, self.dt, duration)], name=self.name)

    def channel(self, name: str) -> NDArray[np.float64]:
        """One channel by name (or alias ``p, q, r``), a read-only view."""
        name = RIDE6_ALIASES.get(name, name)
        if name not in RIDE6_CHANNELS:
            from ._util import did_you_mean

            raise RideError(f"unknown ride channel {name!r}{did_you_mean(name, RIDE6_CHANNELS)}")
        return self.u[:, RIDE6_CHANNELS.index(name)]


def n_samples(duration: float, dt: float) -> int:
    """Return ``N = round(duration / dt)``, checking that N >= 2."""
    if not (math.isfinite(duration) and duration > 0):
        raise RideError(f"duration must be finite and > 0, got {duration}")
    N = round(duration / dt)
    if N + 1 < MIN_SAMPLES:
        raise RideError(f"duration {duration} s is too short for dt = {dt} s: it gives N = {N}, need N >= 2")
    return N


def _doublet(t: NDArray[np.float64]) -> NDArray[np.float64]:
    up = (t >= 1) & (t < 2)
    down = (t >= 2) & (t < 3)
    return np.where(up, 3 * np.sin(np.pi * (t - 1)), 0.0) + np.where(down, -3 * np.sin(np.pi * (t - 2)), 0.0)


def _ramp(t: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.minimum(t / 3.0, 1.0)


_BUILTINS: dict[str, Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]] = {
    "doublet-pitch": lambda t: (_doublet(t), np.zeros_like(t)),
    "surge-ramp": lambda t: (np.zeros_like(t), _ramp(t)),
    "pitch-surge": lambda t: (_doublet(t), _ramp(t)),
}
BUILTIN_RIDES = (*_BUILTINS, "random", "random-attitude")
"""Names accepted in a scenario (``random`` and ``random-attitude`` take extra options)."""


def builtin_ride(name: str, duration: float, dt: float) -> Ride:
    """Sample one of the paper's rides (Figs. 3-5) over ``[0, duration]``.

    * ``doublet-pitch``: ``theta_dot = 3 sin(pi (t-1))`` on [1, 2), ``-3 sin(pi (t-2))``
      on [2, 3), else 0; ``a_x = 0``.
    * ``surge-ramp``: ``a_x = min(t/3, 1)``; ``theta_dot = 0``.
    * ``pitch-surge``: both at once.
    """
    if name not in _BUILTINS:
        from ._util import did_you_mean

        raise RideError(f"unknown builtin ride {name!r}{did_you_mean(name, BUILTIN_RIDES)}")
    N = n_samples(duration, dt)
    t = np.arange(N + 1, dtype=np.float64) * dt
    thd, acc = _BUILTINS[name](t)
    return Ride(dt, thd, acc, name=name)


def random_ride(
    duration: float,
    dt: float,
    *,
    seed: int = 0,
    theta_dot_rms: float = 0.5,
    a_x_rms: float = 0.5,
    bandwidth_hz: float = 0.5,
) -> Ride:
    """A seeded random ride: white noise through a 2nd-order Butterworth low-pass.

    Each channel is scaled to the requested RMS value, so with the defaults
    the ride regularly exceeds the Eclipse-II limits. Memory is O(N).

    Parameters
    ----------
    duration
        Ride length [s].
    dt
        Sample period [s].
    seed
        Seed of :func:`numpy.random.default_rng`.
    theta_dot_rms, a_x_rms
        RMS of the pitch rate [rad/s] and of the surge acceleration [m/s^2], >= 0.
    bandwidth_hz
        Cut-off frequency of the low-pass filter [Hz], below the Nyquist frequency.
    """
    N = n_samples(duration, dt)
    _check_random_options(dt, bandwidth_hz, theta_dot_rms=theta_dot_rms, a_x_rms=a_x_rms)
    rng = np.random.default_rng(seed)
    channels = [_band_limited(rng, N + 1, dt, bandwidth_hz, rms) for rms in (theta_dot_rms, a_x_rms)]
    return Ride(dt, channels[0], channels[1], name=f"random-{seed}")


def _band_limited(
    rng: np.random.Generator, n: int, dt: float, bandwidth_hz: float, rms: float
) -> NDArray[np.float64]:
    """White noise through a 2nd-order Butterworth low-pass, scaled to ``rms``."""
    from scipy import signal

    sos = signal.butter(2, bandwidth_hz, fs=1.0 / dt, output="sos")
    x = signal.sosfilt(sos, rng.standard_normal(n))
    std = float(np.std(x))
    return np.asarray(x * (rms / std) if std > 0 else x, dtype=np.float64)


def _check_random_options(dt: float, bandwidth_hz: float, **rms: float) -> None:
    nyquist = 0.5 / dt
    if not (math.isfinite(bandwidth_hz) and 0 < bandwidth_hz < nyquist):
        raise RideError(f"bandwidth_hz must be in (0, {nyquist}) Hz for dt = {dt}, got {bandwidth_hz}")
    for label, value in rms.items():
        if not (math.isfinite(value) and value >= 0):
            raise RideError(f"{label} must be finite and >= 0, got {value}")


def random_attitude_ride(
    duration: float,
    dt: float,
    *,
    seed: int = 0,
    theta_rms: float = 0.2,
    a_x_rms: float = 0.5,
    bandwidth_hz: float = 0.5,
) -> Ride:
    """A seeded random ride of bounded attitude: band-limited pitch *angle* and surge.

    The pitch angle ``theta`` is white noise through a 2nd-order Butterworth
    low-pass, scaled to ``theta_rms``, and the pitch rate is its exact
    discrete difference, ``theta_dot_k = (theta_{k+1} - theta_k) / dt``
    (``theta_0 = 0``), so that the ride's own angle ``dt sum_{j<k}
    theta_dot_j`` is ``theta_k`` exactly (up to rounding) and stays bounded
    over any duration, unlike :func:`random_ride`, whose angle is a random
    walk. The surge acceleration is band-limited noise scaled to ``a_x_rms``.
    Memory is O(N).

    Parameters
    ----------
    duration
        Ride length [s].
    dt
        Sample period [s].
    seed
        Seed of :func:`numpy.random.default_rng`.
    theta_rms
        RMS of the pitch angle [rad], >= 0.
    a_x_rms
        RMS of the surge acceleration [m/s^2], >= 0.
    bandwidth_hz
        Cut-off frequency of the low-pass filters [Hz], below the Nyquist frequency.
    """
    N = n_samples(duration, dt)
    _check_random_options(dt, bandwidth_hz, theta_rms=theta_rms, a_x_rms=a_x_rms)
    rng = np.random.default_rng(seed)
    theta = np.empty(N + 2)
    theta[0] = 0.0
    theta[1:] = _band_limited(rng, N + 1, dt, bandwidth_hz, theta_rms)
    a_x = _band_limited(rng, N + 1, dt, bandwidth_hz, a_x_rms)
    return Ride(dt, np.diff(theta) / dt, a_x, name=f"random-attitude-{seed}")


def random_ride6(
    duration: float,
    dt: float,
    *,
    seed: int = 0,
    rate_rms: float = 0.5,
    acc_rms: float = 0.5,
    bandwidth_hz: float = 0.5,
) -> Ride6:
    """A seeded random six-DOF ride: every channel band-limited noise as in :func:`random_ride`.

    The three rates get ``rate_rms`` [rad/s] and the three accelerations
    ``acc_rms`` [m/s^2]; the channels are drawn in :data:`RIDE6_CHANNELS` order
    from one generator, so a seed gives the same ride at every length prefix
    of the noise. Memory is O(N).
    """
    N = n_samples(duration, dt)
    _check_random_options(dt, bandwidth_hz, rate_rms=rate_rms, acc_rms=acc_rms)
    rng = np.random.default_rng(seed)
    rms = (rate_rms,) * 3 + (acc_rms,) * 3
    u = np.column_stack([_band_limited(rng, N + 1, dt, bandwidth_hz, r) for r in rms])
    return Ride6(dt, u, name=f"random6-{seed}")


def _read_csv_frame(path: Path) -> Any:
    import pandas as pd

    try:
        frame = pd.read_csv(path, skipinitialspace=True)
    except FileNotFoundError:
        raise RideError(f"{path}: ride file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RideError(f"{path}: cannot read ride file ({exc})") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else "empty file"
        raise RideError(f"{path}: malformed CSV ({msg})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame


def _numeric_column(frame: Any, column: str, path: Path) -> NDArray[np.float64]:
    import pandas as pd

    col = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
    raw = frame[column].to_numpy()
    nonnumeric = np.flatnonzero(np.isnan(col) & ~pd.isna(raw))
    if nonnumeric.size:
        i = nonnumeric[0]
        raise RideError(f"{path}:{i + 2}: column {column!r} is not a number ({raw[i]!r})")
    bad = np.flatnonzero(~np.isfinite(col))
    if bad.size:
        i = bad[0]
        raise RideError(f"{path}:{i + 2}: column {column!r} has a NaN or inf sample")
    return np.asarray(col, dtype=np.float64)


def _check_times(t: NDArray[np.float64], dt: float, path: Path) -> None:
    if t.size < MIN_SAMPLES:
        raise RideError(f"{path}: a ride needs at least {MIN_SAMPLES} samples, got {t.size}")
    if abs(t[0]) > 1e-9 * dt:
        raise RideError(f"{path}:2: t must start at 0, got {t[0]}")
    steps = np.diff(t)
    nonmono = np.flatnonzero(steps <= 0)
    if nonmono.size:
        i = nonmono[0] + 1
        raise RideError(f"{path}:{i + 2}: t is not increasing ({t[i - 1]} then {t[i]})")
    tol = 1e-6 * dt
    k = np.arange(t.size)
    off = np.flatnonzero(np.abs(t - k * dt) > tol * np.maximum(1.0, k))
    if off.size:
        if np.all(np.abs(steps - steps[0]) <= 1e-6 * steps[0]):
            raise RideError(f"{path}: the step of t is {steps[0]:g} s but the scenario's dt is {dt:g} s")
        i = off[0]
        raise RideError(
            f"{path}:{i + 2}: t is not uniform with step dt = {dt:g} s (t = {t[i]}, expected {k[i] * dt})"
        )


def ride6_from_csv(path: str | Path, dt: float) -> Ride6:
    """Read a six-DOF ride: header ``t`` and any of :data:`RIDE6_CHANNELS` (or ``p, q, r``).

    A missing channel is zero; at least one channel must be given; a channel
    given twice (``q`` and ``theta_dot``) and columns that are not channels
    are errors (a misspelt channel would otherwise be read as zero). ``t``
    must start at 0 and advance by exactly ``dt`` (relative tolerance 1e-6).
    Errors name the file and the line (the header is line 1).
    """
    path = Path(path)
    frame = _read_csv_frame(path)
    if "t" not in frame.columns:
        raise RideError(f"{path}: missing column 't' (header: t and any of {','.join(RIDE6_CHANNELS)})")
    seen: dict[str, str] = {}
    for column in frame.columns:
        if column == "t":
            continue
        name = RIDE6_ALIASES.get(column, column)
        if name not in RIDE6_CHANNELS:
            from ._util import did_you_mean

            allowed = (*RIDE6_CHANNELS, *RIDE6_ALIASES)
            raise RideError(f"{path}: unknown column {column!r}{did_you_mean(column, allowed)}")
        if name in seen:
            raise RideError(f"{path}: columns {seen[name]!r} and {column!r} are both {name}")
        seen[name] = column
    if not seen:
        raise RideError(f"{path}: no ride channel (header: t and any of {','.join(RIDE6_CHANNELS)})")
    t = _numeric_column(frame, "t", path)
    _check_times(t, dt, path)
    u = np.zeros((t.size, len(RIDE6_CHANNELS)))
    for name, column in seen.items():
        u[:, RIDE6_CHANNELS.index(name)] = _numeric_column(frame, column, path)
    return Ride6(dt, u, name=path.stem)


def ride_from_csv(path: str | Path, dt: float) -> Ride:
    """Read a ride from a CSV file with header ``t,theta_dot,a_x``.

    Other columns are ignored (a six-DOF scenario reads them with
    :func:`ride6_from_csv`). ``t`` must start at 0 and advance by exactly
    ``dt`` (relative tolerance 1e-6). Errors name the file and the line (the
    header is line 1).
    """
    path = Path(path)
    frame = _read_csv_frame(path)
    for column in ("t", "theta_dot", "a_x"):
        if column not in frame.columns:
            raise RideError(
                f"{path}: missing column {column!r} (header must be t,theta_dot,a_x; "
                f"found {','.join(frame.columns)})"
            )
    values = {column: _numeric_column(frame, column, path) for column in ("t", "theta_dot", "a_x")}
    _check_times(values["t"], dt, path)
    return Ride(dt, values["theta_dot"], values["a_x"], name=path.stem)
