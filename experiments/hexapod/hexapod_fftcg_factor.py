"""Time one coupled Riccati factorisation and solve of fftcg on the hexapod ride (issue 13).

    python experiments/hexapod/hexapod_fftcg_factor.py 100000 [results/hexapod/fftcg/factor.json]

Builds the random six-DOF ride with the generic hexapod and the cylinder
(``experiments/scenarios/hexapod-random6-qp.toml``) at N samples, random barrier
weights on every row (multipliers whose ``z_l/s_l + z_h/s_h`` are uniform in
[0, 10] at rest), and times the factor of the coupled pairs' Newton matrix
(:class:`qpwash.solvers.ipm.riccati.RiccatiFactor`, every gain stored, as
``fftcg_stored`` does; the barrier weights computed from the iterate, as the
interior point does) and its solve, after one warm-up of each. Prints and
optionally writes the medians of 3 (wall clock) and the minima (CPU time).
Revisions before ``solvers/ipm`` have their own version of this script.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from qpwash.solvers.ipm.loop import prepare, stages_of
from qpwash.solvers.ipm.riccati import RiccatiFactor, stage_model
from qpwash.solvers.ipm.rows import Rows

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
    stages = stages_of(build_form(problem, "operator"))
    prepare(stages)
    rows, model = Rows(stages), stage_model(stages)
    rng = np.random.default_rng(0)
    u = np.zeros((problem.n, stages.m))
    s_l, s_h = rows.slacks(u)
    sig = np.where(rows.active, rng.uniform(0.0, 10.0, rows.shape), 0.0)
    z_l, z_h = 0.5 * sig * s_l, 0.5 * sig * s_h
    two_r = np.concatenate([2.0 * np.asarray(op.R) for op in stages.pairs])
    weights = rows.barrier_weights(u, z_l, z_h, two_r, None)
    d_in, w_state = weights(0, problem.n)
    r = rng.standard_normal((problem.n, model.m))
    factor_s, solve_s, factor_cpu, solve_cpu = [], [], [], []
    for i in range(4):
        t, c = time.perf_counter(), time.process_time()
        factor = RiccatiFactor(model, d_in, w_state)
        t1, c1 = time.perf_counter(), time.process_time()
        factor.solve(r)
        t2, c2 = time.perf_counter(), time.process_time()
        if i:
            factor_s.append(t1 - t)
            solve_s.append(t2 - t1)
            factor_cpu.append(c1 - c)
            solve_cpu.append(c2 - c1)
    result = {
        "N": N,
        "n_z": model.n_z,
        "m": model.m,
        "rows_per_sample": rows.n_cols,
        "factor_s": statistics.median(factor_s),
        "solve_s": statistics.median(solve_s),
        "factor_us_per_sample": 1e6 * statistics.median(factor_s) / problem.n,
        "solve_us_per_sample": 1e6 * statistics.median(solve_s) / problem.n,
        "factor_cpu_us_per_sample_min": 1e6 * min(factor_cpu) / problem.n,
        "solve_cpu_us_per_sample_min": 1e6 * min(solve_cpu) / problem.n,
        "load_avg_1m": __import__("os").getloadavg()[0],
    }
    print(json.dumps(result, indent=1))
    if len(sys.argv) > 2:
        Path(sys.argv[2]).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
