"""Baselines: the LQR construction, the classical washout, the tuning, the metrics, ``qpwash compare``."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.linalg as la
from scipy import signal

from qpwash.baselines._lti import zoh_filter
from qpwash.baselines.classical import ClassicalParameters, classical_parameters, classical_washout
from qpwash.baselines.compare import compare
from qpwash.baselines.lqr import LQRParameters, design_lqr, lqr_parameters, lqr_washout
from qpwash.baselines.metrics import correlation, metrics
from qpwash.baselines.tuning import TuningError, tune_gain
from qpwash.cli import main
from qpwash.problem import build_problem
from qpwash.scenario import load_scenario
from qpwash.simulator import SimulatorLimits
from qpwash.trajectory import CSV_COLUMNS, Trajectory, evaluate
from qpwash.vestibular import GRAVITY

from .conftest import make_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "experiments" / "scenarios"
FREQUENCIES = (0.05j, 0.3j, 1j, 3j, 10j, 0.5 + 2j)
TOL = 1e-9  # relative limit violation accepted by the tuning


def _params(head_offset: float = 0.0, **overrides) -> tuple[LQRParameters, object]:
    scenario = make_scenario(simulator={"head_offset": head_offset})
    return LQRParameters.for_limits(scenario.Q, scenario.limits, **overrides), scenario


# ---------------------------------------------------------------- LQR construction
@pytest.mark.parametrize("head_offset", [0.0, 0.7])
def test_simulator_copy_matches_vestibular_transfer_matrix(head_offset) -> None:
    # The error system's simulator copy (x~ change of state, tilt through x_d)
    # against Eq. 1 and Eq. 6 evaluated directly.
    params, scenario = _params(head_offset)
    b = design_lqr(scenario.vestibular, head_offset, params).blocks
    for s in FREQUENCIES:
        Phi_v = np.linalg.inv(s * np.eye(5) - b["A_v"])
        Phi_d = np.linalg.inv(s * np.eye(3) - b["A_d"])
        H = b["C_v"] @ Phi_v @ (b["B_v"] + b["G_d"] @ Phi_d @ b["B_d"]) + b["D_v"]
        expected = scenario.vestibular.transfer_matrix(s, head_offset)
        np.testing.assert_allclose(H, expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    ("head_offset", "overrides", "rho"),
    [(0.0, {}, 1.0), (0.0, {}, 30.0), (0.7, {"omega_r": 1.0, "omega_t": 0.2}, 3.0)],
)
def test_washout_realisation_matches_transfer_matrix_formula(head_offset, overrides, rho) -> None:
    params, scenario = _params(head_offset, **overrides)
    design = design_lqr(scenario.vestibular, head_offset, params.scaled(rho))
    b = design.blocks
    K1, K2, K3 = design.gains
    for s in FREQUENCIES:
        Phi_v = np.linalg.inv(s * np.eye(5) - b["A_v"])
        Phi_d = np.linalg.inv(s * np.eye(3) - b["A_d"])
        left = np.eye(2) + K1 @ Phi_v @ b["B_v"] + (K1 @ Phi_v @ b["G_d"] + K2) @ Phi_d @ b["B_d"]
        right = K1 @ Phi_v @ b["B_v"] @ b["M"] - K3
        T_n = np.array([[1 / s, 0], [1, 0], [0, 1]])
        W = np.linalg.solve(left, right @ T_n)
        np.testing.assert_allclose(design.frequency_response(s), W, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("head_offset", [0.0, 0.7])
def test_are_solution_is_stabilising(head_offset) -> None:
    params, scenario = _params(head_offset)
    design = design_lqr(scenario.vestibular, head_offset, params)
    assert design.are_residual() < 1e-10
    np.testing.assert_allclose(design.P, design.P.T, atol=1e-8 * np.abs(design.P).max())
    assert np.min(np.linalg.eigvalsh(0.5 * (design.P + design.P.T))) > -1e-8 * np.abs(design.P).max()
    assert np.max(design.closed_loop_poles().real) < 0
    # The filter's poles: the closed loop on [x_e, x_d] plus the theta_a integrator at 0.
    poles = np.sort_complex(la.eigvals(design.filter[0]))
    assert np.sum(np.abs(poles) < 1e-9) == 1
    assert np.max(poles[np.abs(poles) > 1e-9].real) < 0


def test_augmented_pair_is_stabilisable() -> None:
    # PBH test: no mode with Re >= 0 that B cannot reach (the reference's pitfall).
    params, scenario = _params()
    design = design_lqr(scenario.vestibular, 0.0, params)
    for lam in la.eigvals(design.A):
        if lam.real >= -1e-12:
            pbh = np.hstack([design.A - lam * np.eye(design.A.shape[0]), design.B])
            assert np.linalg.matrix_rank(pbh) == design.A.shape[0]


def test_cheap_control_reproduces_the_ride() -> None:
    # With nearly free motion the filter must reproduce the sensations: the noise
    # model keeps omega_a and f_a = a_a + g theta_a correlated as in the real ride.
    scenario = load_scenario(SCENARIOS / "pitch-surge.toml")
    problem = build_problem(scenario)
    design = design_lqr(scenario.vestibular, 0.0, lqr_parameters(scenario).scaled(1e-5))
    traj = evaluate(problem, zoh_filter(*design.filter, problem.u_a, problem.dt))
    still = evaluate(problem, np.zeros_like(problem.u_a))
    assert traj.cost < 1e-3 * still.cost


def test_zoh_filter_matches_lsim() -> None:
    params, scenario = _params(0.7)
    design = design_lqr(scenario.vestibular, 0.7, params)
    rng = np.random.default_rng(3)
    dt, n = 0.01, 300
    u = rng.standard_normal((n, 2))
    t = np.arange(n) * dt
    _, y_ref, _ = signal.lsim(signal.StateSpace(*design.filter), u, t, interp=False)
    np.testing.assert_allclose(zoh_filter(*design.filter, u, dt), y_ref, rtol=1e-7, atol=1e-9)


# ---------------------------------------------------------------- tuning
def _ramp_trial(limit: float = 2.0):
    scenario = make_scenario(
        trajectory={"builtin": "doublet-pitch", "duration": 1.0}, simulator={"theta_dot_max": limit}
    )
    problem = build_problem(scenario)
    base = np.column_stack([np.linspace(0.0, 1.0, problem.n), np.zeros(problem.n)])
    return problem, base


def test_tune_gain_brackets_the_limit() -> None:
    problem, base = _ramp_trial(2.0)  # feasible iff gain <= 2 (a_x = 0, theta unlimited)
    for start in (1.0, 0.001, 50.0):
        res = tune_gain(lambda g: evaluate(problem, g * base), start=start, scale_rtol=1e-4)
        assert res.bound == "bracket" and res.converged
        assert 2.0 / (1 + 1e-4) <= res.gain <= 2.0
        assert res.trajectory.max_violation_rel <= TOL
        assert res.trials == len(res.history)
        assert any(v > TOL for _, v, _ in res.history)  # an infeasible trial bounded it


def test_tune_gain_max_gain_and_failure() -> None:
    problem, base = _ramp_trial(2.0)
    res = tune_gain(lambda g: evaluate(problem, g * base), max_gain=1.0)
    assert (res.gain, res.bound, res.trials) == (1.0, "max_gain", 1)
    offset = np.column_stack([np.full(problem.n, 5.0), np.zeros(problem.n)])
    with pytest.raises(TuningError, match="no feasible gain"):
        tune_gain(lambda g: evaluate(problem, g * base + offset), max_decades=3)


# ---------------------------------------------------------------- builtins and random rides
@pytest.fixture(scope="module")
def builtin_comparisons():
    return {
        name: compare(load_scenario(SCENARIOS / f"{name}.toml"))
        for name in ("doublet-pitch", "surge-ramp", "pitch-surge")
    }


@pytest.mark.parametrize("name", ["doublet-pitch", "surge-ramp", "pitch-surge"])
def test_builtins_meet_limits_and_qp_wins(builtin_comparisons, name) -> None:
    result = builtin_comparisons[name]
    qp, lqr, classical = result.qp.trajectory, result.lqr.trajectory, result.classical.trajectory
    assert str(result.qp.status) == "optimal"
    for traj in (lqr, classical):
        assert traj.max_violation_rel <= TOL
    assert qp.cost <= lqr.cost and qp.cost <= classical.cost
    # The tuning is tight: the LQR uses at least one limit to within the bisection width.
    lqr_use = metrics(lqr, result.scenario.limits).workspace
    assert max(lqr_use.values()) > 0.99
    assert result.lqr.tuning.bound == "bracket" and result.lqr.tuning.converged
    summary = result.summary()
    assert summary["ratios"]["J_lqr/J_qp"] == pytest.approx(lqr.cost / qp.cost)
    assert summary["tuning_trials"]["lqr"] == result.lqr.tuning.trials >= 3


@pytest.mark.parametrize("seed", [1, 2])
def test_random_rides_meet_limits_and_qp_wins(seed) -> None:
    scenario = make_scenario(trajectory={"builtin": "random", "duration": 8.0, "seed": seed})
    result = compare(scenario)
    for traj in (result.lqr.trajectory, result.classical.trajectory):
        assert traj.max_violation_rel <= TOL
    j_qp = result.qp.trajectory.cost
    assert j_qp <= result.lqr.trajectory.cost and j_qp <= result.classical.trajectory.cost


def test_lqr_with_head_offset_meets_limits() -> None:
    scenario = make_scenario(simulator={"head_offset": 0.8}, trajectory={"duration": 3.0})
    result = lqr_washout(scenario)
    assert result.trajectory.max_violation_rel <= TOL
    assert result.summary()["closed_loop_max_real"] < 0


def test_classical_tilt_coordination_is_rate_limited() -> None:
    scenario = load_scenario(SCENARIOS / "surge-ramp.toml")
    params = classical_parameters(scenario)
    result = classical_washout(scenario, params)
    traj = result.trajectory
    # No pitch in the ride: all pitch comes from tilt coordination, forward for a forward push.
    assert np.max(np.abs(traj.u_s[:, 0])) <= params.tilt_rate_max * (1 + 1e-12)
    assert traj.theta[-1] > 0.5 * params.tilt_rate_max  # rate-limited ramp for >= 1 s
    assert traj.max_violation_rel <= TOL
    slow = classical_washout(scenario, ClassicalParameters(tilt_rate_max=0.01))
    assert np.max(np.abs(slow.trajectory.u_s[:, 0])) <= 0.01 * (1 + 1e-12)


def test_classical_tilt_channel_against_lsim() -> None:
    # Without a rate limit the platform angle is the low-passed specific force over g,
    # sample for sample (the tracker aims at the next, causal, sample).
    scenario = load_scenario(SCENARIOS / "surge-ramp.toml")
    params = ClassicalParameters(tilt_rate_max=math.inf)
    result = classical_washout(scenario, params)
    assert result.kappa_theta == 1.0
    t, acc = scenario.ride.t, scenario.ride.a_x
    w, z = params.omega_lp, params.zeta_lp
    _, f_lp, _ = signal.lsim(([w**2], [1.0, 2 * z * w, w**2]), acc, t, interp=False)
    np.testing.assert_allclose(result.trajectory.theta, f_lp / GRAVITY, rtol=1e-7, atol=1e-12)


# ---------------------------------------------------------------- metrics, hand-computed
def _hand_trajectory() -> Trajectory:
    y_a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 0.0]])
    y_s = np.array([[0.0, 0.0], [1.0, 2.0], [1.0, 0.0], [1.0, -2.0]])
    u_s = np.array([[0.0, 0.5], [1.0, 0.0], [-2.0, 0.0], [0.0, 0.0]])
    return Trajectory(
        t=np.arange(4.0),
        u_a=np.zeros((4, 2)),
        u_s=u_s,
        theta=np.array([0.0, 0.0, 1.0, -1.0]),
        v=np.array([0.0, 0.5, 0.5, 0.5]),
        d=np.array([0.0, 0.0, 0.5, 1.5]),
        y_a=y_a,
        y_s=y_s,
        cost=12.5,
        violation={"theta_dot": 0.0, "a_x": 0.0, "theta": 0.0, "v": 0.0, "d": 0.5},
        relative_violation={"theta_dot": 0.0, "a_x": 0.0, "theta": 0.0, "v": 0.0, "d": 0.5},
    )


def test_metrics_hand_computed() -> None:
    limits = SimulatorLimits(theta_dot_max=4.0, a_max=1.0, theta_max=math.inf, v_max=2.0, d_max=1.0)
    m = metrics(_hand_trajectory(), limits)
    # e_q = [0, 0, -1, 0]; e_a = [0, 2, 0, -2]
    assert m.rmse == pytest.approx({"q_hat": 0.5, "a_hat": math.sqrt(2.0)})
    assert m.peak_error == pytest.approx({"q_hat": 1.0, "a_hat": 2.0})
    # y_s = [0,1,1,1], y_a = [0,1,2,1]: sum of products 1, sums of squares 0.75 and 2.
    assert m.correlation["q_hat"] == pytest.approx(1.0 / math.sqrt(1.5))
    assert m.correlation["a_hat"] is None  # the real a_hat is constant
    assert m.workspace == pytest.approx({"theta_dot": 0.5, "a_x": 0.5, "theta": 0.0, "v": 0.25, "d": 1.5})
    assert m.cost == 12.5 and m.max_violation_rel == 0.5
    assert json.loads(json.dumps(m.as_dict()))["correlation"]["a_hat"] is None


def test_correlation_cases() -> None:
    x = np.array([1.0, 2.0, 4.0])
    assert correlation(x, 3 * x + 1) == pytest.approx(1.0)
    assert correlation(x, -x) == pytest.approx(-1.0)
    assert correlation(x, np.full(3, 7.0)) is None
    with pytest.raises(ValueError, match="equal length"):
        correlation(x, x[:2])


def test_metrics_on_the_qp_optimum(builtin_comparisons) -> None:
    result = builtin_comparisons["doublet-pitch"]
    m = metrics(result.qp.trajectory, result.scenario.limits)
    assert m.cost == pytest.approx(218.567, rel=1e-5)
    assert m.workspace["theta_dot"] == pytest.approx(1.0, abs=1e-6)  # saturated, as in Fig. 3
    e = result.qp.trajectory.y_s - result.qp.trajectory.y_a
    assert m.cost == pytest.approx(np.sum(e**2) + 1e-4 * np.sum(result.qp.trajectory.u_s**2), rel=1e-12)


# ---------------------------------------------------------------- the command
GOOD = """dt = 0.01
[trajectory]
builtin = "pitch-surge"
duration = 2.0
[vestibular]
preset = "telban-cardullo"
[simulator]
preset = "eclipse-ii"
[weights]
Q = [1.0, 1.0]
R = [1e-4, 1e-4]
"""


def test_compare_end_to_end(tmp_path, capsys) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(GOOD + "[lqr]\nomega_t = 0.4\n[classical]\nomega_theta = 0.6\n")
    out = tmp_path / "cmp"
    assert main(["compare", str(scenario), "-o", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for name in ("qp", "lqr", "classical"):
        frame = pd.read_csv(out / f"{name}.csv")
        assert list(frame.columns) == list(CSV_COLUMNS) and len(frame) == 201
        e = frame[["q_hat_s", "a_hat_s"]].to_numpy() - frame[["q_hat_a", "a_hat_a"]].to_numpy()
        J = np.sum(e**2) + 1e-4 * np.sum(frame[["theta_dot_s", "a_x_s"]].to_numpy() ** 2)
        assert J == pytest.approx(summary["methods"][name]["metrics"]["cost"], rel=1e-9)
        assert summary["methods"][name]["metrics"]["max_violation_rel"] <= TOL
    assert summary["methods"]["lqr"]["parameters"]["omega_t"] == 0.4
    assert summary["methods"]["classical"]["parameters"]["omega_theta"] == 0.6
    assert summary["methods"]["qp"]["solver"] == "piqp" and summary["methods"]["qp"]["form"] == "lifted"
    ratios = summary["ratios"]
    j = {k: summary["methods"][k]["metrics"]["cost"] for k in ("qp", "lqr", "classical")}
    assert ratios["J_lqr/J_qp"] == pytest.approx(j["lqr"] / j["qp"]) and ratios["J_lqr/J_qp"] >= 1
    assert ratios["J_classical/J_qp"] == pytest.approx(j["classical"] / j["qp"])
    assert ratios["J_classical/J_qp"] >= 1
    assert summary["tuning_trials"]["lqr"] == summary["methods"]["lqr"]["tuning"]["trials"]
    assert (out / "compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "J_lqr/J_qp" in capsys.readouterr().out


BAD_TABLES = [
    ("[lqr]\nomega_tt = 1.0\n", r"unknown key \[lqr\] 'omega_tt' \(did you mean 'omega_t'\?\)"),
    ("[lqr]\nR = [1.0]\n", r"\[lqr\] R: expected a list of 2 numbers"),
    ("[lqr]\nR = [1.0, 0.0]\n", r"\[lqr\] 'R'\[1\] must be finite and > 0"),
    ("[lqr]\nR_d = [1.0, 0.0, 1.0]\n", r"\[lqr\] 'R_d'\[1\] must be finite and > 0"),
    ("[lqr]\nQ = [1.0, -1.0]\n", r"\[lqr\] 'Q'\[1\] must be finite and >= 0"),
    ('[lqr]\nomega_r = "fast"\n', r"\[lqr\] omega_r: expected a number, got str"),
    ("[lqr]\nomega_t = 0.0\n", r"\[lqr\] 'omega_t' must be finite and > 0"),
    ("[lqr]\nmax_trials = 2\n", r"\[lqr\] 'max_trials' must be an integer >= 3"),
    ("[lqr]\ntolerance = true\n", r"\[lqr\] tolerance: expected a number, got bool"),
    (
        "[classical]\nomega_lpp = 5.0\n",
        r"unknown key \[classical\] 'omega_lpp' \(did you mean 'omega_lp'\?\)",
    ),
    ("[classical]\nzeta_x = -1.0\n", r"\[classical\] 'zeta_x' must be finite and > 0"),
    ("[classical]\nomega_b = -0.1\n", r"\[classical\] 'omega_b' must be finite and >= 0"),
    ("[classical]\ntilt_rate_max = 0.0\n", r"\[classical\] 'tilt_rate_max' must be > 0"),
    ("[classical]\nscale_rtol = 2.0\n", r"\[classical\] 'scale_rtol' must be in \(0, 1\]"),
    ("[classical]\nK_x = [1.0]\n", r"\[classical\] K_x: expected a number, got list"),
    ("[classical]\nmax_trials = 10.0\n", r"\[classical\] max_trials: expected an integer, got float"),
    ("lqr = 3\n", r"\[lqr\] must be a table"),
]


@pytest.mark.parametrize(("extra", "pattern"), BAD_TABLES)
def test_bad_baseline_tables_are_one_line_errors(tmp_path, capsys, extra, pattern) -> None:
    scenario = tmp_path / "bad.toml"
    text = GOOD.replace("dt = 0.01\n", "dt = 0.01\n" + extra) if extra.startswith("lqr =") else GOOD + extra
    scenario.write_text(text)
    out = tmp_path / "cmp"
    assert main(["compare", str(scenario), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(scenario) in err
    assert re.search(pattern, err), err
    assert not out.exists()


def test_infinite_limit_needs_explicit_lqr_weight(tmp_path, capsys) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        GOOD.replace('preset = "eclipse-ii"', 'preset = "eclipse-ii"\nd_max = "inf"') + "[lqr]\n"
    )
    assert main(["compare", str(scenario), "-o", str(tmp_path / "o")]) == 2
    assert "set it in [lqr]" in capsys.readouterr().err
    # The [lqr] table is the baselines' business: qpwash solve, which does not read it, solves.
    assert main(["solve", str(scenario), "--solver", "piqp", "-o", str(tmp_path / "x.csv")]) == 0


def test_compare_rejects_bad_solver_before_work(tmp_path, capsys) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(GOOD)
    out = tmp_path / "cmp"
    assert main(["compare", str(scenario), "-o", str(out), "--solver", "nosuch"]) == 2
    assert capsys.readouterr().err.count("\n") == 1 and not out.exists()
