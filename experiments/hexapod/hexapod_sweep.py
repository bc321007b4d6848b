"""Seeded random hexapod scenarios: fftcg's sequential QP against PIQP's, draw by draw.

    python experiments/hexapod/hexapod_sweep.py SEED K > results/hexapod/sweep/seedSEED.txt

Draws K six-DOF scenarios from the space users meet: random6 rides (duration
2-6 s, sample period 0.01-0.05 s, rate and acceleration RMS, ride seed), the
generic hexapod with a random stroke (half width 3 to 20 mm about the neutral
leg), random per-DOF angle limits, head offset 0, 0.5 or 1 m, the cylinder
(random radius and 8 or 16 sides) in half the draws, and an input weight R of
1e-4, 1e-3 or 1e-2. Each is solved by ``qpwash.pipeline.solve`` (sequential QP
with its trust region, up to 30 re-solves, mid) with fftcg (operator form) and
PIQP (lifted form). A draw is ``OK`` when both are ``optimal``, both leave the
exact legs within 1e-6 m and their costs agree within 1e-6 relative; one line
per draw (status, J, worst leg excess, re-solves, why the loop stopped, trust
region active, seconds), then the count of bad draws. Exit status 1 if any.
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


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    rng = np.random.default_rng(int(argv[0]))
    bad = 0
    for i in range(int(argv[1])):
        table = draw(rng)
        scenario = scenario_from_dict(table)
        found = {}
        for solver, form in (("fftcg", "operator"), ("piqp", "lifted")):
            t0 = time.perf_counter()
            out = solve(scenario, solver, form, "mid")
            found[solver] = (
                str(out.status),
                out.trajectory.cost if out.trajectory is not None else float("nan"),
                out.extras.get("legs", {}).get("worst", float("nan")),
                out.extras.get("sqp_iterations"),
                out.extras.get("sqp_stop"),
                out.extras.get("trust_active"),
                round(time.perf_counter() - t0, 2),
            )
        f, p = found["fftcg"], found["piqp"]
        rel = abs(f[1] - p[1]) / abs(p[1])
        ok = f[0] == p[0] == "optimal" and f[2] <= 1e-6 and p[2] <= 1e-6 and rel <= 1e-6
        bad += not ok
        sim = table["simulator"]
        label = (
            f"N={round(table['trajectory']['duration'] / table['dt'])} dt={table['dt']} "
            f"stroke/2={sim['hexapod']['l_max'] - NEUTRAL_LEG:.4f} cylinder={'cylinder' in sim} "
            f"head={sim['head_offset']} R={table['weights']['R'][0]:g}"
        )
        print(
            f"{i:3d} {'OK ' if ok else 'BAD'} {label} rel={rel:.1e}\n    fftcg {f}\n    piqp  {p}", flush=True
        )
    print(f"bad draws: {bad} of {argv[1]}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
