"""Reproducer: CasADi 3.8.2's ``conic("fatrop")`` plugin fails on a 9-stage washout QP that nlpsol solves.

The same QP (the lifted washout QP of the builtin pitch-surge ride at dt = 0.5 s: 9 samples, 106
variables, written stage by stage by qpwash.forms.ocp and qpwash.solvers.casadi_.casadi_ocp) is given

1. to ``casadi.conic("fatrop", ...)`` with the structure (N, nx, nu, ng, structure_detection
   "manual"): FATROP's log shows the objective 0 at every iteration (the plugin's objective
   callbacks report 0), the dual infeasibility only halves per iteration, the line search stalls,
   the restoration phase starts and fails CasADi's assertion ``*objective_scale==1``
   (fatrop_conic_interface.cpp); the call raises ("conic process failed");
2. to ``casadi.nlpsol("fatrop", ...)`` as ``f = 1/2 w'Hw + g'w`` with the gap rows as ``g`` and the
   same structure (what qpwash's ``fatrop`` backend does): solved in about a dozen iterations, its
   cost equal to PIQP's.

    python experiments/casadi/fatrop_conic.py          # FATROP's own logs go to stdout
"""

from __future__ import annotations

import casadi
from qpwash.solvers.casadi_ import FatropNlp, _dm, casadi_ocp, ocp_answer

from qpwash.forms import build_form
from qpwash.forms.ocp import ocp_form
from qpwash.pipeline import solve
from qpwash.problem import build_problem
from qpwash.scenario import scenario_from_dict


def main() -> None:
    scenario = scenario_from_dict(
        {
            "dt": 0.5,
            "trajectory": {"builtin": "pitch-surge", "duration": 4.0},
            "vestibular": {"preset": "telban-cardullo"},
            "simulator": {"preset": "eclipse-ii"},
            "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
        }
    )
    lifted = build_form(build_problem(scenario), "lifted")
    ocp = ocp_form(lifted)
    layout = casadi_ocp(ocp)
    data = {k: layout[k] for k in ("g", "lba", "uba", "lbx", "ubx")}
    print(f"N = {layout['N']}, nx = {layout['nx']}, nu = {layout['nu']}, {layout['H'].shape[0]} variables")

    structure = {"N": layout["N"], "nx": layout["nx"], "nu": layout["nu"], "ng": layout["ng"]}
    pattern = {"h": _dm(layout["H"]).sparsity(), "a": _dm(layout["A"]).sparsity()}
    conic = casadi.conic("c", "fatrop", pattern, {**structure, "structure_detection": "manual"})
    try:
        out = conic(h=_dm(layout["H"]), a=_dm(layout["A"]), **data)
        print("conic(fatrop):", conic.stats()["return_status"], float(out["cost"]) + ocp.constant)
    except RuntimeError as exc:
        print("conic(fatrop) raised:", str(exc).strip().splitlines()[-1])

    nlp = FatropNlp(layout, {"fatrop": {"tol": 1e-9, "print_level": 0}, "print_time": False})
    answer, stats = nlp(**data)
    x = ocp_answer(ocp, layout, answer)["x"]
    print("nlpsol(fatrop):", stats["return_status"], stats.get("iter_count"), "J =", lifted.objective(x))
    print("piqp (lifted, high): J =", solve(scenario, "piqp", "lifted", "high").trajectory.cost)


if __name__ == "__main__":
    main()
