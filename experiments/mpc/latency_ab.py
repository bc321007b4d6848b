"""The receding horizon's step latency, side by side: another revision's tree against this checkout.

    python experiments/mpc/latency_ab.py BASE_TREE OUT.json [REPEATS] [SECONDS_2DOF] [SECONDS_HEXAPOD]

Two measurements, each run in a fresh process per tree (``qpwash`` and ``qpwash.solvers`` from
that tree, :data:`experiments.fftcg.fftcg_ab.BOOT`), the trees alternating, ``REPEATS`` (3) times:

* ``2dof``: the 60 s random ride (``experiments/scenarios/random-ride.toml``) cut to
  ``SECONDS_2DOF`` (20), H = 2 s, 100 Hz, K = 1, mid, ``fftcg_stored``'s window session;
* ``hexapod``: the JSBSim c1722 ride with the SIMONA legs and the cylinder
  (``jsbsim6-c1722-simona-cylinder.toml``) cut to ``SECONDS_HEXAPOD`` (10), H = 1 s, K = 1,
  mid, ``relinearise = 2``, fftcg on the operator form (the coupled pairs one window).

No deadline (every step waits for its solve: both trees run the same closed loop), one warm-up
run of 0.3 s before the timed one. Each run prints the step and solve latency (p50 / p99 /
max), the iterations, the fallbacks and J_mpc; the summary gives the medians over the runs of
each percentile and the ratio base / new, and says whether J_mpc and the fallbacks are equal.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments" / "fftcg"))
from fftcg_ab import BOOT, ENV, revision  # noqa: E402

PROBE = r"""
import json, math, os, sys, time
import numpy as np
kind, seconds, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
import qpwash.mpc as mpc
from qpwash.scenario import load_scenario
root = os.environ["QPWASH_AB_ROOT"]
if kind == "2dof":
    from qpwash.cli import read_scenario
    ride = os.path.join(root, "experiments", "scenarios", "random-ride.toml")
    settings = mpc.MPCSettings(horizon_s=2.0, deadline_s=math.inf)
    run = lambda s: mpc.run_mpc(read_scenario(ride, s), "fftcg_stored", None, "mid", settings, offline=False)
else:
    ride = os.path.join(root, "experiments", "scenarios", "jsbsim6-c1722-simona-cylinder.toml")
    scenario = load_scenario(ride)
    settings = mpc.MPCSettings(horizon_s=1.0, every=1, deadline_s=math.inf, relinearise=2)
    run = lambda s: mpc.run_mpc6(scenario.shortened(s), "fftcg", "operator", "mid", settings, offline=False)
run(0.3)
result = run(seconds)
step, solve = np.asarray(result.step_time_s), np.asarray(result.solve_time_s)
def pct(x):
    ms = 1e3 * np.asarray(x)
    return {"p50": float(np.median(ms)), "p99": float(np.percentile(ms, 99)), "max": float(np.max(ms))}
summary = result.summary()
json.dump({"step_ms": pct(step), "solve_ms": pct(solve), "fallbacks": int(result.fallbacks),
           "J_mpc": float(summary["J_mpc"]), "iterations": summary["iterations"],
           "load_avg_1m": os.getloadavg()[0]}, open(out, "w"))
"""


def run_once(tree: Path, kind: str, seconds: float) -> dict[str, Any]:
    """One timed run of ``kind`` on ``tree``'s code in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        probe, out = Path(tmp) / "probe.py", Path(tmp) / "out.json"
        probe.write_text(PROBE)
        env = {**os.environ, **ENV, "QPWASH_AB_ROOT": str(ROOT)}
        env.pop("PYTHONPATH", None)
        cmd = [sys.executable, "-c", BOOT, str(tree), str(probe), kind, str(seconds), str(out)]
        subprocess.run(cmd, check=True, env=env, cwd=tmp, stdout=subprocess.DEVNULL)
        return dict(json.loads(out.read_text()))


def main(base: Path, out: Path, repeats: int, seconds: dict[str, float]) -> int:
    trees = {"base": base.resolve(), "new": ROOT}
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {k: {t: [] for t in trees} for k in seconds}
    for kind, s in seconds.items():
        for _ in range(repeats):
            for label, tree in trees.items():
                r = run_once(tree, kind, s)
                runs[kind][label].append(r)
                print(kind, label, json.dumps(r), flush=True)
    summary: dict[str, Any] = {
        "revisions": {label: revision(tree) for label, tree in trees.items()},
        "cpu": _cpu(),
        "seconds": seconds,
        "runs": runs,
    }
    for kind in seconds:
        med = {
            label: {
                f"{w}_{q}": statistics.median(r[f"{w}_ms"][q] for r in runs[kind][label])
                for w in ("step", "solve")
                for q in ("p50", "p99", "max")
            }
            for label in trees
        }
        same = {
            "J_mpc": {r["J_mpc"] for t in trees for r in runs[kind][t]},
            "fallbacks": {r["fallbacks"] for t in trees for r in runs[kind][t]},
        }
        summary[kind] = {
            "median_ms": med,
            "base_over_new": {q: med["base"][q] / med["new"][q] for q in med["new"]},
            "J_mpc": {t: runs[kind][t][0]["J_mpc"] for t in trees},
            "J_mpc_rel_diff": abs(runs[kind]["base"][0]["J_mpc"] - runs[kind]["new"][0]["J_mpc"])
            / abs(runs[kind]["base"][0]["J_mpc"]),
            "fallbacks": sorted(same["fallbacks"]),
        }
        print(kind, json.dumps(summary[kind]), flush=True)
    out.write_text(json.dumps(summary, indent=1) + "\n")
    return 0


def _cpu() -> str:
    flags = (
        Path("/proc/cpuinfo").read_text().split("flags")[1].split("\n")[0]
        if Path("/proc/cpuinfo").exists()
        else ""
    )
    isa = [f for f in ("avx2", "fma", "avx512f") if f" {f}" in flags]
    return f"{os.cpu_count()} cores, {'+'.join(isa)}"


if __name__ == "__main__":
    a = sys.argv[1:]
    if len(a) < 2:
        sys.exit("usage: latency_ab.py BASE_TREE OUT.json [REPEATS] [SECONDS_2DOF] [SECONDS_HEXAPOD]")
    repeats = int(a[2]) if len(a) > 2 else 3
    seconds = {"2dof": float(a[3]) if len(a) > 3 else 20.0, "hexapod": float(a[4]) if len(a) > 4 else 10.0}
    sys.exit(main(Path(a[0]), Path(a[1]), repeats, seconds))
