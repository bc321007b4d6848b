"""Project an fftcg run at large N from measured runs (``experiments/fftcg/fftcg_large.py`` summaries).

    python experiments/fftcg/fftcg_projection.py N OUT.json RUN.json [RUN.json ...] [--record REC.json]

Not a run: the time is the least-squares power law ``t = a N^s`` through the
measured wall times (and solve times), the memory the fit ``B(N) = b + F / N``
of the measured bytes per sample above the baseline (``b`` per sample, ``F`` a
fixed part: segment buffers, compiled code), so the projected peak RSS is
``baseline + b (N + 1) + F``, the baseline the largest run's. ``--record``
embeds an earlier run verbatim (e.g. the N = 1e7 record of older code, not
used in the fits).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

MACHINE_GIB = 24.0
"""Memory of the machine the projection is for [GiB]."""


def power_law(N: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """``(s, log a)`` of the least-squares fit ``log t = log a + s log N``."""
    s, log_a = np.polyfit(np.log(N), np.log(t), 1)
    return float(s), float(log_a)


def project(N_target: int, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The projection of ``N_target`` from the runs (see the module docstring)."""
    runs = sorted(runs, key=lambda r: r["N"])
    N = np.array([r["N"] for r in runs], dtype=float)
    samples = N + 1
    out: dict[str, Any] = {}
    for key in ("wall_time_s", "solve_time_s"):
        s, log_a = power_law(N, np.array([r[key] for r in runs], dtype=float))
        out[key] = {"slope": s, "projected_s": math.exp(log_a) * N_target**s}
    per_sample = np.array([r["bytes_per_sample"] for r in runs], dtype=float)
    # B(N) = b + F / (N + 1), least squares in (1, 1 / (N + 1)).
    design = np.column_stack([np.ones_like(samples), 1.0 / samples])
    (b, fixed), *_ = np.linalg.lstsq(design, per_sample, rcond=None)
    baseline = float(runs[-1]["baseline_rss_mb"])
    above_mb = (b * (N_target + 1) + fixed) / 2**20
    peak_mb = baseline + above_mb
    iters = np.array([r["iterations"] for r in runs], dtype=float)
    k, c0 = np.polyfit(np.log10(N), iters, 1)
    out["memory"] = {
        "bytes_per_sample_asymptote": float(b),
        "fixed_mb": float(fixed) / 2**20,
        "bytes_per_sample_projected": above_mb * 2**20 / (N_target + 1),
        "peak_rss_above_baseline_mb": above_mb,
        "baseline_rss_mb": baseline,
        "peak_rss_mb": peak_mb,
        "peak_rss_gib": peak_mb / 1024,
        "machine_gib": MACHINE_GIB,
        "fits": bool(peak_mb / 1024 < MACHINE_GIB),
    }
    out["iterations"] = {"per_decade": float(k), "projected": float(c0 + k * math.log10(N_target))}
    return out


def main(argv: list[str]) -> int:
    """Write the projection of ``argv[0]`` samples to ``argv[1]`` from the runs that follow."""
    record = None
    if "--record" in argv:
        i = argv.index("--record")
        record = Path(argv[i + 1])
        argv = argv[:i] + argv[i + 2 :]
    N_target, out, files = int(float(argv[0])), Path(argv[1]), [Path(p) for p in argv[2:]]
    runs = [json.loads(p.read_text()) | {"file": str(p)} for p in files]
    keys = (
        "N",
        "file",
        "status",
        "iterations",
        "solve_time_s",
        "wall_time_s",
        "peak_rss_mb",
        "baseline_rss_mb",
        "bytes_per_sample",
        "cost",
        "max_violation_rel",
    )
    measured = [{k: r.get(k) for k in keys} | {"certificate": r.get("certificate")} for r in runs]
    result: dict[str, Any] = {
        "N": N_target,
        "kind": "projection",
        "note": (
            f"a projection, not a run: N = {N_target:.0e} takes hours on this machine; time by the "
            "power law through the measured wall times, memory by B(N) = b + F / N through the "
            "measured bytes per sample (see experiments/fftcg/fftcg_projection.py)"
        ),
        "solver": runs[0].get("solver"),
        "form": runs[0].get("form"),
        "accuracy": runs[0].get("accuracy"),
        "projected": project(N_target, runs),
        "measured": sorted(measured, key=lambda r: r["N"]),
    }
    if record is not None:
        result["record"] = {"file": str(record), "summary": json.loads(record.read_text())}
    out.write_text(json.dumps(result, indent=2) + "\n")
    proj = result["projected"]
    print(
        json.dumps(
            {
                "wall_time_h": proj["wall_time_s"]["projected_s"] / 3600,
                "slope": proj["wall_time_s"]["slope"],
                "peak_rss_gib": proj["memory"]["peak_rss_gib"],
                "bytes_per_sample": proj["memory"]["bytes_per_sample_projected"],
                "iterations": proj["iterations"]["projected"],
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
