"""Real rides from a real flight model: run a JSBSim script and record the pilot's motion.

:func:`jsbsim_ride` runs a JSBSim script (a file, or a script shipped with the
``jsbsim`` wheel such as ``scripts/c1723.xml`` or just ``c1723``) and records,
at the pilot's eye point and in body axes (x forward, y right, z down):

* the body rates ``p, q, r`` [rad/s] as the columns ``phi_dot, theta_dot,
  psi_dot``. The washout model treats body rates as Euler-angle rates (the
  small-angle convention: ``phi_dot = p + (q sin phi + r cos phi) tan theta``,
  ``theta_dot = q cos phi - r sin phi`` and ``psi_dot = (q sin phi + r cos
  phi) / cos theta`` reduce to ``p, q, r`` at small ``phi, theta``); the
  vestibular canals sense body rates, so the body rates are what is recorded;
* the linear (kinematic) acceleration ``a_x, a_y, a_z`` [m/s^2] of the
  pilot's eye point relative to an inertial frame, in body axes.

JSBSim's ``accelerations/a-pilot-{x,y,z}-ft_sec2`` is the *specific force*
``f`` at the eye point (the non-gravitational force per unit mass: aerodynamics,
propulsion, ground reactions; ``n-pilot-z-norm`` is about -1 in level flight),
which is what an accelerometer there reads. qpwash's model takes the
kinematic acceleration and adds gravity itself through the tilt
(``f_x = a_x + g theta``, ``f_y = a_y - g phi``), so the recorded acceleration
is (:func:`kinematic_acceleration`)

    a = f + g_b,   g_b = g (-sin theta, sin phi cos theta, cos phi cos theta),

with the full attitude ``phi, theta`` from JSBSim and ``g`` JSBSim's local
gravity (``accelerations/gravity-ft_sec2``, about 9.82 m/s^2). Steady level
flight, steady climb and rest on the ground give ``a = 0`` up to the Earth's
rotation (JSBSim's ground turns with the Earth: its centripetal acceleration,
at most 0.034 m/s^2, and the Coriolis acceleration ``2 Omega x v``, at most
0.034 m/s^2 at 230 m/s, remain; 0.02 to 0.03 m/s^2 in the committed rides); a
take-off roll gives ``a_x > 0``. ``a_z = f_z + g cos phi cos theta`` is the deviation of the
body-z specific force from its value in unaccelerated flight at the same
attitude (``-g cos phi cos theta``); to first order in ``phi, theta`` (the
order of the washout model) it is the deviation of the vertical specific force
from 1 g, positive downwards: ``a_z < 0`` is a pull-up (more than 1 g felt),
``a_z > 0`` a push-over. While JSBSim holds the vehicle down
(``forces/hold-down``, where it reports ``f = 0``) the vehicle is fixed to the
ground and ``a = 0``.

The samples of JSBSim's own step (about 1/120 s) are interpolated linearly
onto ``t_k = k dt``, ``k = 0..N``, from ``t = 0`` (the state after
``run_ic``, or script time ``start``) to the end of the script or
``duration``. The CSV written by :func:`qpwash.ride_cli.write_ride_csv` has the header
:data:`COLUMNS` in SI units; the 2-DOF reader
(:func:`qpwash.ride.ride_from_csv`) reads its ``t, theta_dot, a_x`` as a
pitch-surge ride and ignores the other columns.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import RideError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "COLUMNS",
    "FT_TO_M",
    "INSTALL_HINT",
    "PROPERTIES",
    "JSBSimMissing",
    "default_root",
    "jsbsim_ride",
    "kinematic_acceleration",
    "require_jsbsim",
    "resample",
    "resolve_script",
    "shipped_scripts",
]

COLUMNS = ("t", "phi_dot", "theta_dot", "psi_dot", "a_x", "a_y", "a_z")
"""Header of a JSBSim ride CSV: time [s], body rates [rad/s], accelerations [m/s^2]."""

FT_TO_M = 0.3048
"""Metres per foot (exact)."""

INSTALL_HINT = 'pip install -e ".[jsbsim]"'
"""The command that installs the optional JSBSim dependency."""

PROPERTIES: Mapping[str, str] = {
    "t": "simulation/sim-time-sec",
    "p": "velocities/p-rad_sec",
    "q": "velocities/q-rad_sec",
    "r": "velocities/r-rad_sec",
    "phi": "attitude/phi-rad",
    "theta": "attitude/theta-rad",
    "f_x": "accelerations/a-pilot-x-ft_sec2",
    "f_y": "accelerations/a-pilot-y-ft_sec2",
    "f_z": "accelerations/a-pilot-z-ft_sec2",
    "g": "accelerations/gravity-ft_sec2",
    "hold_down": "forces/hold-down",
}
"""The JSBSim properties recorded at every step (JSBSim units: s, rad, rad/s, ft/s^2)."""


class JSBSimMissing(RideError):
    """The optional dependency ``jsbsim`` is not installed."""


def require_jsbsim() -> Any:
    """Import and return the ``jsbsim`` module.

    Raises
    ------
    JSBSimMissing
        If it is not installed; the message names ``pip install -e ".[jsbsim]"``.
    """
    try:
        import jsbsim  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        raise JSBSimMissing(f"JSBSim rides need the jsbsim package: {INSTALL_HINT}") from None
    return jsbsim


def default_root() -> Path:
    """JSBSim's data folder shipped with the wheel (``aircraft/``, ``engine/``, ``scripts/``)."""
    return Path(require_jsbsim().get_default_root_dir())


