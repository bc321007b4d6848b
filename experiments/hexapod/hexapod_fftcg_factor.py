"""Time one coupled Riccati factorisation and solve of fftcg on the hexapod ride (issue 13).

    python experiments/hexapod/hexapod_fftcg_factor.py 100000 [results/hexapod/fftcg/factor.json]

Builds the random six-DOF ride with the generic hexapod and the cylinder
(``experiments/scenarios/hexapod-random6-qp.toml``) at N samples, random barrier
weights on every row, and times :class:`qpwash.solvers.riccati_coupled.CoupledRiccati`
(the gains stored into arrays allocated once, as the interior point does) and
its solve, after one warm-up of each. Prints and optionally writes the medians of 3.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from qpwash.solvers.fftcg_coupled import _Rows, joint_model
from qpwash.solvers.riccati_coupled import CoupledRiccati

from qpwash.forms import build_form
from qpwash.pipeline import reduce
from qpwash.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Time the factor and the solve at the N given on the command line."""
    N = int(sys.argv[1])
    data = tomllib.loads((ROOT / "scenarios/hexapod-random6-qp.toml").read_text())
    data["trajectory"]["duration"] = N * data["dt"]
    problem = reduce(scenario_from_dict(data, base_dir=ROOT / "scenarios"))
    form = build_form(problem, "operator")
    rows = _Rows(list(form.parts), problem.coupling, problem.pairs, problem.n, problem.dt)
    model = joint_model(list(form.parts), rows.pose_source)
    rng = np.random.default_rng(0)
    weights = rows.split_weights(np.where(rows.active, rng.uniform(0.0, 10.0, rows.shape), 0.0))
    store = (np.empty((problem.n, model.m, model.n_z)), np.empty((problem.n, model.m, model.m)))
    r = rng.standard_normal((problem.n, model.m))
    out = np.empty_like(r)
    factor_s, solve_s = [], []
    for i in range(4):
        t = time.perf_counter()
        factor = CoupledRiccati(model, *weights, store=store)
        t1 = time.perf_counter()
        factor.solve(r, out)
        t2 = time.perf_counter()
        if i:
            factor_s.append(t1 - t)
            solve_s.append(t2 - t1)
    result = {
        "N": N,
        "n_z": model.n_z,
        "m": model.m,
        "rows_per_sample": rows.shape[1],
        "factor_s": statistics.median(factor_s),
        "solve_s": statistics.median(solve_s),
        "factor_us_per_sample": 1e6 * statistics.median(factor_s) / problem.n,
        "solve_us_per_sample": 1e6 * statistics.median(solve_s) / problem.n,
        "load_avg_1m": __import__("os").getloadavg()[0],
    }
    print(json.dumps(result, indent=1))
    if len(sys.argv) > 2:
        Path(sys.argv[2]).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
