"""One side of the A/B of issue 21: solve the A/B suites with whatever ``qpwash`` this process imports.

    python experiments/ipm/ab_probe.py SUITE OUT.json

Run by ``experiments/ipm/ab.py`` in a fresh process per tree, with ``qpwash`` and
``qpwash.solvers`` imported from that tree, so that both revisions solve the
same cases through the same public calls (:func:`qpwash.pipeline.solve`,
:func:`qpwash.mpc.run_mpc`). The cases are drawn by this checkout's
experiment scripts (the draws depend on the seeds only). Suites:

* ``robustness-S``: ``experiments/robustness/robustness.py``'s draws of seed ``S`` (12, N 1000
  .. 20000, high accuracy, 60 s limit), ``fftcg`` and ``fftcg_stored``;
* ``sixdof``: the box six-DOF grid's cases that take minutes (``experiments/sixdof/sixdof.toml``:
  the random six-DOF ride at N = 1e3 and 1e4, the four JSBSim rides), both variants, mid;
* ``hexapod``: ``experiments/hexapod/hexapod_sweep.py 0 12`` (the sequential QP with fftcg, mid);
* ``mpc``: the 60 s random ride at 100 Hz (``results/mpc6/random-ride-60s.toml``), K = 1,
  mid, H = 1 and 2 s, both variants; ``mpc:H:SOLVER`` one of those cases (``mpc:1:fftcg``), so
  that the cases can run in processes side by side (their records, concatenated in the suite's
  order, are the suite's).
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENTS = ROOT / "experiments"
FFTCG = ("fftcg", "fftcg_stored")


def _module(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def _record(suite: str, case: str, solver: str, outcome: Any, seconds: float) -> dict[str, Any]:
    cert = outcome.certificate
    eps = {"low": 1e-3, "mid": 1e-6, "high": 1e-9}[outcome.accuracy]
    return {
        "suite": suite,
        "case": case,
        "solver": solver,
        "status": str(outcome.status),
        "native_status": outcome.native_status,
        "cost": outcome.trajectory.cost if outcome.trajectory is not None else math.nan,
        "iterations": outcome.iterations,
        "solve_time_s": outcome.solve_time_s,
        "wall_s": seconds,
        "cert_passes": bool(cert is not None and cert.passes(eps)),
        "gap_rel": None if cert is None else cert.gap_rel,
        "excess_rel": None if cert is None else cert.excess_rel,
        "sqp_iterations": outcome.extras.get("sqp_iterations"),
        "legs_worst_m": (outcome.extras.get("legs") or {}).get("worst"),
        "message": outcome.message[:300],
    }


def robustness(seed: int) -> list[dict[str, Any]]:
    from qpwash.pipeline import solve
    from qpwash.scenario import scenario_from_dict

    draws = _module(EXPERIMENTS / "robustness" / "robustness.py")
    rng = np.random.default_rng(seed)
    out = []
    for k in range(12):
        case = f"s{seed}-{k:03d}"
        scenario = scenario_from_dict(draws.draw_scenario(rng, 1000, 20000))
        for solver in FFTCG:
            t0 = time.perf_counter()
            outcome = solve(scenario, solver, "operator", "high", time_limit_s=60.0)
            out.append(_record(f"robustness-{seed}", case, solver, outcome, time.perf_counter() - t0))
    return out


def at_N(path: Path, N: int) -> Any:
    """The scenario file ``path`` with its ride over ``N`` samples (as a grid's ``N`` makes it)."""
    import tomllib

    from qpwash.scenario import scenario_from_dict

    data = tomllib.loads(path.read_text())
    data["trajectory"]["duration"] = N * data["dt"]
    return scenario_from_dict(data, base_dir=path.parent)


def sixdof() -> list[dict[str, Any]]:
    from qpwash.pipeline import solve
    from qpwash.scenario import load_scenario

    out = []
    scenarios = EXPERIMENTS / "scenarios"
    cases = [(f"random6-N{N}", at_N(scenarios / "random6.toml", N)) for N in (1000, 10000)]
    for name in ("jsbsim6-c1723", "jsbsim6-b737-runway", "jsbsim6-c1722", "jsbsim6-rudder-kick"):
        cases.append((name, load_scenario(scenarios / f"{name}.toml")))
    for case, scenario in cases:
        for solver in FFTCG:
            t0 = time.perf_counter()
            outcome = solve(scenario, solver, "operator", "mid")
            out.append(_record("sixdof", case, solver, outcome, time.perf_counter() - t0))
    return out


def hexapod() -> list[dict[str, Any]]:
    from qpwash.pipeline import solve
    from qpwash.scenario import scenario_from_dict

    sweep = _module(EXPERIMENTS / "hexapod" / "hexapod_sweep.py")
    rng = np.random.default_rng(0)
    out = []
    for i in range(12):
        scenario = scenario_from_dict(sweep.draw(rng))
        t0 = time.perf_counter()
        outcome = solve(scenario, "fftcg", "operator", "mid")
        out.append(_record("hexapod", f"seed0-{i:02d}", "fftcg", outcome, time.perf_counter() - t0))
    return out


def mpc(only: tuple[float, str] | None = None) -> list[dict[str, Any]]:
    """The receding-horizon suite (``only``: one of its (horizon, solver) cases)."""
    from qpwash.mpc import MPCSettings, run_mpc
    from qpwash.scenario import load_scenario

    scenario = load_scenario(ROOT / "results" / "mpc6" / "random-ride-60s.toml")
    out = []
    for horizon in (1.0, 2.0):
        for solver in FFTCG:
            if only is not None and (horizon, solver) != only:
                continue
            t0 = time.perf_counter()
            # Every window solved and waited for (no deadline), so both trees judge the same plans.
            wait = {"deadline_s": math.inf} if "deadline_s" in MPCSettings.__dataclass_fields__ else {}
            settings = MPCSettings(horizon_s=horizon, every=1, **wait)
            result = run_mpc(scenario, solver, "operator", "mid", settings, offline=False)
            out.append(
                {
                    "suite": "mpc",
                    "case": f"H{horizon:g}",
                    "solver": solver,
                    "status": "fallbacks" if result.fallbacks else "optimal",
                    "cost": result.trajectory.cost,
                    "fallbacks": result.fallbacks,
                    "steps": result.steps,
                    "step_statuses": result.statuses,
                    "iterations": int(np.median([i for i in result.iterations if i is not None])),
                    "solve_median_ms": 1e3 * float(np.median(result.solve_time_s)),
                    "solve_p99_ms": 1e3 * float(np.quantile(result.solve_time_s, 0.99)),
                    "step_median_ms": 1e3 * float(np.median(result.step_time_s)),
                    "step_p99_ms": 1e3 * float(np.quantile(result.step_time_s, 0.99)),
                    "max_violation_rel": result.trajectory.max_violation_rel,
                    "wall_s": time.perf_counter() - t0,
                }
            )
    return out


def main(suite: str, out: Path) -> int:
    if suite.startswith("robustness-"):
        records = robustness(int(suite.split("-")[1]))
    elif suite.startswith("mpc:"):  # mpc:H:SOLVER, one case of the mpc suite (cases run side by side)
        _, horizon, solver = suite.split(":")
        records = mpc((float(horizon), solver))
    else:
        records = {"sixdof": sixdof, "hexapod": hexapod, "mpc": mpc}[suite]()
    out.write_text(json.dumps(records, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], Path(sys.argv[2])))
