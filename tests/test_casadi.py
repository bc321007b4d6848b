"""HPIPM, qpOASES and FATROP from the casadi wheel: the stage form, the adapters, the sessions.

Every answer is judged by qpwash's certificate and compared with the best
certified answer of other backends (PIQP and Clarabel on the lifted form,
DAQP on the dense condensed form), never with one backend's word.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from qpwash.solvers import Status, all_backends, get_backend, get_profile

from qpwash.certificate import certify
from qpwash.forms import build_form
from qpwash.forms.ocp import OcpQP, ocp_form
from qpwash.mpc import MPCSettings, run_mpc
from qpwash.pipeline import solve
from qpwash.problem import WashoutProblem, build_problem
from qpwash.scenario import scenario_from_dict

from .conftest import make_scenario

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("casadi") is None,
    reason="casadi is not installed (pip install -e '.[casadi]'): hpipm, qpoases, fatrop",
)

BUILTINS = ("doublet-pitch", "surge-ramp", "pitch-surge", "random", "random-attitude")
DT = 0.05


def _reference(scenario: object) -> float:
    """The lower of two certified optima (PIQP and Clarabel, lifted, high): never one backend's word."""
    costs = []
    for solver in ("piqp", "clarabel"):
        out = solve(scenario, solver, "lifted", "high")
        if out.status is Status.OPTIMAL:
            costs.append(out.trajectory.cost)
    assert costs, "no certified reference"
    return min(costs)


def _window(seed: int = 0, n: int = 41) -> WashoutProblem:
    """A window that starts away from rest, with the terminal condition (the receding horizon's case)."""
    problem = build_problem(
        make_scenario(dt=DT, trajectory={"builtin": "random", "duration": 6.0, "seed": seed})
    )
    rng = np.random.default_rng(seed)
    x0 = 0.05 * rng.standard_normal(8)
    lim = problem.limit_vector()
    p0 = np.where(np.isfinite(lim[2:]), [0.3, 0.2, -0.3] * lim[2:], [0.01, 0.02, -0.03])
    return problem.window(np.ascontiguousarray(problem.u_a[:n]), x0=x0, p0=p0, terminal=True)


# ----------------------------------------------------------------------------- the stage form
@pytest.mark.parametrize("terminal", [False, True])
def test_ocp_form_is_the_lifted_qp_stage_by_stage(terminal: bool) -> None:
    problem = _window() if terminal else build_problem(make_scenario(dt=DT))
    lifted = build_form(problem, "lifted")
    ocp = ocp_form(lifted)
    n = lifted.n_samples
    assert ocp.N == n and ocp.nx[0] == 0 and ocp.nu[-1] == 0 and ocp.nx[-1] == (3 if terminal else 0)
    rng = np.random.default_rng(1)
    u = 0.1 * rng.standard_normal((n, 2))
    x = lifted.from_inputs(u)  # a point that meets the dynamics from the problem's start
    us, xs = ocp.stage_guess(x)
    cost = ocp.constant
    for i in range(ocp.N + 1):
        ui, xi = us[i, : ocp.nu[i]], xs[i, : ocp.nx[i]]
        cost += 0.5 * (ui @ ocp.R[i] @ ui + 2 * ui @ ocp.S[i] @ xi + xi @ ocp.Q[i] @ xi)
        cost += ocp.r[i, : ocp.nu[i]] @ ui + ocp.q[i, : ocp.nx[i]] @ xi
        if i < ocp.N:  # the stage dynamics hold at this point
            nxt = ocp.A[i] @ xi + ocp.B[i] @ ui + ocp.b[i, : ocp.nx[i + 1]]
            np.testing.assert_allclose(nxt, xs[i + 1, : ocp.nx[i + 1]], rtol=1e-12, atol=1e-12)
    assert cost == pytest.approx(lifted.objective(x), rel=1e-12)
    if terminal:  # v after the last input is an equality box, theta and d boxed
        j = int(ocp.idxbxe[-1, 0])
        assert ocp.nbxe[-1] == 1 and ocp.idxbx[-1, j] == 1 and ocp.lbx[-1, j] == ocp.ubx[-1, j] == 0.0


def test_ocp_form_maps_multipliers_back_exactly() -> None:
    """A lifted answer's multipliers through the stage form and back reproduce the dual residual."""
    window = _window()
    lifted = build_form(window, "lifted")
    ref = get_backend("piqp").solve(lifted, get_profile("high"))
    assert ref.x is not None
    ocp: OcpQP = ocp_form(lifted)
    hpipm = get_backend("hpipm").solve(lifted, get_profile("high"))
    assert hpipm.status is Status.OPTIMAL and hpipm.x is not None
    cert = certify(window, lifted.to_inputs(hpipm.x), lifted.limit_multipliers(hpipm.y, hpipm.z, hpipm.z_box))
    assert cert.passes(1e-9), cert.failures(1e-9)
    assert lifted.objective(hpipm.x) == pytest.approx(lifted.objective(ref.x), rel=1e-8)
    assert ocp.key() == ocp_form(build_form(_window(seed=1), "lifted")).key()  # same sizes: same memory


