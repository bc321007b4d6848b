"""``qpwash compare SCENARIO.toml -o DIR``: QP against the LQR and classical washout.

Writes ``DIR/qp.csv``, ``DIR/lqr.csv``, ``DIR/classical.csv`` (the columns of
``qpwash solve``), ``DIR/summary.json`` (metrics per method, tuning trials,
ratios of J) and ``DIR/compare.png`` (the four panels of Cho et al., Figs. 3-5).
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..trajectory import Trajectory

__all__ = ["OUTPUT_FILES", "register"]

OUTPUT_FILES = ("qp.csv", "lqr.csv", "classical.csv", "summary.json", "compare.png")
"""What ``qpwash compare`` writes into DIR."""


def _write_csv(path: Path, trajectory: Trajectory) -> None:
    import numpy as np
    import pandas as pd

    from ..cli import write_atomic
    from ..trajectory import CSV_COLUMNS

    frame = pd.DataFrame({name: np.asarray(col) for name, col in trajectory.columns().items()})
    frame = frame[list(CSV_COLUMNS)]
    write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.15g"))


def _cmd_compare(args: argparse.Namespace) -> int:
    from ..cli import (
        EXIT_FAILED,
        UsageError,
        check_output_folder,
        created_note,
        read_scenario,
        write_atomic,
        write_json,
        writing_into,
    )
    from ..scenario6 import Scenario6
    from ..solvers import get_backend, get_profile, preferred_form, resolve_form
    from .compare import compare
    from .figure import comparison_figure

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UsageError(f"-o/--output {str(out)!r} exists and is not a directory")
    if args.time_limit is not None and not args.time_limit > 0:
        raise UsageError(f"--time-limit must be > 0, got {args.time_limit}")
    # Validate everything before any work or any write.
    backend = get_backend(args.solver)
    form = preferred_form(backend) if args.form is None else args.form
    resolve_form(backend, form)
    profile = get_profile(args.accuracy)
    scenario = read_scenario(args.scenario, args.duration)
    if isinstance(scenario, Scenario6):
        return _compare6(
            args, scenario, form, profile.time_limit_s if args.time_limit is None else args.time_limit
        )
    created = check_output_folder(out, "-o/--output")

    time_limit = profile.time_limit_s if args.time_limit is None else args.time_limit
    result = compare(scenario, solver=args.solver, form=form, accuracy=args.accuracy, time_limit_s=time_limit)
    summary = result.summary()
    summary["scenario"] = str(args.scenario)
    trajectories = result.trajectories()
    title = f"{scenario.name}: real motion, QP ({args.solver}), tuned LQR and classical washout"
    with writing_into(out, created, OUTPUT_FILES):
        out.mkdir(parents=True, exist_ok=True)
        for name, trajectory in trajectories.items():
            _write_csv(out / f"{name}.csv", trajectory)
        write_json(out / "summary.json", summary)
        write_atomic(
            out / "compare.png",
            lambda tmp: comparison_figure(trajectories, scenario.limits, tmp, title=title),
        )
    methods: dict[str, Any] = summary["methods"]
    for name in ("qp", "lqr", "classical"):
        m = methods[name]["metrics"]
        if m is None:
            continue
        trials = {"lqr": summary["tuning_trials"]["lqr"], "classical": summary["tuning_trials"]["classical"]}
        extra = f", {trials[name]} tuning trials" if name in trials else f", status {methods[name]['status']}"
        print(f"{name:<9} J = {m['cost']:.6g}, max relative violation {m['max_violation_rel']:.1e}{extra}")
    qp = result.qp
    if qp.trajectory is None:
        print(
            f"qpwash: error: {args.solver} returned no solution ({qp.native_status}); "
            f"wrote the baselines only to {out}{created_note(out, created)}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    mark = "" if result.ratios_valid else "*"
    ratios = {k: "n/a (J_qp = 0)" if v is None else f"{v:.4g}{mark}" for k, v in summary["ratios"].items()}
    print(f"J_lqr/J_qp = {ratios['J_lqr/J_qp']}, J_classical/J_qp = {ratios['J_classical/J_qp']}")
    if not result.ratios_valid:
        print(
            f"* the QP run ({args.solver}, {qp.form}, {qp.accuracy}) is {qp.status}, not optimal: "
            "J_qp is not the optimum, so these ratios do not compare with the optimal QP washout "
            "(summary.json: ratios_valid = false)"
        )
    print(f"wrote {', '.join(str(out / f) for f in OUTPUT_FILES)}{created_note(out, created)}")
    if not result.ratios_valid:
        print(
            f"qpwash: warning: the QP run is {qp.status} (backend: {qp.native_status}), not optimal; "
            f"its J ratios are marked invalid; exit status {EXIT_FAILED}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return 0


def _to_csv(frame: Any, tmp: Path) -> None:
    frame.to_csv(tmp, index=False, float_format="%.15g")


def _figure(draw: Any, trajectories: Any, limits: Any, title: str, tmp: Path) -> None:
    draw(trajectories, limits, tmp, title=title)


def _compare6(args: argparse.Namespace, scenario: Any, form: str, time_limit: float) -> int:
    """``qpwash compare`` on a six-DOF scenario: one CSV per method, one figure per pair."""
    import numpy as np
    import pandas as pd

    from ..cli import EXIT_FAILED, check_output_folder, created_note, write_atomic, write_json, writing_into
    from .compare6 import compare6
    from .figure import comparison_figure

    out = Path(args.output)
    result = compare6(
        scenario, solver=args.solver, form=form, accuracy=args.accuracy, time_limit_s=time_limit
    )
    created = check_output_folder(out, "-o/--output")
    summary = result.summary()
    summary["scenario"] = str(args.scenario)
    trajectories = result.trajectories()
    pairs = result.problem.pairs
    names = [*(f"{n}.csv" for n in trajectories), "summary.json", *(f"compare-{pair}.png" for pair in pairs)]
    written = [out / name for name in names]
    with writing_into(out, created, names):
        out.mkdir(parents=True, exist_ok=True)
        for name, trajectory in trajectories.items():
            frame = pd.DataFrame({k: np.asarray(v) for k, v in trajectory.columns().items()})
            write_atomic(out / f"{name}.csv", partial(_to_csv, frame))
        write_json(out / "summary.json", summary)
        for pair, problem in zip(pairs, result.problem.problems, strict=True):
            parts = {name: t.part(pair) for name, t in trajectories.items()}
            title = f"{scenario.name} ({pair}, 2-DOF signs): real motion, QP ({args.solver}), LQR, classical"
            shown = {k: v for k, v in parts.items() if v is not None}
            draw = partial(comparison_figure, pair=pair)
            write_atomic(out / f"compare-{pair}.png", partial(_figure, draw, shown, problem.limits, title))
    for name in ("qp", "lqr", "classical"):
        m = summary["methods"][name]
        if m["cost"] is not None:
            scale = m.get("workspace_scale", 1.0)
            extra = f", scaled by {scale:.4g} to fit the workspace" if scale < 1.0 else ""
            tuning = m.get("workspace_tuning")
            if tuning is not None:
                gains = ", ".join(f"{k} {v:.3g}" for k, v in tuning["gains"].items() if v != 0.0)
                extra = (
                    f", re-tuned on the workspace (gains {gains}; "
                    f"J {tuning['cost_uniform_scale']:.6g} scaled as a whole by {scale:.4g})"
                )
            print(
                f"{name:<9} J = {m['cost']:.6g}, max relative violation {m['max_violation_rel']:.1e}{extra}"
            )
    ratios = summary["ratios"]
    mark = "" if result.ratios_valid else "*"
    text = {k: "n/a" if v is None else f"{v:.4g}{mark}" for k, v in ratios.items()}
    print(f"J_lqr/J_qp = {text['J_lqr/J_qp']}, J_classical/J_qp = {text['J_classical/J_qp']}")
    print(f"wrote {', '.join(str(p) for p in written)}{created_note(out, created)}")
    if result.qp.trajectory is None or not result.ratios_valid:
        print(
            f"qpwash: warning: the QP run is {result.qp.status}, not optimal; exit status {EXIT_FAILED}",
            file=sys.stderr,
        )
        return EXIT_FAILED
    return 0


def register(sub: Any) -> None:
    """Add the ``compare`` subcommand to the ``qpwash`` subparsers."""
    from ..cli import add_duration_option

    p = sub.add_parser(
        "compare",
        help="QP against the tuned LQR and classical washout on one scenario (Figs. 3-5)",
        description=(
            "Run the QP washout, the LQR optimal washout (Telban & Cardullo structure) and the "
            "classical washout (Reid & Nahon structure) on the ride of SCENARIO.toml. The LQR "
            "weights and the classical gains are tuned by a deterministic bisection until every "
            "limit holds; every method is judged by the same simulation (same J). Writes "
            "DIR/qp.csv, DIR/lqr.csv, DIR/classical.csv (the columns of qpwash solve), "
            "DIR/summary.json (J, RMSE, peak error and correlation per sensed channel, workspace "
            "use, violations, tuning trials, J ratios) and DIR/compare.png (four panels; a six-DOF "
            "scenario: one compare-PAIR.png per pair). Exit status 0 when the QP run is optimal, 1 when "
            "it is not (the outputs are written, its J ratios marked invalid), 2 for bad input; an "
            "interrupted run leaves no half-written outputs."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO.toml", help="scenario file; [lqr] and [classical] optional")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--solver", default="piqp", metavar="NAME", help="QP backend (default piqp)")
    p.add_argument(
        "--form",
        default=None,
        metavar="FORM",
        help="QP form (default: the backend's preferred form: lifted, else operator, else condensed)",
    )
    p.add_argument("--accuracy", default="high", metavar="PROFILE", help="QP accuracy profile (default high)")
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="S",
        help=(
            "time limit of the QP solve [s], enforced for every backend by killing it 10 s past it "
            "(default: the accuracy profile's, 600 s)"
        ),
    )
    add_duration_option(p)
    p.set_defaults(func=_cmd_compare)
