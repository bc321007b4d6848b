"""One timed solve with whatever ``qpwash`` this process imports (a side of ``experiments/ipm/speed.py``).

    python experiments/ipm/speed_probe.py SCENARIO N SOLVER [--box] OUT.json

Builds the scenario file at ``N`` samples (its ride over ``N dt``; ``--box``: without
its hexapod and cylinder, the box six-DOF QP of the same ride), the operator form
(FFT spectra released, as the pipeline does for fftcg), compiles or loads the
backend's kernels by one solve of the same scenario at 200 samples (and the
backend's ``prepare`` where it has one), then times one call of the backend's
``solve`` (mid accuracy with a 4 h time limit, one BLAS thread): wall clock, the process's CPU time,
and the backend's own ``solve_time_s``.
"""

from __future__ import annotations

import json
import os
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

TIME_LIMIT_S = 4 * 3600.0
"""The timed solve's limit (mid's tolerances; its own 600 s limit would end loaded runs as ``time_limit``)."""


def problem_at(path: Path, N: int, box: bool) -> Any:
    from qpwash.pipeline import reduce
    from qpwash.scenario import scenario_from_dict

    data = tomllib.loads(path.read_text())
    data["trajectory"]["duration"] = N * data["dt"]
    if box:
        data["simulator"].pop("hexapod", None)
        data["simulator"].pop("cylinder", None)
    return reduce(scenario_from_dict(data, base_dir=path.parent))


def form_of(problem: Any) -> Any:
    from qpwash.forms import build_form

    form = build_form(problem, "operator")
    for part in getattr(form, "parts", (form,)):
        part.toeplitz.release()
    return form


def main(path: Path, N: int, solver: str, out: Path, box: bool) -> int:
    from qpwash.solvers import get_backend, get_profile

    backend = get_backend(solver)
    assert backend.solve is not None
    # mid, without its 600 s wall-clock limit: on a loaded machine the limit cuts a timed solve short
    profile = replace(get_profile("mid"), time_limit_s=TIME_LIMIT_S)
    backend.solve(form_of(problem_at(path, 200, box)), profile)  # compiled (or loaded) before the clock
    form = form_of(problem_at(path, N, box))
    prepare = getattr(backend, "prepare", None)
    if prepare is not None:
        prepare(form)
    t0, c0 = time.perf_counter(), time.process_time()
    result = backend.solve(form, profile)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    summary = {
        "scenario": str(path),
        "N": N,
        "box": box,
        "solver": solver,
        "status": str(result.status),
        "iterations": result.iterations,
        "solve_time_s": result.solve_time_s,
        "setup_time_s": result.setup_time_s,
        "wall_s": wall,
        "cpu_s": cpu,
        "load_avg_1m": os.getloadavg()[0],
    }
    out.write_text(json.dumps(summary) + "\n")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    a = [x for x in sys.argv[1:] if x != "--box"]
    sys.exit(main(Path(a[0]), int(a[1]), a[2], Path(a[3]), "--box" in sys.argv[1:]))