def shipped_scripts(root: str | Path | None = None) -> list[str]:
    """Names (without ``.xml``) of the scripts in ``root/scripts``, sorted."""
    folder = Path(root if root is not None else default_root()) / "scripts"
    return sorted(p.stem for p in folder.glob("*.xml"))


def resolve_script(script: str | Path, root: str | Path | None = None) -> Path:
    """Find a JSBSim script: a file, else ``root/SCRIPT``, ``root/scripts/SCRIPT`` or ``.xml`` added.

    Parameters
    ----------
    script
        A path to a script file, or the name of a script in ``root``
        (``scripts/c1723.xml``, ``c1723.xml`` or ``c1723``).
    root
        JSBSim's data folder; default: the one shipped with the wheel.

    Returns
    -------
    Path
        The absolute path of the script.

    Raises
    ------
    RideError
        If no such script exists (the message suggests shipped names).
    """
    given = Path(script)
    if given.is_file():
        return given.resolve()
    base = Path(root) if root is not None else default_root()
    candidates = [base / given, base / "scripts" / given]
    if given.suffix.lower() != ".xml":
        candidates += [base / f"{given}.xml", base / "scripts" / f"{given}.xml"]
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    from ._util import did_you_mean

    names = shipped_scripts(base) if (base / "scripts").is_dir() else []
    hint = did_you_mean(given.stem, names) if names else ""
    return_msg = f"unknown JSBSim script {str(script)!r}: not a file, nor a script in {base / 'scripts'}"
    raise RideError(f"{return_msg}{hint}")


