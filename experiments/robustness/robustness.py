"""A seeded differential harness: fftcg against PIQP and Clarabel on random scenarios (issue 11).

Draws ``K`` random washout scenarios (both vestibular presets with every
parameter perturbed by up to +-20 %, head offset 0-1.5 m, dt 0.005-0.02 s,
``Q`` and ``R`` each over three decades, pitch-angle, velocity and
displacement limits from tight to none, random, random-attitude and builtin
rides, N log-uniform in ``[n_min, n_max]``), solves each with ``fftcg`` and
``fftcg_stored`` (operator form) and ``piqp``, ``clarabel`` (lifted form)
through :func:`qpwash.pipeline.solve`, and writes

* ``OUT/agreement.csv``: one row per (case, solver): status, recomputed cost,
  relative cost difference to the best answer of the case, limit excess,
  times, the pipeline's certificate fields where the outcome has one;
* ``OUT/summary.md``: the counts, the disagreements, generated from the table;
* ``CASES/<case>.toml``: every case where a reference is ``optimal`` and an
  fftcg variant is not, or where an ``optimal`` fftcg's cost differs from the
  best reference's by more than ``1e-6`` relative, as a scenario file that
  ``qpwash solve`` reproduces.

Usage::

    python experiments/robustness/robustness.py --K 12 --seed 0 --n-min 1000 --n-max 20000 --time-limit 60
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from qpwash.certificate import Certificate
from qpwash.pipeline import SolveOutcome, solve
from qpwash.scenario import scenario_from_dict
from qpwash.vestibular import vestibular_preset

__all__ = ["SOLVERS", "agreement", "draw_scenario", "run", "solve_case", "write_case"]

SOLVERS: tuple[tuple[str, str], ...] = (
    ("fftcg", "operator"),
    ("fftcg_stored", "operator"),
    ("piqp", "lifted"),
    ("clarabel", "lifted"),
)
"""(backend, form) of every solve; the last two are the references."""
FFTCG = ("fftcg", "fftcg_stored")
REFERENCES = ("piqp", "clarabel")
AGREEMENT_REL = 1e-6
"""Largest accepted relative cost difference between an optimal fftcg and the best reference."""
FEASIBLE_REL = 1e-6
"""Largest relative limit excess of an answer that may count as the best of a case."""
CERTIFICATE_FIELDS = tuple(f.name for f in dataclasses.fields(Certificate))
"""The certificate's figures copied into every row (``cert_<name>``)."""
_BUILTINS = ("doublet-pitch", "surge-ramp", "pitch-surge")


def draw_scenario(rng: np.random.Generator, n_min: int, n_max: int) -> dict[str, Any]:
    """One random scenario as the dictionary of a scenario file (see the module docstring)."""
    dt = float(np.round(rng.uniform(0.005, 0.02), 3))
    N = int(np.exp(rng.uniform(math.log(n_min), math.log(n_max))))
    preset = str(rng.choice(["telban-cardullo", "reid-nahon"]))
    base = vestibular_preset(preset)
    vestibular: dict[str, Any] = {"preset": preset}
    for f in dataclasses.fields(base):
        value = float(getattr(base, f.name))
        if value != 0.0:
            vestibular[f.name] = float(f"{value * rng.uniform(0.8, 1.2):.6g}")
    simulator: dict[str, Any] = {
        "preset": "eclipse-ii",
        "head_offset": float(np.round(rng.uniform(0.0, 1.5), 3)),
        "theta_max": float(rng.choice([0.1, 0.2, 0.3, 0.5, math.inf])),
        "v_max": float(rng.choice([0.1, 0.2, 0.4, math.inf])),
        "d_max": float(rng.choice([0.02, 0.0372, 0.1, math.inf])),
    }
    kind = str(rng.choice(["random", "random-attitude", "builtin"], p=[0.4, 0.4, 0.2]))
    trajectory: dict[str, Any] = {"duration": float(f"{N * dt:.10g}")}
    seed = int(rng.integers(0, 10_000))
    if kind == "random":
        trajectory |= {
            "builtin": "random",
            "seed": seed,
            "theta_dot_rms": float(np.round(rng.uniform(0.1, 1.0), 3)),
            "a_x_rms": float(np.round(rng.uniform(0.2, 1.5), 3)),
        }
    elif kind == "random-attitude":
        trajectory |= {
            "builtin": "random-attitude",
            "seed": seed,
            "theta_rms": float(np.round(rng.uniform(0.05, 0.3), 3)),
            "a_x_rms": float(np.round(rng.uniform(0.2, 1.5), 3)),
        }
    else:
        trajectory["builtin"] = str(rng.choice(_BUILTINS))
    weights = {
        "Q": [float(f"{10 ** rng.uniform(-1.5, 1.5):.4g}") for _ in range(2)],
        "R": [float(f"{10 ** rng.uniform(-5.5, -2.5):.4g}") for _ in range(2)],
    }
    return {
        "dt": dt,
        "trajectory": trajectory,
        "vestibular": vestibular,
        "simulator": simulator,
        "weights": weights,
    }


