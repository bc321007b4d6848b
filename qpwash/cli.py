"""Command-line interface: ``qpwash solve``, ``qpwash solvers`` and the experiment commands.

Every user error is reported as one line on stderr with exit status 2 and no
traceback; nothing is written before the inputs are known to be valid, and
outputs are written to temporary files that are renamed into place.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from . import __version__
from .errors import QpwashError

__all__ = ["UsageError", "main", "write_atomic"]

EXIT_USAGE = 2
EXIT_FAILED = 1

# Modules that add subcommands: each has register(subparsers) -> None.
_EXTENSIONS: tuple[str, ...] = ("qpwash.runner.cli", "qpwash.baselines.cli")


class UsageError(QpwashError, ValueError):
    """A command-line argument is invalid."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    return str(value)


def _clean(value: Any) -> Any:
    """Replace non-finite floats by strings so the JSON is standard."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON, atomically."""
    text = json.dumps(_clean(data), indent=2, default=_json_default) + "\n"

    def write(tmp: Path) -> None:
        tmp.write_text(text)

    write_atomic(path, write)


# ----------------------------------------------------------------- solve
def _cmd_solve(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from .pipeline import solve
    from .scenario import load_scenario
    from .solvers import get_backend, get_profile, resolve_form
    from .trajectory import CSV_COLUMNS

    out_csv = Path(args.output)
    if out_csv.suffix.lower() != ".csv":
        raise UsageError(f"-o/--output must end in .csv, got {str(out_csv)!r}")
    if out_csv.is_dir():
        raise UsageError(f"-o/--output {str(out_csv)!r} is a directory")
    if args.time_limit is not None and not args.time_limit > 0:
        raise UsageError(f"--time-limit must be > 0, got {args.time_limit}")
    # Validate everything before any work or any write.
    backend = get_backend(args.solver)
    resolve_form(backend, args.form)
    get_profile(args.accuracy)
    scenario = load_scenario(args.scenario)

    outcome = solve(scenario, args.solver, args.form, args.accuracy, time_limit_s=args.time_limit)
    summary = outcome.summary()
    summary["scenario"] = str(args.scenario)
    out_json = out_csv.with_suffix(".json")
    traj = outcome.trajectory
    if traj is not None:
        frame = pd.DataFrame({name: np.asarray(col) for name, col in traj.columns().items()})
        frame = frame[list(CSV_COLUMNS)]
        write_atomic(out_csv, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.15g"))
    write_json(out_json, summary)
    line = (
        f"{args.solver} ({outcome.form}, {outcome.accuracy}): status {outcome.status}"
        f" (backend: {outcome.native_status})"
    )
    if traj is not None:
        line += f", J = {traj.cost:.10g}, max relative violation {traj.max_violation_rel:.1e}"
        line += f", solve {outcome.solve_time_s:.3g} s"
        print(line)
        print(f"wrote {out_csv} and {out_json}")
        return 0
    print(line, file=sys.stderr)
    print(
        f"qpwash: error: {args.solver} returned no solution: {outcome.message or outcome.native_status}"
        f"; wrote {out_json} only",
        file=sys.stderr,
    )
    return EXIT_FAILED


def _add_solve(sub: Any) -> None:
    p = sub.add_parser(
        "solve",
        help="solve one scenario with one backend",
        description=(
            "Solve the washout QP of SCENARIO.toml and write the simulator trajectory "
            "to OUT.csv (columns t, theta_dot_a, a_x_a, theta_dot_s, a_x_s, theta_s, v_s, d_s, "
            "q_hat_a, a_hat_a, q_hat_s, a_hat_s; SI units) and a summary to OUT.json "
            "(status, recomputed cost J, limit violations, residuals, timings, peak memory). "
            "The cost and violations are recomputed by simulation, never taken from the solver."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (see README)")
    p.add_argument("--solver", required=True, metavar="NAME", help="backend (list: qpwash solvers)")
    p.add_argument(
        "--form",
        default="lifted",
        metavar="FORM",
        help="QP form: condensed, lifted or operator (or condensed-dense / condensed-sparse); default lifted",
    )
    p.add_argument(
        "--accuracy",
        default="mid",
        metavar="PROFILE",
        help="accuracy profile: low (1e-3), mid (1e-6) or high (1e-9); default mid",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="S",
        help="time limit passed to backends that support one [s]",
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT.csv",
        help="trajectory CSV; the summary goes to the .json of the same stem",
    )
    p.set_defaults(func=_cmd_solve)


# ----------------------------------------------------------------- solvers
def _cmd_solvers(args: argparse.Namespace) -> int:
    from .solvers import FORM_KINDS, all_backends

    backends = sorted(all_backends().values(), key=lambda b: (b.family != "qpwash", b.family, b.name))
    if args.markdown:
        header = "| backend | family | " + " | ".join(FORM_KINDS) + " | version | algorithm |"
        print(header)
        print("|" + "---|" * (4 + len(FORM_KINDS)))
        for b in backends:
            marks = " | ".join("yes" if k in b.forms else "" for k in FORM_KINDS)
            version = b.version if b.installed else "not installed"
            print(f"| `{b.name}` | {b.family} | {marks} | {version} | {b.description} |")
        return 0
    width = max(len(b.name) for b in backends)
    for b in backends:
        state = b.version or "installed" if b.installed else f"not installed ({b.install})"
        print(f"{b.name:<{width}}  {b.family:<9}  {','.join(b.forms):<50}  {state}")
    return 0


def _add_solvers(sub: Any) -> None:
    p = sub.add_parser(
        "solvers",
        help="list solver backends, the forms they take and their versions",
        description="List every backend qpwash knows: family, accepted forms "
        f"({', '.join(('condensed-dense', 'condensed-sparse', 'lifted', 'operator'))}), "
        "version, and whether it is installed.",
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.set_defaults(func=_cmd_solvers)


# ----------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The ``qpwash`` argument parser with every subcommand."""
    parser = _Parser(
        prog="qpwash",
        description=(
            "qpwash turns a ride (pitch rate and surge acceleration over time) into the "
            "best motion a small motion simulator can perform, by the QP of Cho et al., "
            "and compares QP solver backends on that problem."
        ),
    )
    parser.add_argument("--version", action="version", version=f"qpwash {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    _add_solve(sub)
    _add_solvers(sub)
    for module_name in _EXTENSIONS:
        importlib.import_module(module_name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``qpwash`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args))
    except QpwashError as exc:
        print(f"qpwash: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("qpwash: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
