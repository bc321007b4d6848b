"""Seeded random hexapod scenarios: fftcg's sequential QP against PIQP's, draw by draw.

    python experiments/hexapod/hexapod_sweep.py SEED K > results/hexapod/sweep/seedSEED.txt

Draws K six-DOF scenarios from the space users meet: random6 rides (duration
2-6 s, sample period 0.01-0.05 s, rate and acceleration RMS, ride seed), the
generic hexapod with a random stroke (half width 3 to 20 mm about the neutral
leg), random per-DOF angle limits, head offset 0, 0.5 or 1 m, the cylinder
(random radius and 8 or 16 sides) in half the draws, and an input weight R of
1e-4, 1e-3 or 1e-2. Each is solved by ``qpwash.pipeline.solve`` (the
sequential QP of :mod:`qpwash.sqp`, up to 30 re-solves, mid) with fftcg
(operator form) and PIQP (lifted form), both with the scenario's
``curvature`` (``auto``: the legs' curvature as a pose weight in the QP). A draw has *converged* for a backend
when it is ``optimal``, its sequential QP stopped by the step test and its
exact legs hold within 1e-6 m; it is ``OK`` when both converged and their
costs agree within 1e-8 relative, ``BAD`` when both converged and they do not,
and ``n/c`` when one did not converge (then not compared). One line per draw,
then per backend: status, J, worst leg excess, re-solves, stop, trust region
active, exact-leg KKT residual (stationarity, relative), seconds; at the end
the counts. Exit status 1 if any draw is ``BAD``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from qpwash.pipeline import solve
from qpwash.scenario import scenario_from_dict

NEUTRAL_LEG = 0.2974  # the generic preset's neutral leg [m]


def draw(rng: np.random.Generator) -> dict:
    """One random hexapod scenario as a scenario table."""
    duration = float(rng.choice([2.0, 4.0, 6.0]))
    dt = float(rng.choice([0.01, 0.02, 0.05]))
    half = float(rng.uniform(0.003, 0.02))
    simulator: dict = {
        "preset": "eclipse-ii",
        "phi_max": float(rng.uniform(0.05, 0.3)),
        "theta_max": float(rng.uniform(0.05, 0.3)),
        "psi_max": float(rng.uniform(0.05, 0.3)),
        "head_offset": float(rng.choice([0.0, 0.5, 1.0])),
        "hexapod": {
            "preset": "generic",
            "l_min": NEUTRAL_LEG - half,
            "l_max": NEUTRAL_LEG + half,
            "relinearise": 30,
        },
    }
    if rng.random() < 0.5:
        simulator["cylinder"] = {"radius": float(rng.uniform(0.01, 0.04)), "sides": int(rng.choice([8, 16]))}
    ride = {
        "builtin": "random6",
        "duration": duration,
        "seed": int(rng.integers(1000)),
        "rate_rms": float(rng.uniform(0.1, 0.6)),
        "acc_rms": float(rng.uniform(0.2, 1.5)),
    }
    weight = float(rng.choice([1e-4, 1e-3, 1e-2]))
    return {
        "dof": 6,
        "dt": dt,
        "trajectory": ride,
        "vestibular": {"preset": "reid-nahon"},
        "simulator": simulator,
        "weights": {"Q": [1.0] * 6, "R": [weight] * 6},
    }


AGREE = 1e-8
"""Relative agreement of the two backends' J asked where both converge (issue 24)."""


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    rng = np.random.default_rng(int(argv[0]))
    counts = {"OK": 0, "BAD": 0, "n/c": 0}
    worst_rel = 0.0
    for i in range(int(argv[1])):
        table = draw(rng)
        scenario = scenario_from_dict(table)
        found = {}
        converged = {}
        for solver, form in (("fftcg", "operator"), ("piqp", "lifted")):
            t0 = time.perf_counter()
            out = solve(scenario, solver, form, "mid")
            kkt = out.extras.get("kkt_exact") or {}
            legs = out.extras.get("legs", {}).get("worst", float("nan"))
            found[solver] = (
                str(out.status),
                out.trajectory.cost if out.trajectory is not None else float("nan"),
                legs,
                out.extras.get("sqp_iterations"),
                out.extras.get("sqp_stop"),
                out.extras.get("trust_active"),
                out.extras.get("curvature"),
                float(f"{kkt.get('stationarity_rel', float('nan')):.2g}"),
                round(time.perf_counter() - t0, 2),
            )
            stopped = out.extras.get("sqp_stop") == "step test"
            converged[solver] = out.status == "optimal" and stopped and legs <= 1e-6
        f, p = found["fftcg"], found["piqp"]
        rel = abs(f[1] - p[1]) / abs(p[1])
        if converged["fftcg"] and converged["piqp"]:
            verdict = "OK " if rel <= AGREE else "BAD"
            worst_rel = max(worst_rel, rel)
        else:
            verdict = "n/c"
        counts[verdict.strip()] += 1
        sim = table["simulator"]
        label = (
            f"N={round(table['trajectory']['duration'] / table['dt'])} dt={table['dt']} "
            f"stroke/2={sim['hexapod']['l_max'] - NEUTRAL_LEG:.4f} cylinder={'cylinder' in sim} "
            f"head={sim['head_offset']} R={table['weights']['R'][0]:g}"
        )
        print(f"{i:3d} {verdict} {label} rel={rel:.1e}\n    fftcg {f}\n    piqp  {p}", flush=True)
    print(
        f"draws: {argv[1]}; both converged and agree within {AGREE:g}: {counts['OK']} (largest difference "
        f"{worst_rel:.1e}); both converged, disagree: {counts['BAD']}; one did not converge: {counts['n/c']}"
    )
    return 1 if counts["BAD"] else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
