"""Command-line interface: ``qpwash solve``, ``qpwash solvers`` and the experiment commands.

Every user error is reported as one line on stderr with exit status 2 and no
traceback; nothing is written before the inputs are known to be valid, and
outputs are written to temporary files that are renamed into place.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import logging
import math
import os
import secrets
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

from . import __version__
from .errors import QpwashError

__all__ = [
    "EXIT_FAILED",
    "EXIT_PIPE",
    "EXIT_USAGE",
    "UsageError",
    "add_duration_option",
    "check_output_folder",
    "created_note",
    "json_text",
    "main",
    "read_scenario",
    "write_atomic",
    "write_json",
    "writing_into",
]

EXIT_USAGE = 2
"""Bad input: one line on stderr, nothing written."""
EXIT_FAILED = 1
"""The command ran but did not succeed (``qpwash solve``: the judged status is not ``optimal``)."""
EXIT_PIPE = 141
"""stdout was closed early (``qpwash solvers | head -3``): 128 + SIGPIPE, what a shell reports."""

# Modules that add subcommands: each has register(subparsers) -> None.
_EXTENSIONS: tuple[str, ...] = (
    "qpwash.runner.cli",
    "qpwash.baselines.cli",
    "qpwash.mpc_cli",
    "qpwash.ride_cli",
)


class UsageError(QpwashError, ValueError):
    """A command-line argument is invalid."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``.

    The temporary file is created with mode ``0o666`` less the umask (``0644``
    under the usual umask ``022``), as ``open(path, "w")`` would create
    ``path``, so the renamed file is readable by others (``tempfile.mkstemp``
    would make it ``0600``).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:  # pragma: no cover - a 32-bit name collision
            continue
        break
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def check_output_folder(folder: Path, option: str) -> bool:
    """Check, before any work, that files can be written in ``folder``; return whether it is missing.

    A missing folder is not created here (nothing is written before the
    inputs are known to be valid): the nearest existing ancestor must be a
    directory in which a file can be created, and the writers create the
    folder. An unwritable output path is so a usage error (one line, exit
    status 2, nothing written) and not a failure after the solve.

    Raises
    ------
    UsageError
        If ``folder`` or an ancestor is not a directory, or no file can be
        created in the nearest existing one.
    """
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{option}: {str(existing)!r} exists and is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".qpwash-probe-", dir=existing)
    except OSError as exc:
        raise UsageError(f"{option}: cannot write in folder {str(existing)!r}: {exc.strerror}") from None
    os.close(fd)
    os.unlink(probe)
    return existing != folder


@contextlib.contextmanager
def writing_into(folder: Path, created: bool, names: Sequence[str]) -> Iterator[None]:
    """Undo a command's writes into ``folder`` if the block does not finish (an interrupt, an error).

    The folder is removed if the command created it (``created``); otherwise
    the files ``names`` in it are, so that no half-written set of outputs is
    left behind.
    """
    try:
        yield
    except BaseException:
        if created:
            shutil.rmtree(folder, ignore_errors=True)
        else:
            for name in names:
                (folder / name).unlink(missing_ok=True)
        raise


def add_duration_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--duration S`` (solve the first S seconds of the scenario's ride) to a command."""
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="use only the first S seconds of the ride (N = round(S / dt); default: the whole ride)",
    )


def read_scenario(path: str, duration: float | None) -> Any:
    """Load a scenario file, shortened to its ride's first ``duration`` seconds if given.

    Raises
    ------
    UsageError
        If ``duration`` is not within the ride (one line naming ``--duration``).
    ScenarioError
        For a bad scenario file.
    """
    from .errors import RideError
    from .scenario import load_scenario

    scenario = load_scenario(path)
    if duration is None:
        return scenario
    try:
        return scenario.shortened(duration)
    except RideError as exc:
        raise UsageError(f"--duration: {exc}") from None


def created_note(folder: Path, created: bool) -> str:
    """``" (created folder out/)"`` if ``created``, else ``""``."""
    return f" (created folder {folder}{os.sep})" if created else ""


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):
        return _clean(value.item())
    return str(value)


