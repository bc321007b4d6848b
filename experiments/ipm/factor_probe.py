"""The coupled Riccati factor timed with whatever ``qpwash`` this process imports (old or new solver).

    python experiments/ipm/factor_probe.py N OUT.json

The hexapod ride of ``experiments/scenarios/hexapod-random6-qp.toml`` at ``N``
samples (three coupled pairs: 33 states, 6 inputs, 14 coupled rows), barrier
weights uniform in [0, 10] on every row (seeded), every gain stored (the
revision before ``solvers/ipm``: ``riccati_coupled.CoupledRiccati``; after it:
``ipm.riccati.RiccatiFactor``, the same weights through the rows' kernels), one
warm-up, then 5 factors and solves: medians of the wall clock and minima of the
process's CPU time, per sample.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hexapod-random6-qp.toml"


def _problem(N: int) -> Any:
    from qpwash.forms import build_form
    from qpwash.pipeline import reduce
    from qpwash.scenario import scenario_from_dict

    data = tomllib.loads(SCENARIO.read_text())
    data["trajectory"]["duration"] = N * data["dt"]
    problem = reduce(scenario_from_dict(data, base_dir=SCENARIO.parent))
    return problem, build_form(problem, "operator")


def _old(problem: Any, form: Any, sig_seed: int) -> tuple[Any, Any]:
    from qpwash.solvers.fftcg_coupled import _Rows, joint_model  # type: ignore[import-not-found]
    from qpwash.solvers.riccati_coupled import CoupledRiccati  # type: ignore[import-not-found]

    rows = _Rows(list(form.parts), problem.coupling, problem.pairs, problem.n, problem.dt)
    model = joint_model(list(form.parts), rows.pose_source)
    rng = np.random.default_rng(sig_seed)
    weights = rows.split_weights(np.where(rows.active, rng.uniform(0.0, 10.0, rows.shape), 0.0))
    store = (np.empty((problem.n, model.m, model.n_z)), np.empty((problem.n, model.m, model.m)))
    return (lambda: CoupledRiccati(model, *weights, store=store)), model


def _new(problem: Any, form: Any, sig_seed: int) -> tuple[Any, Any]:
    from qpwash.solvers.ipm.loop import prepare, stages_of
    from qpwash.solvers.ipm.riccati import RiccatiFactor, stage_model
    from qpwash.solvers.ipm.rows import Rows

    stages = stages_of(form)
    prepare(stages)
    rows, model = Rows(stages), stage_model(stages)
    rng = np.random.default_rng(sig_seed)
    u = np.zeros((problem.n, stages.m))
    s_l, s_h = rows.slacks(u)
    sig = np.where(rows.active, rng.uniform(0.0, 10.0, rows.shape), 0.0)
    two_r = np.concatenate([2.0 * np.asarray(op.R) for op in stages.pairs])
    d_in, w_state = rows.barrier_weights(u, 0.5 * sig * s_l, 0.5 * sig * s_h, two_r, None)(0, problem.n)
    return (lambda: RiccatiFactor(model, d_in, w_state)), model


def main(N: int, out: Path) -> int:
    problem, form = _problem(N)
    try:
        factor, model = _old(problem, form, 0)
        which = "riccati_coupled.CoupledRiccati"
    except (ImportError, FileNotFoundError):  # the tree has no riccati_coupled: the one interior point
        factor, model = _new(problem, form, 0)
        which = "ipm.riccati.RiccatiFactor"
    r = np.random.default_rng(1).standard_normal((problem.n, 6))
    factor().solve(r)  # warm-up
    walls, cpus, solve_walls, solve_cpus = [], [], [], []
    for _ in range(5):
        t, c = time.perf_counter(), time.process_time()
        f = factor()
        t1, c1 = time.perf_counter(), time.process_time()
        f.solve(r)
        walls.append(t1 - t)
        cpus.append(c1 - c)
        solve_walls.append(time.perf_counter() - t1)
        solve_cpus.append(time.process_time() - c1)
    n = problem.n
    summary = {
        "N": N,
        "factor": which,
        "n_z": int(model.n_z),
        "m": int(model.m),
        "factor_wall_us_per_sample_median": 1e6 * statistics.median(walls) / n,
        "factor_cpu_us_per_sample_min": 1e6 * min(cpus) / n,
        "solve_wall_us_per_sample_median": 1e6 * statistics.median(solve_walls) / n,
        "solve_cpu_us_per_sample_min": 1e6 * min(solve_cpus) / n,
        "load_avg_1m": os.getloadavg()[0],
    }
    out.write_text(json.dumps(summary) + "\n")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]), Path(sys.argv[2])))