# ----------------------------------------------------------------------------- the adapters
@pytest.mark.parametrize("ride", BUILTINS)
@pytest.mark.parametrize("solver, form", [("hpipm", "lifted"), ("qpoases", "condensed")])
def test_hpipm_and_qpoases_certify_every_builtin(solver: str, form: str, ride: str) -> None:
    scenario = make_scenario(dt=DT, trajectory={"builtin": ride})
    out = solve(scenario, solver, form, "mid")
    assert out.status is Status.OPTIMAL, out.message
    assert out.certificate is not None and out.certificate.passes(1e-6)
    assert out.trajectory.cost == pytest.approx(_reference(scenario), rel=1e-5)
    assert out.setup_time_s > 0 and out.solve_time_s > 0


@pytest.mark.parametrize("ride", BUILTINS)
def test_fatrop_solves_every_builtin_and_is_judged(ride: str) -> None:
    """FATROP relaxes its bounds by about 1e-8 (as Ipopt does): judged inaccurate there, never passed."""
    scenario = make_scenario(dt=DT, trajectory={"builtin": ride})
    out = solve(scenario, "fatrop", "lifted", "mid")
    assert out.status in (Status.OPTIMAL, Status.INACCURATE), out.message
    assert out.trajectory is not None and out.certificate is not None and out.certificate.has_multipliers
    if out.status is Status.OPTIMAL:
        assert out.certificate.passes(1e-6)
    assert out.trajectory.cost == pytest.approx(_reference(scenario), rel=1e-4)
    assert out.trajectory.max_violation_rel <= 1e-6


@pytest.mark.parametrize("solver", ["hpipm", "fatrop"])
def test_six_dof_scenario(solver: str) -> None:
    scenario = scenario_from_dict(
        {
            "dof": 6,
            "dt": DT,
            "trajectory": {"builtin": "random6", "duration": 4.0, "seed": 3, "rate_rms": 0.6, "acc_rms": 0.8},
            "vestibular": {"preset": "reid-nahon"},
            "simulator": {"preset": "eclipse-ii", "head_offset": 0.8, "phi_max": 0.05, "psi_max": 0.08},
        }
    )
    out = solve(scenario, solver, "lifted", "mid")
    ref = solve(scenario, "piqp", "lifted", "high")
    assert ref.status is Status.OPTIMAL
    assert out.status in ((Status.OPTIMAL,) if solver == "hpipm" else (Status.OPTIMAL, Status.INACCURATE))
    assert out.trajectory.cost == pytest.approx(ref.trajectory.cost, rel=1e-4)
    assert len(out.extras["pairs"]) == 3


def test_missing_casadi_is_said_with_the_install_command(monkeypatch: pytest.MonkeyPatch) -> None:
    from qpwash.solvers import casadi_, hpipm_

    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a, **k: None)
    for module in (hpipm_, casadi_):
        for backend in module.backends():
            assert not backend.installed and backend.solve is None
            assert ".[casadi]" in backend.install
    assert {"hpipm", "qpoases", "fatrop"} <= set(all_backends())


# ----------------------------------------------------------------------------- windows and sessions
@pytest.mark.parametrize("solver, form", [("hpipm", "lifted"), ("qpoases", "condensed")])
def test_sessions_warm_start_across_windows(solver: str, form: str) -> None:
    scenario = make_scenario(dt=DT, trajectory={"builtin": "random", "duration": 6.0, "seed": 4})
    settings = MPCSettings(horizon_s=1.0, deadline_s=math.inf)  # every window waited for: no timing in J
    kept = run_mpc(scenario, solver, form, "mid", settings, offline=False)
    cold = run_mpc(scenario, solver, form, "mid", settings, offline=False, native=False)
    ref = run_mpc(scenario, "piqp", "lifted", "mid", settings, offline=False)
    s = kept.summary()
    assert s["fallbacks"] == 0 and s["certified_steps"] == s["steps"]
    assert s["session_setups"] < s["steps"] and s["session_updates"] == s["steps"] + 1 - s["session_setups"]
    assert s["warm_start_used"] >= s["steps"] - s["session_setups"]
    assert cold.summary()["warm_start_used"] == 0
    assert s["J_mpc"] == pytest.approx(ref.summary()["J_mpc"], rel=1e-4)
    assert s["J_mpc"] == pytest.approx(cold.summary()["J_mpc"], rel=1e-4)
    assert s["max_violation_rel"] <= 1e-6
