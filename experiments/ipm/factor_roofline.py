"""How close the coupled Riccati factor runs to this core's floating-point peak (issue 21's 5x target).

    python experiments/ipm/factor_roofline.py N OUT.json

Counts the multiply-adds of one stage of the generated factor (``solvers/ipm/gen_riccati.py``,
rows shape) from the coupled hexapod pattern of ``experiments/scenarios/hexapod-random6-qp.toml``
(33 states, 6 inputs): ``T = A'P`` and ``A'U`` (n_z times the nonzeros of ``A`` each),
``V = B'P`` and ``H = B'U`` (n_z times those of ``B``), ``Y = L^{-1} H`` and ``K`` (n_z m^2),
the rank-m update ``P -= Y'Y`` (n_z^2 m: the code updates the whole square, then mirrors it).
Times the factor at ``N`` samples as ``experiments/ipm/factor_probe.py`` does (minimum CPU time
of 5) and a single-thread double-precision matrix product (``numpy`` on OpenBLAS, 2000 x 2000,
best of 5) as the practical peak of this core. Writes the counts, both rates and the rate
the 5x target (from the revision before ``solvers/ipm``, 5.27 us/sample at N = 1e4 on this
machine, ``results/ipm/speed_avx512/quiet-1e4.md``) would need.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from factor_probe import _new, _problem

OLD_US_PER_SAMPLE = 5.274
"""The coupled factor before ``solvers/ipm`` (CPU us/sample, N = 1e4, quiet-1e4.md)."""


def main(N: int, out: Path) -> int:
    problem, form = _problem(N)
    factor, model = _new(problem, form, 0)
    p = model.pattern
    nz, m, na, nb = p.nz, p.m, len(p.a), len(p.b)
    counts = {
        "A'P and A'U": 2 * nz * na,
        "B'P and B'U": 2 * nz * nb,
        "Y and K": nz * m * (m + 1),
        "rank-m update (whole square)": nz * nz * m,
    }
    fma = sum(counts.values())
    factor()  # warm-up
    cpus = []
    for _ in range(5):
        c = time.process_time()
        factor()
        cpus.append(time.process_time() - c)
    us = 1e6 * min(cpus) / problem.n
    a = np.random.default_rng(0).standard_normal((2000, 2000))
    a @ a
    best = min(_timed(lambda: a @ a) for _ in range(5))
    gemm_gflops = 2 * 2000**3 / best / 1e9
    gflops = 2 * fma / (us * 1e-6) / 1e9
    target_us = OLD_US_PER_SAMPLE / 5
    summary = {
        "N": problem.n,
        "n_z": nz,
        "m": m,
        "nnz_A": na,
        "nnz_B": nb,
        "fma_per_stage": counts,
        "fma_per_stage_total": fma,
        "factor_cpu_us_per_sample_min": us,
        "factor_gflops": gflops,
        "dgemm_1thread_gflops": gemm_gflops,
        "factor_share_of_dgemm": gflops / gemm_gflops,
        "target_us_per_sample": target_us,
        "target_gflops_at_this_count": 2 * fma / (target_us * 1e-6) / 1e9,
        "target_share_of_dgemm": 2 * fma / (target_us * 1e-6) / 1e9 / gemm_gflops,
        "cpu_flags": _isa(),
        "load_avg_1m": os.getloadavg()[0],
    }
    out.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


def _timed(f: object) -> float:
    t = time.perf_counter()
    f()  # type: ignore[operator]
    return time.perf_counter() - t


def _isa() -> str:
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    flags = set(text.split("flags")[1].split("\n")[0].split()) if "flags" in text else set()
    return "+".join(f for f in ("avx2", "fma", "avx512f") if f in flags)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: factor_roofline.py N OUT.json")
    sys.exit(main(int(sys.argv[1]), Path(sys.argv[2])))