def _row(case: str, outcome: SolveOutcome | None, solver: str, form: str, error: str = "") -> dict[str, Any]:
    row: dict[str, Any] = {"case": case, "solver": solver, "form": form}
    if outcome is None:
        return row | {"status": "error", "message": error}
    traj = outcome.trajectory
    row |= {
        "N": outcome.N,
        "status": str(outcome.status),
        "backend_status": str(outcome.backend_status),
        "iterations": outcome.iterations,
        "cost": traj.cost if traj else math.nan,
        "excess_rel": traj.max_violation_rel if traj else math.nan,
        "dual_residual": outcome.residuals.dual if outcome.residuals else math.nan,
        "duality_gap": outcome.residuals.gap if outcome.residuals else math.nan,
        "solve_time_s": outcome.solve_time_s,
        "message": outcome.message,
    }
    certificate = getattr(outcome, "certificate", None)
    if certificate is not None:
        for name in CERTIFICATE_FIELDS:
            row[f"cert_{name}"] = getattr(certificate, name, None)
    return row


def solve_case(
    case: str, data: dict[str, Any], accuracy: str = "high", time_limit_s: float | None = None
) -> list[dict[str, Any]]:
    """Solve one scenario with every backend of :data:`SOLVERS`; one row each (never raises)."""
    scenario = scenario_from_dict(data)
    rows = []
    for solver, form in SOLVERS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                outcome = solve(scenario, solver, form, accuracy, time_limit_s=time_limit_s)
        except Exception as exc:  # a harness records failures, it does not stop on them
            rows.append(_row(case, None, solver, form, f"{type(exc).__name__}: {exc}"))
            continue
        rows.append(_row(case, outcome, solver, form))
    return rows


