"""Small checks behind statements in results/casadi/README.md and the adapters' docstrings.

    python experiments/casadi/checks.py hpipm-modes      # HPIPM's speed vs balance vs robust on windows
    python experiments/casadi/checks.py qpoases-cputime  # qpOASES's CPUtime option through CasADi
    python experiments/casadi/checks.py casadi-daqp      # DAQP through CasADi vs the direct daqp, per window

hpipm-modes: the session ride of tests/test_casadi.py (builtin random, 6 s, seed 4, dt = 0.05, H = 1 s,
K = 1, mid), the windows of qpwash's own closed loop (default mode), each window's lifted form solved
by HPIPM in each mode, cold or warm-started from that mode's previous plan shifted (as the session
does); prints the windows that do not end SUCCESS (status, iterations) per mode and start.

qpoases-cputime: the random ride at N = 250, dense condensed, qpOASES with CPUtime = 1 s; prints the
wall time of the solve and qpOASES's status.

casadi-daqp: a 10 s random ride (seed 1, dt = 0.05, H = 1 s, K = 1, mid): every window's dense
condensed form solved by the direct daqp backend and by casadi.conic("daqp") (stateless); prints the
statuses that differ, the largest difference of the plans and the median solve times.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from qpwash.solvers import get_backend, get_profile
from qpwash.solvers.casadi_ import Conic, condensed_data, conic_options
from qpwash.solvers.hpipm_ import HpipmSolver

from qpwash.forms import build_form
from qpwash.forms.ocp import ocp_form
from qpwash.mpc import MPCSettings, _window_problem, run_mpc
from qpwash.problem import build_problem
from qpwash.runner.gridscenario import read_scenario, scenario_at
from qpwash.scenario import scenario_from_dict

BASE = {
    "vestibular": {"preset": "telban-cardullo"},
    "simulator": {"preset": "eclipse-ii"},
    "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
}


def _ride(seed: int, duration: float) -> dict:
    return {**BASE, "dt": 0.05, "trajectory": {"builtin": "random", "duration": duration, "seed": seed}}


def _windows(scenario: object, solver: str, form: str):  # type: ignore[no-untyped-def]
    """The closed loop's windows (problem, shifted previous plan) from qpwash's own run."""
    problem = build_problem(scenario)
    result = run_mpc(problem, solver, form, "mid", MPCSettings(horizon_s=1.0), offline=False)
    u = np.asarray(result.trajectory.u_s)
    window = result.window
    x_e, p = np.zeros(8), np.zeros(3)
    from qpwash.mpc import _step_states

    out = []
    for k0 in range(problem.n):
        size = min(window, problem.n - k0)
        out.append(_window_problem(problem, k0, size, x_e, p, "perfect"))
        x_e, p = _step_states(problem, u[k0 : k0 + 1], k0, x_e, p)
    return out, u


def hpipm_modes() -> None:
    scenario = scenario_from_dict(_ride(4, 6.0))
    windows, _u = _windows(scenario, "hpipm", "lifted")
    profile = get_profile("mid")
    for mode in ("speed", "balance", "robust"):
        for warm in (False, True):
            bad, plan = [], None
            for k, wp in enumerate(windows):
                qp = build_form(wp, "lifted")
                ocp = ocp_form(qp)
                solver = HpipmSolver(ocp, profile, mode=mode)
                solver.load(ocp)
                guess = None
                if warm and plan is not None:  # the previous plan shifted by one, a zero input appended
                    shifted = np.zeros((qp.n_samples, 2))
                    keep = min(len(plan) - 1, qp.n_samples)
                    shifted[:keep] = plan[1 : 1 + keep]
                    guess = ocp.stage_guess(qp.from_inputs(shifted))
                status, iters = solver.solve(guess)
                result = solver.result(ocp, status, iters)
                plan = qp.to_inputs(result.x) if result.x is not None else None
                if status != 0:
                    bad.append((k, status, iters))
            start = "warm" if warm else "cold"
            print(f"{mode:8s} {start}: {len(bad)} of {len(windows)} windows not SUCCESS {bad}", flush=True)


def qpoases_cputime() -> None:
    ref = read_scenario("scenarios/random-ride.toml", Path(__file__).resolve().parent.parent, "x", {})
    qp = build_form(build_problem(scenario_at(ref, 250)), "condensed", dense=True)
    data = condensed_data(qp)
    options = {**conic_options("qpoases", get_profile("mid")), "CPUtime": 1.0}
    conic = Conic("qpoases", data["h"], data["a"], options)
    t0 = time.perf_counter()
    _answer, stats = conic(**{k: data[k] for k in ("h", "g", "a", "lba", "uba", "lbx", "ubx")})
    print(
        f"qpOASES, CPUtime = 1 s, N = 250: {time.perf_counter() - t0:.2f} s, {stats['return_status']}, "
        f"{stats['iter_count']} iterations"
    )


def casadi_daqp() -> None:
    scenario = scenario_from_dict(_ride(1, 10.0))
    windows, _u = _windows(scenario, "daqp", "condensed")
    profile = get_profile("mid")
    direct = get_backend("daqp").solve
    differ, worst, t_direct, t_casadi = [], 0.0, [], []
    for k, wp in enumerate(windows):
        qp = build_form(wp, "condensed", dense=True)
        a = direct(qp, profile)
        data = condensed_data(qp)
        tol = {"primal_tol": profile.eps_abs, "dual_tol": profile.eps_abs}
        options = {"error_on_fail": False, "daqp": tol}
        conic = Conic("daqp", data["h"], data["a"], options)
        t0 = time.perf_counter()
        answer, stats = conic(**{key: data[key] for key in ("h", "g", "a", "lba", "uba", "lbx", "ubx")})
        t_casadi.append(time.perf_counter() - t0)
        t_direct.append(a.solve_time_s)
        if (a.native_status == "found") != bool(stats["success"]):
            differ.append((k, a.native_status, stats["return_status"]))
        if a.x is not None and stats["success"]:
            worst = max(worst, float(np.max(np.abs(a.x - answer["x"]))))
    print(
        f"{len(windows)} windows: statuses differ on {len(differ)} {differ}; largest plan difference "
        f"{worst:.2e}; median solve direct {np.median(t_direct) * 1e3:.2f} ms, "
        f"through CasADi {np.median(t_casadi) * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    checks = {"hpipm-modes": hpipm_modes, "qpoases-cputime": qpoases_cputime, "casadi-daqp": casadi_daqp}
    checks[sys.argv[1]]()