def _clean(value: Any) -> Any:
    """Make ``value`` standard JSON: NaN and +-inf become ``None`` (``null``), NumPy values plain ones.

    A missing number (NaN: a timing of a run that failed before it, a
    residual without an answer) and an infinite one (an unbounded limit such
    as ``theta_max``, an infinite duality gap) are both written as ``null``;
    the documentation's page of ``qpwash solve`` (``docs/cli/solve.md``) says
    which fields can be ``null``.
    """
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()  # NumPy scalars and arrays
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def json_text(data: Any, indent: int | None = 2) -> str:
    """``data`` as standard JSON text: no ``NaN`` or ``Infinity`` (those become ``null``)."""
    return json.dumps(_clean(data), indent=indent, default=_json_default, allow_nan=False)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented standard JSON (NaN and +-inf as ``null``), atomically."""
    text = json_text(data) + "\n"

    def write(tmp: Path) -> None:
        tmp.write_text(text)

    write_atomic(path, write)


# ----------------------------------------------------------------- solve
def _cmd_solve(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from . import watchdog
    from .solvers import Status, get_backend, get_profile, preferred_form, resolve_form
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
    form = preferred_form(backend) if args.form is None else args.form
    resolve_form(backend, form)
    profile = get_profile(args.accuracy)
    scenario = read_scenario(args.scenario, args.duration)
    created = check_output_folder(out_csv.parent, "-o/--output")

    time_limit = profile.time_limit_s if args.time_limit is None else args.time_limit
    outcome = watchdog.solve_with_watchdog(
        scenario, args.solver, form, profile, time_limit_s=time_limit, grace_s=watchdog.DEFAULT_GRACE_S
    )
    summary = outcome.summary()
    summary["scenario"] = str(args.scenario)
    out_json = out_csv.with_suffix(".json")
    traj = outcome.trajectory
    if traj is not None:
        frame = pd.DataFrame({name: np.asarray(col) for name, col in traj.columns().items()})
        if not hasattr(traj, "pairs"):  # a six-DOF trajectory orders its own columns
            frame = frame[list(CSV_COLUMNS)]
        write_atomic(out_csv, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.15g"))
    write_json(out_json, summary)
    note = created_note(out_csv.parent, created)
    line = (
        f"{args.solver} ({outcome.form}, {outcome.accuracy}): status {outcome.status}"
        f" (backend: {outcome.native_status})"
    )
    if traj is None:
        print(line, file=sys.stderr)
        print(
            f"qpwash: error: {args.solver} returned no solution: {outcome.message or outcome.native_status}"
            f"; wrote {out_json} only{note}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    line += f", J = {traj.cost:.10g}, max relative violation {traj.max_violation_rel:.1e}"
    if math.isfinite(outcome.solve_time_s):
        line += f", solve {outcome.solve_time_s:.3g} s"
    print(line)
    legs = summary.get("legs")
    if legs:  # a hexapod: the exact legs and the sequential QP
        held = summary.get("trust_active")
        region = "the trust region held the last step" if held else "no trust row active"
        kkt = summary.get("kkt_exact")
        residual = (
            f"exact-leg KKT residual: stationarity {kkt['stationarity_rel']:.1e} relative, "
            f"complementarity {kkt['complementarity_rel']:.1e} relative"
            if kkt
            else "exact-leg KKT residual: no multipliers"
        )
        print(
            f"exact legs: worst excess {legs['worst']:.2e} m ({legs['worst_rel']:.1e} of the stroke) after "
            f"{summary['sqp_iterations']} re-solve(s), {summary['sqp_rejected']} rejected; {region}; "
            f"stop: {summary['sqp_stop']} ({summary['sqp_stop_detail']}); {residual}"
        )
    print(f"wrote {out_csv} and {out_json}{note}")
    if outcome.status is not Status.OPTIMAL:
        print(
            f"qpwash: warning: the judged status is {outcome.status}, not optimal"
            f" (backend: {outcome.native_status}); exit status {EXIT_FAILED}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return 0


_SOLVE_EPILOG = (
    "Exit status: 0 when the judged status is optimal; 1 when it is not (inaccurate, max_iter, "
    "time_limit, infeasible or error), with OUT.csv and OUT.json still written (OUT.json only when "
    "there is no solution); 2 for bad input, with nothing written; 141 when stdout was closed early. "
    "Every backend honours the time limit: the solve runs in a forked child process that is killed "
    "10 s after the limit (status time_limit, backend status watchdog)."
)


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
        epilog=_SOLVE_EPILOG,
    )
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file (format: docs/user/scenarios.md)")
    p.add_argument("--solver", required=True, metavar="NAME", help="backend (list: qpwash solvers)")
    p.add_argument(
        "--form",
        default=None,
        metavar="FORM",
        help=(
            "QP form: condensed, lifted or operator (or condensed-dense / condensed-sparse); default: "
            "the backend's preferred form (lifted if it takes it, else operator, else condensed)"
        ),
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
        help=(
            "time limit [s], passed to backends that support one and enforced for all by killing the "
            "solve 10 s past it (default: the accuracy profile's, 600 s)"
        ),
    )
    add_duration_option(p)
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
        header = "| backend | family | installed | " + " | ".join(FORM_KINDS) + " | version | algorithm |"
        print(header)
        print("|" + "---|" * (5 + len(FORM_KINDS)))
        for b in backends:
            marks = " | ".join("yes" if k in b.forms else "" for k in FORM_KINDS)
            installed = "yes" if b.installed else "no"
            version = b.version if b.installed else f"(install: {b.install})"
            print(f"| `{b.name}` | {b.family} | {installed} | {marks} | {version} | {b.description} |")
        return 0
    rows = [("backend", "family", "installed", "forms", "version")]
    for b in backends:
        version = b.version if b.installed else f"(install: {b.install})"
        rows.append((b.name, b.family, "yes" if b.installed else "no", ",".join(b.forms), version))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
    for row in rows:
        print("  ".join(f"{cell:<{w}}" for cell, w in zip(row, widths, strict=False)) + "  " + row[-1])
    return 0


def _add_solvers(sub: Any) -> None:
    p = sub.add_parser(
        "solvers",
        help="list solver backends, the forms they take and their versions",
        description="List every backend qpwash knows, one row each under a header row: family, "
        "whether it is installed, accepted forms "
        f"({', '.join(('condensed-dense', 'condensed-sparse', 'lifted', 'operator'))}) and "
        "version (for a backend that is not installed, the command that installs it).",
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.set_defaults(func=_cmd_solvers)


# ----------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The ``qpwash`` argument parser with every subcommand."""
    parser = _Parser(
        prog="qpwash",
        description=(
            "qpwash turns a ride (rotation rates and accelerations over time: pitch-surge, or all six "
            "degrees of freedom with a hexapod's legs) into the best motion a motion simulator can "
            "perform, by the QP of Cho et al., offline or over a receding horizon, and compares QP "
            "solver backends on that problem honestly and at scale."
        ),
        epilog=(
            "Start with: qpwash solve SCENARIO.toml --solver fftcg -o out.csv; qpwash compare "
            "SCENARIO.toml -o DIR; qpwash run GRID.toml --out DIR && qpwash report DIR. "
            "Scenario files: experiments/scenarios/. Each command has its own --help."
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
    """Entry point of the ``qpwash`` console script; returns the exit status.

    Exit statuses: 0 success; 1 the command ran but did not succeed (see each
    command's ``--help``); 2 bad input, one line on stderr and nothing
    written (also a file or folder that cannot be read or written: the
    operating system's reason and the path, one line); 130 interrupted;
    141 (:data:`EXIT_PIPE`, 128 + SIGPIPE) when
    stdout was closed before everything was printed (``qpwash solvers | head
    -3``): the rest of the output is dropped quietly, without a traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's last flush
        return code
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_PIPE
    except QpwashError as exc:
        print(f"qpwash: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a file or folder the command reads or writes: one line, not a traceback
        where = f": {exc.filename!s}" if exc.filename else ""
        print(f"qpwash: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("qpwash: interrupted", file=sys.stderr)
        return 130


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush of a closed pipe is quiet.

    The recipe of the Python documentation (``signal``, "Note on SIGPIPE").
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # stdout is not a file (tests capture it)
        pass
    finally:
        os.close(devnull)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
