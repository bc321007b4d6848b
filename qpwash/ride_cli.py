"""``qpwash ride SOURCE ...``: make ride files from other programs (``qpwash ride jsbsim SCRIPT``).

``qpwash ride jsbsim SCRIPT -o ride.csv [--dt 0.01] [--duration S] [--start S]``
runs a JSBSim script (:func:`qpwash.jsbsim_ride.jsbsim_ride`) and writes the
pilot's body rates and accelerations as CSV with the header
``t,phi_dot,theta_dot,psi_dot,a_x,a_y,a_z`` (SI units), a file that a scenario's
``csv = "..."`` reads as a pitch-surge ride. Errors (an unknown script, a bad
``--dt``, an output that cannot be written, ``jsbsim`` not installed) are one
line on stderr with exit status 2, and nothing is written.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["register", "write_ride_csv"]


def _cmd_jsbsim(args: argparse.Namespace) -> int:
    import numpy as np

    from .cli import UsageError, check_output_folder, created_note
    from .jsbsim_ride import COLUMNS, jsbsim_ride, require_jsbsim

    out = Path(args.output)
    if out.suffix.lower() != ".csv":
        raise UsageError(f"-o/--output must end in .csv, got {str(out)!r}")
    if out.is_dir():
        raise UsageError(f"-o/--output {str(out)!r} is a directory")
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise UsageError(f"--dt must be finite and > 0, got {args.dt}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be finite and > 0, got {args.duration}")
    if not (math.isfinite(args.start) and args.start >= 0):
        raise UsageError(f"--start must be finite and >= 0, got {args.start}")
    created = check_output_folder(out.parent, "-o/--output")
    require_jsbsim()  # jsbsim missing: one line naming the install command, before any work
    frame = jsbsim_ride(args.script, args.dt, root=args.root, duration=args.duration, start=args.start)
    write_ride_csv(frame, out)
    peaks = ", ".join(f"{c} {np.max(np.abs(frame[c].to_numpy())):.3g}" for c in COLUMNS[1:])
    n = len(frame) - 1
    print(f"{frame.attrs.get('script', args.script)}: N = {n}, dt = {args.dt:g} s, {n * args.dt:g} s")
    print(f"max |.|: {peaks} (rad/s, m/s^2)")
    print(f"wrote {out}{created_note(out.parent, created)}")
    return 0


def write_ride_csv(frame: pd.DataFrame, path: str | Path) -> None:
    """Write a ride with the header ``t,phi_dot,theta_dot,psi_dot,a_x,a_y,a_z`` (SI units), atomically.

    Values are written with 9 significant digits; nothing is left behind on failure.

    Raises
    ------
    RideError
        If a column of :data:`qpwash.jsbsim_ride.COLUMNS` is missing.
    """
    from .cli import write_atomic
    from .errors import RideError
    from .jsbsim_ride import COLUMNS

    missing = [c for c in COLUMNS if c not in frame.columns]
    if missing:
        raise RideError(f"ride frame lacks the columns {', '.join(missing)} (need {','.join(COLUMNS)})")
    data = frame[list(COLUMNS)]
    write_atomic(Path(path), lambda tmp: data.to_csv(tmp, index=False, float_format="%.9g"))


def register(sub: Any) -> None:
    """Add ``qpwash ride`` and its sources to the ``qpwash`` subparsers."""
    p = sub.add_parser(
        "ride",
        help="make a ride CSV from another program (source: jsbsim)",
        description="Make a ride CSV (t,phi_dot,theta_dot,psi_dot,a_x,a_y,a_z; SI units) from a source.",
    )
    sources = p.add_subparsers(dest="source", metavar="SOURCE", parser_class=type(p))
    sources.required = True
    j = sources.add_parser(
        "jsbsim",
        help="run a JSBSim script and record the pilot's body rates and accelerations",
        description=(
            "Run a JSBSim script (a file, or a script shipped with the jsbsim wheel: scripts/c1723.xml "
            "or c1723) and write the motion at the pilot's eye point in body axes (x forward, y right, "
            "z down): body rates p, q, r as phi_dot, theta_dot, psi_dot [rad/s] (small-angle convention: "
            "body rates taken as Euler-angle rates) and the kinematic acceleration a = f + g_b [m/s^2], "
            "where f is JSBSim's specific force at the eye point and g_b gravity in body axes, so that "
            "level flight and rest give a = 0 (a_z: deviation of the vertical specific force from 1 g, "
            "positive down). Samples are interpolated linearly onto t = k dt from t = 0. "
            'Needs the optional dependency: pip install -e ".[jsbsim]".'
        ),
    )
    j.add_argument("script", metavar="SCRIPT", help="JSBSim script: a path, or a shipped name such as c1723")
    j.add_argument("-o", "--output", required=True, metavar="RIDE.csv", help="output CSV")
    j.add_argument("--dt", type=float, default=0.01, metavar="S", help="sample period [s] (default 0.01)")
    j.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="ride length [s] (default: to the end of the script)",
    )
    j.add_argument(
        "--start",
        type=float,
        default=0.0,
        metavar="S",
        help="script time at which the ride begins [s], e.g. to skip an initial settling (default 0)",
    )
    j.add_argument(
        "--root",
        default=None,
        metavar="DIR",
        help="JSBSim data folder with aircraft/, engine/, scripts/ (default: the jsbsim wheel's)",
    )
    j.set_defaults(func=_cmd_jsbsim)