def kinematic_acceleration(
    f_x: ArrayLike,
    f_y: ArrayLike,
    f_z: ArrayLike,
    phi: ArrayLike,
    theta: ArrayLike,
    g: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Kinematic acceleration from the specific force: ``a = f + g_b`` in body axes.

    Body axes x forward, y right, z down; ``g_b = g (-sin theta, sin phi cos
    theta, cos phi cos theta)`` is gravity resolved in body axes (Euler angles
    roll ``phi``, pitch ``theta``; yaw does not enter). Any consistent unit of
    acceleration; the result has the unit of ``f`` and ``g``.

    Parameters
    ----------
    f_x, f_y, f_z
        Specific force (what an accelerometer reads; about ``(0, 0, -g)`` in
        level flight) [m/s^2 or ft/s^2], broadcastable arrays.
    phi, theta
        Roll and pitch angle [rad].
    g
        Magnitude of gravity [same unit as ``f``], > 0.

    Returns
    -------
    a_x, a_y, a_z
        Kinematic acceleration in body axes [unit of ``f``]. ``a_z`` is the
        deviation of the body-z specific force from its unaccelerated value
        ``-g cos phi cos theta``: zero in level flight, negative in a pull-up.
    """
    fx, fy, fz, ph, th, gg = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (f_x, f_y, f_z, phi, theta, g))
    )
    cth = np.cos(th)
    a_x = fx - gg * np.sin(th)
    a_y = fy + gg * np.sin(ph) * cth
    a_z = fz + gg * np.cos(ph) * cth
    return a_x, a_y, a_z


def resample(
    t: ArrayLike,
    values: Mapping[str, ArrayLike],
    dt: float,
    duration: float | None = None,
    *,
    start: float = 0.0,
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """Interpolate samples linearly onto ``start + k dt``, ``k = 0..N``; return the times as ``k dt``.

    Parameters
    ----------
    t
        Source sample times [s], strictly increasing, ``t[0] <= start``.
    values
        Channels sampled at ``t``, each of the length of ``t``.
    dt
        Output sample period [s], finite and > 0.
    duration
        Length of the output [s]; default: from ``start`` to the last source
        time. ``start + duration`` must not exceed it (by more than 1e-9 s).
    start
        Source time of the first output sample [s], finite and >= ``t[0]``.

    Returns
    -------
    t_out, out
        ``t_out = k dt``, ``k = 0..N``, ``N = floor(duration / dt)`` (with a
        rounding margin of 1e-9), and the channels interpolated at
        ``start + k dt`` (never extrapolated).

    Raises
    ------
    RideError
        If ``dt``, ``duration`` or ``start`` is invalid, ``t`` is not
        increasing, a channel's length differs, or fewer than 3 output
        samples result.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise RideError(f"dt must be finite and > 0, got {dt!r}")
    ts = np.asarray(t, dtype=float)
    if ts.ndim != 1 or ts.size < 2:
        raise RideError(f"need at least 2 source samples, got {ts.size}")
    if np.any(np.diff(ts) <= 0):
        raise RideError("the source time is not strictly increasing")
    if not (math.isfinite(start) and ts[0] - 1e-9 <= start < ts[-1]):
        raise RideError(f"start must be in [{ts[0]:g}, {ts[-1]:g}) s (the recorded run), got {start!r}")
    end = float(ts[-1]) - start if duration is None else float(duration)
    if not (math.isfinite(end) and end > 0):
        raise RideError(f"duration must be finite and > 0, got {duration!r}")
    if start + end > ts[-1] + 1e-9:
        raise RideError(
            f"start {start:g} s + duration {end:g} s is longer than the recorded run ({ts[-1]:g} s)"
        )
    N = math.floor(end / dt + 1e-9)
    if N < 2:
        raise RideError(f"duration {end:g} s is too short for dt = {dt:g} s: it gives N = {N}, need N >= 2")
    t_out = np.arange(N + 1, dtype=np.float64) * dt
    t_src = np.clip(start + t_out, ts[0], ts[-1])  # rounding at either end: never extrapolate
    out = {}
    for name, column in values.items():
        arr = np.asarray(column, dtype=float)
        if arr.shape != ts.shape:
            raise RideError(f"channel {name!r} has shape {arr.shape}, the time has {ts.shape}")
        out[name] = np.interp(t_src, ts, arr)
    return t_out, out


@contextlib.contextmanager
def _captured_output() -> Iterator[list[str]]:
    """Send the C++ library's stdout to /dev/null and its stderr to a buffer, at the file-descriptor level.

    The yielded list receives the captured stderr lines when the block ends
    (JSBSim prints its errors there).
    """
    lines: list[str] = []
    try:
        out_fd, err_fd = 1, 2
        saved_out, saved_err = os.dup(out_fd), os.dup(err_fd)
    except OSError:  # pragma: no cover - no file descriptors (embedded interpreter)
        yield lines
        return
    with tempfile.TemporaryFile(mode="w+b") as err, open(os.devnull, "wb") as devnull:
        try:
            os.dup2(devnull.fileno(), out_fd)
            os.dup2(err.fileno(), err_fd)
            yield lines
        finally:
            os.dup2(saved_out, out_fd)
            os.dup2(saved_err, err_fd)
            os.close(saved_out)
            os.close(saved_err)
            err.seek(0)
            text = err.read().decode("utf-8", "replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())


def _last_message(lines: list[str]) -> str:
    """The last meaningful line JSBSim printed on stderr (ANSI colour codes removed)."""
    import re

    for line in reversed(lines):
        clean = re.sub(r"\x1b\[[0-9;]*m", "", line).strip()
        if clean:
            return clean
    return "no message"


def _run_script(path: Path, root: Path, end_time: float | None) -> dict[str, NDArray[np.float64]]:
    """Run the script to its end or ``end_time`` [s]; the :data:`PROPERTIES` at every step.

    ``t`` is shifted to start at 0 (the state after ``run_ic``).
    Of several steps at the same time (a trim event does not advance it) the last is kept; a
    script that resets the simulation (its time goes back) is recorded up to the reset.
    """
    jsbsim = require_jsbsim()
    names = list(PROPERTIES)
    rows: list[list[float]] = []
    with _captured_output() as messages:
        try:
            fdm = jsbsim.FGFDMExec(str(root))
            fdm.set_debug_level(0)
            loaded = fdm.load_script(str(path))
            if loaded:
                fdm.run_ic()
                t0 = float(fdm[PROPERTIES["t"]])
                rows.append([float(fdm[PROPERTIES[n]]) for n in names])
                end = math.inf if end_time is None else t0 + end_time
                while True:
                    going = fdm.run()
                    row = [float(fdm[PROPERTIES[n]]) for n in names]
                    if row[0] < rows[-1][0]:  # the script reset the simulation: the ride ends here
                        break
                    rows.append(row)
                    if not going or row[0] >= end - 1e-9:
                        break
        except Exception as exc:  # JSBSim raises its own (BaseError) and RuntimeError types
            loaded = False
            failure: str | None = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        else:
            failure = None
    if not loaded:
        reason = failure if failure is not None else _last_message(messages)
        raise RideError(f"{path}: JSBSim could not run the script ({reason})")
    data = np.asarray(rows, dtype=float)
    # A script event (a trim, for instance) can repeat a time step: keep the last state at each time.
    keep = np.append(np.diff(data[:, 0]) > 0, True)
    data = data[keep]
    columns = {n: data[:, i] for i, n in enumerate(names)}
    columns["t"] = columns["t"] - columns["t"][0]
    return columns


def jsbsim_ride(
    script: str | Path,
    dt: float = 0.01,
    *,
    root: str | Path | None = None,
    duration: float | None = None,
    start: float = 0.0,
) -> pd.DataFrame:
    """Run a JSBSim script and return the pilot's motion sampled at ``t_k = k dt``.

    Parameters
    ----------
    script
        A script file, or the name of a script in ``root`` (``scripts/c1723.xml``,
        ``c1723``); see :func:`resolve_script`.
    dt
        Sample period of the ride [s], finite and > 0.
    root
        JSBSim's data folder (``aircraft/``, ``engine/``, ``systems/``);
        default: the one shipped with the ``jsbsim`` wheel.
    duration
        Length of the ride [s]; default: from ``start`` to the end of the script.
    start
        Script time at which the ride begins [s], >= 0 (default 0, the state
        after ``run_ic``): skips the settling of a script that starts
        untrimmed or drops its aircraft onto the gear. The ride's ``t``
        starts at 0 there.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`: ``t`` [s]; body rates ``phi_dot = p``,
        ``theta_dot = q``, ``psi_dot = r`` [rad/s]; kinematic acceleration of
        the pilot's eye point in body axes ``a_x, a_y, a_z`` [m/s^2] (see the
        module docstring for the convention).

    Raises
    ------
    JSBSimMissing
        If ``jsbsim`` is not installed (the message names ``pip install -e ".[jsbsim]"``).
    RideError
        If the script is unknown or fails to run, or ``dt``, ``duration`` or
        ``start`` is invalid (``start + duration`` beyond the script's end).
    """
    import pandas as pd

    if not (isinstance(dt, (int, float)) and not isinstance(dt, bool) and math.isfinite(dt) and dt > 0):
        raise RideError(f"dt must be finite and > 0, got {dt!r}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise RideError(f"duration must be finite and > 0, got {duration!r}")
    if not (isinstance(start, (int, float)) and math.isfinite(start) and start >= 0):
        raise RideError(f"start must be finite and >= 0, got {start!r}")
    base = Path(root) if root is not None else default_root()
    if not base.is_dir():
        raise RideError(f"JSBSim root {str(base)!r} is not a folder")
    path = resolve_script(script, base)
    raw = _run_script(path, base, None if duration is None else start + duration)
    a_x, a_y, a_z = kinematic_acceleration(
        raw["f_x"], raw["f_y"], raw["f_z"], raw["phi"], raw["theta"], raw["g"]
    )
    held = raw["hold_down"] > 0.5  # held to the ground: JSBSim reports f = 0, the vehicle does not move
    a_x, a_y, a_z = (np.where(held, 0.0, a) for a in (a_x, a_y, a_z))
    channels = {
        "phi_dot": raw["p"],
        "theta_dot": raw["q"],
        "psi_dot": raw["r"],
        "a_x": a_x * FT_TO_M,
        "a_y": a_y * FT_TO_M,
        "a_z": a_z * FT_TO_M,
    }
    if start >= raw["t"][-1]:
        end = raw["t"][-1]
        raise RideError(f"{path.name}: start {start:g} s is not before the end of the run ({end:g} s)")
    if duration is not None and start + duration > raw["t"][-1] + 1e-9:
        raise RideError(
            f"{path.name}: the run ends at {raw['t'][-1]:g} s,"
            f" before start + duration = {start + duration:g} s"
        )
    t, out = resample(raw["t"], channels, dt, duration, start=start)
    frame = pd.DataFrame({"t": t, **out})
    frame.attrs["script"] = str(path)
    return frame[list(COLUMNS)]
