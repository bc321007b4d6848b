"""Subcommand ``qpwash mpc``: the washout over a receding horizon, with per-step latencies."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from .cli import (
    EXIT_FAILED,
    UsageError,
    add_duration_option,
    check_output_folder,
    created_note,
    read_scenario,
    write_atomic,
    write_json,
)

__all__ = ["register"]


def _cmd_mpc(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from .mpc import MPCSettings, check_window_form, run_mpc, run_mpc6
    from .scenario6 import Scenario6
    from .solvers import get_backend, get_profile, preferred_form, resolve_form
    from .trajectory import CSV_COLUMNS

    out_csv = Path(args.output)
    if out_csv.suffix.lower() != ".csv":
        raise UsageError(f"-o/--output must end in .csv, got {str(out_csv)!r}")
    if out_csv.is_dir():
        raise UsageError(f"-o/--output {str(out_csv)!r} is a directory")
    settings = MPCSettings(
        horizon_s=args.horizon,
        every=args.every,
        preview=args.preview,
        deadline_s=_deadline(args.deadline),
        relinearise=_relinearise(args.relinearise),
    )
    backend = get_backend(args.solver)
    form = resolve_form(backend, preferred_form(backend) if args.form is None else args.form)
    check_window_form(args.solver, form)
    get_profile(args.accuracy)
    scenario = read_scenario(args.scenario, args.duration)
    problem = None
    if isinstance(scenario, Scenario6):
        from .sixdof import build_problem6

        problem = build_problem6(scenario)
    created = check_output_folder(out_csv.parent, "-o/--output")
    if problem is not None:
        result = run_mpc6(problem, args.solver, form, args.accuracy, settings, offline=not args.no_offline)
    else:
        assert not isinstance(scenario, Scenario6)
        result = run_mpc(scenario, args.solver, form, args.accuracy, settings, offline=not args.no_offline)
    summary = result.summary()
    summary["scenario"] = str(args.scenario)
    traj = result.trajectory
    frame = pd.DataFrame({name: np.asarray(col) for name, col in traj.columns().items()})
    if problem is None:  # a six-DOF trajectory orders its own columns
        frame = frame[list(CSV_COLUMNS)]
    write_atomic(out_csv, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.15g"))
    out_json = out_csv.with_suffix(".json")
    write_json(out_json, summary)
    lat = summary["step_latency_s"]
    ratio = summary["J_ratio"]
    print(
        f"{args.solver} ({result.form}, {result.accuracy}), horizon {settings.horizon_s:g} s, every "
        f"{settings.every}, preview {settings.preview}: {result.steps} steps, J_mpc = {traj.cost:.10g}"
        + (f", J_offline = {result.J_offline:.10g} (ratio {ratio:.6g})" if math.isfinite(ratio) else "")
        + f"; step latency median {1e3 * lat['median']:.3g} ms, p99 {1e3 * lat['p99']:.3g} ms, "
        f"{_misses(summary)}; emitted excess {result.emitted_excess_rel:.1e}"
        + (f", exact legs' excess {summary['leg_excess_m']:.1e} m" if summary.get("legs") else "")
        + f", {result.fallbacks} fallback step(s)"
    )
    print(f"wrote {out_csv} and {out_json}{created_note(out_csv.parent, created)}")
    legs_over = bool(summary.get("leg_excess_m"))
    if result.fallbacks or result.misses or result.emitted_excess_rel > 0 or legs_over:
        why = ", ".join(f"{k}: {v}" for k, v in summary["fallback_reasons"].items())
        print(
            f"qpwash: warning: {result.fallbacks} step(s) fell back to the previous plan"
            + (f" ({why})" if why else "")
            + f", {result.misses} missed the deadline and applied the previous plan; "
            f"emitted excess {result.emitted_excess_rel:.1e}"
            + (f", exact legs {summary['leg_excess_m']:.1e} m beyond the stroke" if legs_over else "")
            + f"; exit status {EXIT_FAILED}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return 0


def _deadline(text: str | None) -> float | None:
    """``--deadline``: seconds > 0, ``none`` (wait for every solve: inf), or absent (the control period)."""
    if text is None:
        return None
    if text.strip().lower() == "none":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"--deadline must be a number of seconds > 0 or 'none', got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise UsageError(f"--deadline must be a number of seconds > 0 or 'none', got {text!r}")
    return value


def _relinearise(text: str) -> int:
    """``--relinearise``: an integer in 0 .. MAX_RELINEARISE."""
    from .mpc import MAX_RELINEARISE

    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_RELINEARISE:
        raise UsageError(f"--relinearise must be an integer in 0..{MAX_RELINEARISE}, got {text!r}")
    return value


def _misses(summary: dict[str, Any]) -> str:
    """How the steps met their deadline, in words."""
    deadline = summary["deadline_s"]
    if deadline is None or not math.isfinite(deadline):
        over, budget = summary["over_budget_steps"], 1e3 * summary["budget_s"]
        return f"no deadline ({over} steps over the {budget:.3g} ms period)"
    return f"{summary['deadline_misses']} deadline misses ({1e3 * deadline:.3g} ms deadline)"


def register(sub: Any) -> None:
    """Add ``mpc`` to the ``qpwash`` subcommands."""
    p = sub.add_parser(
        "mpc",
        help="run the washout online over a receding horizon, with per-step latencies",
        description=(
            "At every control step (every K samples) solve the washout QP over the window [k, k + H] from "
            "the current vestibular and platform states, apply the first K inputs and carry the states. "
            "Windows that end before the ride does require the platform at rest in velocity after their "
            "last input (so the previous plan shifted is always feasible). Writes the closed-loop "
            "trajectory to OUT.csv (the columns of qpwash solve) and to OUT.json the closed-loop and "
            "offline J, limit excess, per-step latency (median, p95, p99, max), deadline misses, "
            "iterations and warm starts. On a hexapod or a cylinder the pairs the coupled rows read are one "
            "window, the legs linearised about the previous plan shifted, and every emitted pose's exact "
            "legs are checked against the stroke."
        ),
        epilog=(
            "Exit status: 0 when every step's plan was solved, checked and in time; 1 when a step fell "
            "back to its previous plan, missed its deadline, or an emitted input or state exceeded a "
            "limit (files still written); 2 for bad input. What is emitted is within every limit "
            "exactly: backends other than fftcg solve each window within the limits less their "
            "tolerance, and every plan is checked whole before it is accepted."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument("--solver", required=True, metavar="NAME")
    p.add_argument("--form", default=None, metavar="FORM", help="condensed or lifted (default: preferred)")
    p.add_argument("--accuracy", default="mid", metavar="PROFILE", help="low, mid or high (default mid)")
    p.add_argument("--horizon", type=float, required=True, metavar="SECONDS", help="window length H [s]")
    p.add_argument("--every", type=int, default=1, metavar="K", help="control period in samples (default 1)")
    p.add_argument("--preview", default="perfect", choices=("perfect", "hold"), help="ride over the window")
    p.add_argument("--no-offline", action="store_true", help="skip the offline solve of the whole ride")
    p.add_argument(
        "--deadline",
        default=None,
        metavar="S",
        help=(
            "deadline of a step [s] (default: the control period K dt): a step that takes longer applies "
            "the previous plan's next inputs and counts as a miss; 'none' waits for every solve"
        ),
    )
    p.add_argument(
        "--relinearise",
        default="0",
        metavar="K",
        help=(
            "on a hexapod: up to K more linearisations of the legs per step, about the step's own plan, "
            "while it breaks the exact legs (default 0: one per step, about the previous plan shifted)"
        ),
    )
    add_duration_option(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv")
    p.set_defaults(func=_cmd_mpc)