def agreement(table: pd.DataFrame) -> pd.DataFrame:
    """Add ``best_cost``, ``rel_diff`` (to the best) and ``flag`` (a disagreement) to the rows of every case.

    The best answer of a case is the lowest cost among its ``optimal`` rows
    whose limit excess is at most :data:`FEASIBLE_REL`; a case without one has
    no best and no relative difference. ``flag`` marks an fftcg row that is not
    ``optimal`` where a reference is, or an ``optimal`` fftcg row more than
    :data:`AGREEMENT_REL` (relative) from the best reference.
    """
    table = table.copy()
    for column in ("cost", "excess_rel"):
        if column not in table:
            table[column] = math.nan
    good = (table["status"] == "optimal") & (table["excess_rel"] <= FEASIBLE_REL)
    best = table[good].groupby("case")["cost"].min()
    table["best_cost"] = table["case"].map(best)
    table["rel_diff"] = (table["cost"] - table["best_cost"]) / table["best_cost"].abs().clip(lower=1e-300)
    ref_rows = table[good & table["solver"].isin(REFERENCES)]
    ref_best = ref_rows.groupby("case")["cost"].min()
    ref_solved = table["case"].isin(ref_best.index)
    fft = table["solver"].isin(FFTCG)
    vs_ref = (table["cost"] - table["case"].map(ref_best)) / table["case"].map(ref_best).abs().clip(
        lower=1e-300
    )
    table["flag"] = fft & ref_solved & ((table["status"] != "optimal") | (vs_ref.abs() > AGREEMENT_REL))
    return table


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def write_case(path: Path, data: dict[str, Any], note: str) -> None:
    """Write ``data`` as a scenario TOML file (``qpwash solve PATH`` reproduces it)."""
    lines = [f"# {line}" for line in note.splitlines()]
    lines += [f"{key} = {_toml_value(value)}" for key, value in data.items() if not isinstance(value, dict)]
    for section, table in data.items():
        if isinstance(table, dict):
            lines += ["", f"[{section}]"]
            lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def _summary(table: pd.DataFrame, args: argparse.Namespace, elapsed: float) -> str:
    lines = [
        "# fftcg robustness: agreement with PIQP and Clarabel",
        "",
        f"`python experiments/robustness/robustness.py --K {args.K} --seed {args.seed} --n-min {args.n_min} "
        f"--n-max {args.n_max} --accuracy {args.accuracy} --time-limit {args.time_limit:g}`: "
        f"{table['case'].nunique()} scenarios, "
        f"{elapsed:.0f} s. Generated from `agreement.csv`.",
        "",
        "## Statuses",
        "",
        table.pivot_table(index="solver", columns="status", values="case", aggfunc="count", fill_value=0)
        .reset_index()
        .to_markdown(index=False),
        "",
        "## Cost against the best optimal answer of each case",
        "",
    ]
    stats = []
    for solver, group in table.groupby("solver", sort=False):
        rel = group["rel_diff"].abs().dropna()
        stats.append(
            {
                "solver": solver,
                "cases with a best": int(rel.size),
                "max abs rel diff": f"{rel.max():.2e}" if rel.size else "-",
                "median abs rel diff": f"{rel.median():.2e}" if rel.size else "-",
                "max excess": f"{group['excess_rel'].max():.2e}",
                "median time [s]": f"{group['solve_time_s'].median():.3g}",
            }
        )
    lines += [pd.DataFrame(stats).to_markdown(index=False), "", "## Disagreements (fftcg)", ""]
    flagged = table[table["flag"]]
    if flagged.empty:
        lines.append(
            "None: wherever a reference is `optimal`, both fftcg variants are `optimal` and within "
            f"{AGREEMENT_REL:g} (relative) of the best reference's cost."
        )
    else:
        cols = ["case", "solver", "N", "status", "cost", "best_cost", "rel_diff", "message"]
        lines.append(flagged[[c for c in cols if c in flagged]].to_markdown(index=False))
    no_ref = sorted(
        set(table["case"])
        - set(table[table["solver"].isin(REFERENCES) & (table["status"] == "optimal")]["case"])
    )
    lines += ["", f"Cases where no reference is `optimal`: {', '.join(no_ref) if no_ref else 'none'}."]
    if "cert_stationarity_rel" in table:
        from qpwash.solvers import get_profile

        eps = get_profile(args.accuracy).eps_abs
        mine = table[table["solver"].str.startswith("fftcg") & (table["status"] == "optimal")]
        gap = np.minimum(mine["cert_gap_rel"].astype(float), mine["cert_bound_gap_rel"].astype(float))
        ok = (
            (mine["cert_excess_rel"].astype(float) <= eps)
            & (mine["cert_stationarity_rel"].astype(float) <= eps)
            & (gap <= eps)
        )
        lines += [
            "",
            "## Certificates of fftcg's `optimal` answers",
            "",
            f"{int(ok.sum())} of {len(mine)} confirmed by their own certificate (`qpwash/certificate.py`: "
            f"relative excess, relative dual residual and relative gap all <= {eps:g}); largest relative "
            f"dual residual {mine['cert_stationarity_rel'].astype(float).max():.2e}, largest relative gap "
            f"{gap.max():.2e}, largest certified bound gap "
            f"{mine['cert_bound_gap_rel'].astype(float).max():.2e}.",
        ]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> pd.DataFrame:
    """Draw, solve and judge ``args.K`` cases; write the table, the summary and the cases."""
    rng = np.random.default_rng(args.seed)
    out, cases_dir = Path(args.out), Path(args.cases)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    drawn: dict[str, dict[str, Any]] = {}
    t0 = time.perf_counter()
    table = pd.DataFrame()
    for k in range(args.K):
        case = f"s{args.seed}-{k:03d}"
        data = draw_scenario(rng, args.n_min, args.n_max)
        drawn[case] = data
        rows += solve_case(case, data, args.accuracy, args.time_limit)
        if args.verbose:
            last = rows[-len(SOLVERS) :]
            print(case, [(r["solver"], r["status"], f"{r.get('cost', math.nan):.8g}") for r in last])
        table = agreement(pd.DataFrame(rows))
        table.to_csv(out / "agreement.csv", index=False)  # after every case: a cut run keeps its rows
    for case in sorted(set(table.loc[table["flag"], "case"])):
        bad = table[(table["case"] == case)]
        note = f"robustness case {case} (--seed {args.seed}, --accuracy {args.accuracy}):\n" + "\n".join(
            f"{r.solver}: {r.status}, J = {r.cost:.10g}" for r in bad.itertuples()
        )
        write_case(cases_dir / f"{case}.toml", drawn[case], note)
    (out / "summary.md").write_text(_summary(table, args, time.perf_counter() - t0))
    return table


def main(argv: list[str] | None = None) -> None:
    """Command line: see the module docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--K", type=int, default=40, help="number of random scenarios")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws")
    p.add_argument("--n-min", type=int, default=1000, help="smallest N (log-uniform draw)")
    p.add_argument("--n-max", type=int, default=20000, help="largest N")
    p.add_argument("--accuracy", default="high", help="accuracy profile of every solve")
    p.add_argument("--time-limit", type=float, default=60.0, help="time limit of every solve [s]")
    p.add_argument("--out", default="results/robustness", help="folder of agreement.csv and summary.md")
    p.add_argument("--cases", default="experiments/robustness/cases", help="folder of the disagreeing cases")
    p.add_argument("-v", "--verbose", action="store_true", help="print each case as it is solved")
    run(p.parse_args(argv))


if __name__ == "__main__":
    main()
