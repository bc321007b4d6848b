"""Subcommands ``qpwash run``, ``qpwash report`` and ``qpwash recommend``."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any

from ..cli import UsageError, check_output_folder, json_text

__all__ = ["register"]


def _cmd_run(args: argparse.Namespace) -> int:
    from .execute import check_same_grid, run_grid
    from .grid import load_grid
    from .jobs import SolveJob

    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    out = Path(args.out)
    if args.dask is not None and not args.dask.strip():
        raise UsageError("--dask needs a scheduler address, e.g. tcp://host:8786")
    grid = load_grid(args.grid)
    check_output_folder(out, "--out")
    if not args.force:
        check_same_grid(grid, out)
    # SIGTERM unwinds like Ctrl-C, so that the runs in flight are killed and the table written.
    signal.signal(signal.SIGTERM, _interrupt)
    known = {f"{j.solver}:{j.form}" for j in grid.jobs if isinstance(j, SolveJob)}
    for name in args.rerun or ():
        if name not in known and name not in {k.split(":")[0] for k in known}:
            raise UsageError(
                f"--rerun {name!r}: the grid has no such backend; it has {', '.join(sorted(known))}"
            )
    summary = run_grid(
        grid,
        out,
        jobs=args.jobs,
        dask=args.dask,
        progress=not args.no_progress,
        rerun=args.rerun or (),
        force=args.force,
    )
    print(f"{grid.name}: {summary.line()}")
    if summary.table is not None:
        print(f"wrote {summary.table} and {summary.table.with_suffix('.parquet')}")
    return 1 if summary.lost else 0


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _cmd_report(args: argparse.Namespace) -> int:
    from .report import write_report

    directory = Path(args.directory)
    if not directory.is_dir():
        raise UsageError(f"{str(directory)!r} is not a results directory")
    check_output_folder(directory, "DIR")  # the report and its plots are written there
    path = write_report(directory)
    print(f"wrote {path}")
    return 0


def _cmd_recommend(args: argparse.Namespace) -> int:
    if args.online:
        return _recommend_online(args)
    from .recommend import default_results_dirs, recommend

    if args.N is None:
        raise UsageError(
            "--N is required (the ride length in samples), or --online with --horizon and --deadline"
        )
    if not args.N >= 2:
        raise UsageError(f"--N must be >= 2, got {args.N}")
    if not (0 < args.min_success <= 1):
        raise UsageError(f"--min-success must be in (0, 1], got {args.min_success}")
    dirs = _results_dirs(args.results) or default_results_dirs()
    choice = recommend(dirs, N=args.N, accuracy=args.accuracy or "mid", min_success=args.min_success)
    if args.json:
        print(json_text(choice.as_dict()))  # standard JSON: a missing figure is null
    else:
        print(choice.text())
    return 0 if choice.best is not None else 1


def _results_dirs(given: list[str] | None) -> list[Path]:
    """``--results`` folders, each checked to be one."""
    dirs = [Path(d) for d in given or ()]
    for d in dirs:
        if not d.is_dir():
            raise UsageError(f"--results {str(d)!r} is not a results directory")
    return dirs


def _recommend_online(args: argparse.Namespace) -> int:
    from .recommend_online import default_mpc_dirs, recommend_online

    if args.horizon is None or args.deadline is None:
        raise UsageError("--online needs --horizon H and --deadline S (seconds)")
    dirs = _results_dirs(args.results) or default_mpc_dirs()
    choice = recommend_online(
        dirs, horizon_s=args.horizon, deadline_s=args.deadline, accuracy=args.accuracy, rides=args.ride
    )
    print(json_text(choice.as_dict()) if args.json else choice.text())
    return 0 if choice.best is not None and choice.best.meets else 1


def register(sub: Any) -> None:
    """Add ``run``, ``report`` and ``recommend`` to the ``qpwash`` subcommands."""
    p = sub.add_parser(
        "run",
        help="run an experiment grid (scenarios x N x solvers x accuracy x repeats)",
        description=(
            "Run every combination of GRID.toml, each in its own process with the grid's time and "
            "memory limits enforced; a crash, time-out or out-of-memory is that row's status and the "
            "grid goes on. Resumable: rows already in DIR/journal.jsonl are skipped. Writes "
            "DIR/results.csv and DIR/results.parquet."
        ),
    )
    p.add_argument("grid", metavar="GRID.toml", help="grid file (the studies: experiments/README.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="K",
        help="runs at a time on this machine (default 1: timings need a quiet machine)",
    )
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="send the runs to a running dask.distributed scheduler, e.g. tcp://host:8786",
    )
    p.add_argument(
        "--rerun",
        action="append",
        metavar="NAME[:FORM]",
        help="run this backend's jobs again although they are recorded (repeatable)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into DIR although it holds another grid's results (their journals are merged)",
    )
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "report",
        help="write DIR/report.md and PNG plots from DIR's results table",
        description=(
            "Generate a Markdown report and PNG plots from the results table of DIR alone: success "
            "rates and shifted geometric means per backend and profile, time and memory against N "
            "with fitted slopes, or, for a Table 1 grid, the measured exponents beside the paper's."
        ),
    )
    p.add_argument("directory", metavar="DIR", help="output directory of qpwash run")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser(
        "recommend",
        help="the fastest backend that succeeded reliably at a size and accuracy",
        description=(
            "Pick, from recorded results, the fastest backend and form that succeeded reliably at "
            "the requested N and accuracy, interpolating between the nearest recorded sizes "
            "(log-log) and saying so; prints the figures behind the choice."
        ),
    )
    p.add_argument("--N", type=int, default=None, help="ride length in samples (N = duration / dt)")
    p.add_argument(
        "--accuracy",
        default=None,
        metavar="PROFILE",
        help="low, mid or high (default mid; with --online: every profile recorded)",
    )
    p.add_argument(
        "--online",
        action="store_true",
        help="from mpc results: the backend whose every step at --horizon H took at most --deadline S",
    )
    p.add_argument(
        "--horizon", type=float, default=None, metavar="H", help="with --online: window length [s]"
    )
    p.add_argument(
        "--deadline", type=float, default=None, metavar="S", help="with --online: step deadline [s]"
    )
    p.add_argument(
        "--ride",
        action="append",
        metavar="NAME",
        help="with --online: judge on this ride (repeatable; default: the rides every backend ran)",
    )
    p.add_argument(
        "--results",
        action="append",
        metavar="DIR",
        help="results directory (repeatable; default: the solver results shipped in results/)",
    )
    p.add_argument(
        "--min-success",
        type=float,
        default=1.0,
        metavar="FRACTION",
        help="smallest success rate that counts as reliable (default 1.0: every recorded run)",
    )
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=_cmd_recommend)
