"""How long CasADi takes to *construct* its structured QP solvers, against N, with the structure given.

For each N (samples of the seeded random ride, scenarios/random-ride.toml) the lifted washout QP is
written stage by stage (qpwash.forms.ocp.ocp_form) in CasADi's OCP layout
(qpwash.solvers.casadi_.casadi_ocp) and handed to

* ``casadi.conic("hpipm", ...)`` with N, nx, nu, ng given (no structure detection),
* ``casadi.nlpsol("fatrop", ...)`` with ``structure_detection = "manual"`` (what the fatrop backend does),
* qpwash's own HPIPM set-up through ctypes (qpwash.solvers.hpipm_.HpipmSolver: the stage form, HPIPM's
  structs and workspace, the data copied in),

and the wall time of each construction is printed and written to a CSV (one row per N and route, as
it is measured). A route whose previous N took longer than --budget seconds is not run at larger N
(it is O(N^2)).

    python experiments/casadi/conic_construction.py --out results/casadi/construction.csv \
        | tee results/casadi/construction.log
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from pathlib import Path

from qpwash.solvers import get_profile
from qpwash.solvers.casadi_ import FatropNlp, _dm, casadi_ocp, conic_options
from qpwash.solvers.hpipm_ import HpipmSolver

from qpwash.forms import build_form
from qpwash.forms.ocp import ocp_form
from qpwash.problem import build_problem
from qpwash.runner.env import cpu_model
from qpwash.runner.gridscenario import read_scenario, scenario_at

HERE = Path(__file__).resolve().parent.parent


def hpipm_conic(layout: dict, profile) -> None:
    import casadi

    # CasADi's hpipm plugin wants nu of length N+1 (nu[N] = 0), unlike its docstring's "length N"
    options = {
        "error_on_fail": False,
        "N": layout["N"],
        "nx": layout["nx"],
        "nu": [*layout["nu"], 0],
        "ng": layout["ng"],
    }
    casadi.conic("c", "hpipm", {"h": _dm(layout["H"]).sparsity(), "a": _dm(layout["A"]).sparsity()}, options)


def fatrop_nlp(layout: dict, profile) -> None:
    FatropNlp(layout, conic_options("fatrop", profile))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--N", type=int, nargs="+", default=[250, 500, 1000, 2000, 4000, 10000, 100000])
    parser.add_argument("--budget", type=float, default=120.0, help="stop a route after this [s]")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    ref = read_scenario("scenarios/random-ride.toml", HERE, "construction", {})
    profile = get_profile("mid")
    routes = {"casadi.conic(hpipm)": hpipm_conic, "casadi.nlpsol(fatrop)": fatrop_nlp}
    stopped: set[str] = set()
    writer = None
    if args.out is not None:  # one row at a time: a stopped run keeps what it measured
        args.out.parent.mkdir(parents=True, exist_ok=True)
        handle = args.out.open("w", newline="", encoding="utf-8")
        writer = csv.DictWriter(handle, fieldnames=["N", "route", "construct_s", "cpu", "load_avg_1m"])
        writer.writeheader()

    def record(N: int, route: str, seconds: float) -> None:
        row = {"N": N, "route": route, "construct_s": seconds}
        print(row, flush=True)
        if writer is not None:
            writer.writerow({**row, "cpu": cpu_model(), "load_avg_1m": os.getloadavg()[0]})
            handle.flush()

    for N in args.N:
        lifted = build_form(build_problem(scenario_at(ref, N)), "lifted")
        t0 = time.perf_counter()
        ocp = ocp_form(lifted)
        solver = HpipmSolver(ocp, profile)
        solver.load(ocp)
        record(N, "qpwash hpipm (ctypes)", time.perf_counter() - t0)
        if set(routes) <= stopped:
            continue
        layout = casadi_ocp(ocp)
        for name, build in routes.items():
            if name in stopped:
                continue
            t0 = time.perf_counter()
            build(layout, profile)
            elapsed = time.perf_counter() - t0
            record(N, name, elapsed)
            if elapsed > args.budget:
                stopped.add(name)


if __name__ == "__main__":
    main()
