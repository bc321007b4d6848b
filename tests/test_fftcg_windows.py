"""fftcg on receding-horizon windows: a start ``x0``, ``p0`` and the terminal rows, judged by the certificate."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from qpwash.solvers import Status, get_backend, get_profile

from qpwash.certificate import certify, limit_quantities
from qpwash.forms import condensed_form, operator_form
from qpwash.forms.standard import residuals, standard_form
from qpwash.problem import WashoutProblem, build_problem
from qpwash.scenario import scenario_from_dict

from .reference import certified_closed_loop, certified_window

WINDOW = 101  # samples: H = 1 s at 100 Hz


def _problem(preset: str, head: float, theta_max: float | None = None, seed: int = 1) -> WashoutProblem:
    simulator: dict[str, object] = {"preset": "eclipse-ii", "head_offset": head}
    if theta_max is not None:
        simulator["theta_max"] = theta_max
    scenario = scenario_from_dict(
        {
            "dt": 0.01,
            "trajectory": {"builtin": "random", "duration": 3.0, "seed": seed},
            "vestibular": {"preset": preset},
            "simulator": simulator,
            "weights": {"Q": [1.0, 1.0], "R": [1e-4, 1e-4]},
        }
    )
    return build_problem(scenario)


def _random_window(preset: str, head: float, terminal: bool, seed: int) -> WashoutProblem:
    """A seeded window: ``x0`` random, ``p0`` inside the limits and able to stop inside them."""
    rng = np.random.default_rng(seed)
    problem = _problem(preset, head, theta_max=0.3 if head else None, seed=seed)
    lim = problem.limit_vector()
    theta0 = rng.uniform(-0.8, 0.8) * (lim[2] if np.isfinite(lim[2]) else 0.5)
    p0 = np.array([theta0, 0.5 * lim[3] * rng.uniform(-1, 1), 0.4 * lim[4] * rng.uniform(-1, 1)])
    k0 = int(rng.integers(0, problem.n - WINDOW))
    ride = np.ascontiguousarray(problem.u_a[k0 : k0 + WINDOW])
    return problem.window(ride, x0=0.1 * rng.standard_normal(8), p0=p0, terminal=terminal)


def _reference(window: WashoutProblem, accuracy: str = "high") -> float:
    """The cost of the window's certified reference answer (``tests/reference.py``)."""
    return certified_window(window, accuracy, rel=1e-6)[1].cost


def _solve(window: WashoutProblem, solver: str, accuracy: str = "high") -> tuple[float, Any, Any]:
    qp: Any = operator_form(window)
    result: Any = get_backend(solver).solve(qp, get_profile(accuracy))  # type: ignore[misc]
    assert result.status is Status.OPTIMAL, (solver, result.native_status, result.message)
    u = qp.to_inputs(result.x)
    cert = certify(window, u, qp.limit_multipliers(result.y, result.z, result.z_box))
    return cert.cost, cert, result


CASES = [
    (preset, head, terminal, seed)
    for seed, (preset, head, terminal) in enumerate(
        (p, h, t) for p in ("telban-cardullo", "reid-nahon") for h in (0.0, 1.0) for t in (False, True)
    )
]


@pytest.mark.parametrize(("preset", "head", "terminal", "seed"), CASES)
def test_random_windows_match_the_certified_reference(
    preset: str, head: float, terminal: bool, seed: int
) -> None:
    window = _random_window(preset, head, terminal, seed)
    ref = _reference(window)
    for solver in ("fftcg", "fftcg_stored"):
        cost, cert, result = _solve(window, solver)
        assert abs(cost - ref) <= 1e-6 * abs(ref), (solver, cost, ref)
        assert cert.passes(1e-9), (solver, cert.failures(1e-9))
        if terminal:
            assert abs(limit_quantities(window, window_u(result, window))[-1, 3]) <= 1e-9 * 0.2


def window_u(result: Any, window: WashoutProblem) -> np.ndarray:
    """The input (n, 2) of an operator-form result."""
    return np.asarray(result.x).reshape(window.n, 2)


def test_window_at_mid_accuracy_is_certified() -> None:
    window = _random_window("telban-cardullo", 1.0, True, 11)
    ref = _reference(window, "mid")
    for solver in ("fftcg", "fftcg_stored"):
        cost, cert, _ = _solve(window, solver, "mid")
        assert cert.passes(1e-6), (solver, cert.failures(1e-6))
        assert abs(cost - ref) <= 1e-6 * abs(ref)


@pytest.mark.parametrize(
    "p0",
    [
        [0.0, 0.0, 0.0372],  # displacement at its limit, at rest
        [0.0, -0.2, 0.0],  # velocity at its limit
        [0.3, 0.0, -0.0372],  # angle and displacement at their limits
        [0.0, -7e-5, -0.0372],  # at the displacement limit moving out: needs the phase-one start
    ],
)
def test_window_starting_at_a_limit(p0: list[float]) -> None:
    problem = _problem("telban-cardullo", 1.0, theta_max=0.3)
    window = problem.window(
        np.ascontiguousarray(problem.u_a[50 : 50 + WINDOW]), p0=np.array(p0), terminal=True
    )
    ref = _reference(window)
    cost, cert, _ = _solve(window, "fftcg_stored")
    assert abs(cost - ref) <= 1e-6 * abs(ref)
    assert cert.passes(1e-9), cert.failures(1e-9)


def test_p0_is_not_ignored() -> None:
    # The same ride from a moving platform near its displacement limit: braking and the travel left
    # change the optimum, and the answer keeps the limits of the platform that starts there.
    problem = _problem("telban-cardullo", 0.0)
    ride = np.ascontiguousarray(problem.u_a[:WINDOW])
    moving = problem.window(ride, p0=np.array([0.0, 0.12, 0.025]), terminal=True)
    still = problem.window(ride, terminal=True)
    cost_moving, cert, result = _solve(moving, "fftcg")
    cost_still, _, _ = _solve(still, "fftcg")
    assert abs(cost_moving - cost_still) > 1e-2 * cost_still
    assert cert.passes(1e-9)
    y = limit_quantities(moving, window_u(result, moving))
    assert np.all(np.abs(y[1:, 3:]) <= moving.limit_vector()[3:] * (1 + 1e-12))
    assert abs(cost_moving - _reference(moving)) <= 1e-6 * cost_moving


def test_infeasible_window_is_reported() -> None:
    problem = _problem("telban-cardullo", 0.0)
    ride = np.ascontiguousarray(problem.u_a[:WINDOW])
    window = problem.window(ride, p0=np.array([0.0, 0.2, 0.0372]), terminal=True)  # cannot stop in time
    result: Any = get_backend("fftcg").solve(operator_form(window), get_profile("mid"))  # type: ignore[misc]
    assert result.status is Status.INFEASIBLE and "infeasible" in result.message


def test_operator_window_rows_match_the_condensed_form() -> None:
    window = _random_window("reid-nahon", 1.0, True, 3)
    op, cq = operator_form(window), condensed_form(window)
    view: Any = standard_form(op)
    rng = np.random.default_rng(0)
    x = rng.standard_normal(op.n_var)
    z = rng.standard_normal(view.G.shape[0])
    np.testing.assert_allclose((view.G @ x)[cq.g_rows], cq.G @ x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(view.array("h")[cq.g_rows], cq.h, rtol=1e-12, atol=1e-15)
    assert cq.A_eq is not None and cq.b_eq is not None
    np.testing.assert_allclose(view.A @ x, np.asarray(cq.A_eq @ x), rtol=1e-12)
    np.testing.assert_allclose(view.b, cq.b_eq)
    np.testing.assert_allclose(x @ (view.G.T @ z), (view.G @ x) @ z, rtol=1e-10)
    # multipliers: the physical rows of the two forms agree, and back
    _, _, result = _solve(window, "fftcg")
    lam = op.limit_multipliers(result.y, result.z, result.z_box)
    assert lam is not None and lam.shape == (window.n + 1, 5)
    back = op.form_multipliers(lam)
    again = op.limit_multipliers(back["y"], back["z"], back["z_box"])
    assert again is not None
    np.testing.assert_allclose(again, lam)
    res = residuals(view, result.x, result.y, result.z, result.z_box)
    assert res.primal <= 1e-12 and res.dual <= 1e-6


def test_operator_form_at_rest_keeps_its_layout() -> None:
    problem = _problem("telban-cardullo", 0.0)
    op = operator_form(problem)
    assert op.at_rest and op.A_eq is None and op.b_eq is None and op.g_rows.size == 6 * op.n_samples
    assert standard_form(op).A is None


def test_mpc_with_fftcg_matches_the_certified_closed_loop() -> None:
    from qpwash.mpc import MPCSettings, run_mpc
    from qpwash.scenario import load_scenario

    scenario = load_scenario("experiments/scenarios/pitch-surge.toml")
    settings = MPCSettings(horizon_s=1.0, every=10, deadline_s=math.inf)
    reference = certified_closed_loop(scenario, settings, "high")
    for solver in ("fftcg", "fftcg_stored"):
        result = run_mpc(scenario, solver, None, "high", settings, offline=False)
        # A window without an interior wider than eps / 10 (a plan braking at exactly the limit)
        # is refused by fftcg (status error, nothing widened); the loop applies the previous plan.
        assert result.form == "operator" and result.fallbacks <= 1
        assert {s for s in result.statuses if s != "optimal"} <= {"error"}
        assert result.trajectory.max_violation_rel <= 1e-9
        assert abs(result.trajectory.cost - reference.trajectory.cost) <= 1e-3 * reference.trajectory.cost


def test_only_window_backends_take_the_operator_form_in_mpc() -> None:
    from qpwash.errors import InputError
    from qpwash.mpc import check_window_form

    check_window_form("fftcg", "operator")
    check_window_form("fftcg_stored", "operator")
    check_window_form("piqp", "lifted")
    with pytest.raises(InputError, match="paper-cg"):
        check_window_form("paper-cg", "operator")


# Yaw-heave windows of the six-DOF rudder-kick ride (H = 1 s) that fftcg stalled on before the
# multipliers were kept near the central path (fftcg_window.Window.safeguard): a_x at one sample
# swung between its limits every two iterations, s'z cycling at ~1e-2 with a dual residual of 1e-12.
# The states are those of PIQP's closed loop (every = 1, mid) at the window's first sample.
YAW_HEAVE = {
    329: (
        [
            6.197189159795516e-06,
            -3.710819418854931e-05,
            -8.890820274743571e-07,
            0.0,
            0.0,
            0.0,
            -0.3822950348847253,
            0.6694667167155584,
        ],
        [-0.24140409735011922, 6.708553590287281e-06, -0.03929996798488648],
    ),
    777: (
        [
            1.4372062003379147e-06,
            -4.863169264091146e-05,
            -1.06685783610525e-06,
            0.0,
            0.0,
            0.0,
            -0.39693952092516577,
            0.827066052215015,
        ],
        [-0.2865430409014254, 9.564733593771841e-06, -0.03929979524730026],
    ),
}


@pytest.mark.parametrize("k0", sorted(YAW_HEAVE))
def test_yaw_heave_window_of_the_rudder_kick_ride_does_not_cycle(k0: int) -> None:
    from qpwash.scenario import load_scenario
    from qpwash.sixdof import build_problem6

    problem = build_problem6(load_scenario("experiments/scenarios/jsbsim6-rudder-kick.toml")).problems[2]
    assert not np.isfinite(problem.limits.theta_max) and problem.limits.d_max == 0.0393
    x0, p0 = (np.array(v) for v in YAW_HEAVE[k0])
    ride = np.ascontiguousarray(problem.u_a[k0 : k0 + WINDOW])
    window = problem.window(ride, x0=x0, p0=p0, terminal=True)
    ref = _reference(window, "high")
    cost, cert, result = _solve(window, "fftcg", "mid")
    assert cert.passes(1e-6), cert.failures(1e-6)
    assert abs(cost - ref) <= 1e-6 * abs(ref), (cost, ref)
    assert result.iterations <= 30


def _window_of(
    scenario: Any, pair: int | None, k0: int, x0: list[float], p0: list[float], horizon: float = 1.0
) -> WashoutProblem:
    """The MPC's window at ``k0`` (``horizon`` s) of a 2-DOF ride or of one pair of a six-DOF ride."""
    from qpwash.sixdof import build_problem6

    problem = build_problem(scenario) if pair is None else build_problem6(scenario).problems[pair]
    size = min(round(horizon / problem.dt) + 1, problem.n - k0)
    ride = np.ascontiguousarray(problem.u_a[k0 : k0 + size])
    return problem.window(ride, x0=np.array(x0), p0=np.array(p0), terminal=k0 + size < problem.n)


def _refused(window: WashoutProblem, accuracy: str) -> Any:
    """fftcg's answer on a window with no interior wider than eps / 10: an error that says so, no widening."""
    eps = get_profile(accuracy).eps_abs
    for solver in ("fftcg", "fftcg_stored"):
        result: Any = get_backend(solver).solve(operator_form(window), get_profile(accuracy))  # type: ignore[misc]
        assert result.status is Status.ERROR, (solver, result.status, result.message)
        assert "no strictly feasible start" in result.message and "no limit is widened" in result.message
        assert f"{0.1 * eps:.3g}" in result.message and result.iterations == 0
    return _reference(window, accuracy)  # feasible (certified by another backend): the caller falls back


def test_a_window_braking_at_exactly_the_limit_has_no_interior() -> None:
    # Pitch-surge ride, H = 1 s, high, the MPC's step 27: the phase-one margin is 2.7e-13 (the plan
    # brakes at the limit). The LP's vertex parked the platform 1e-14 from its travel limit on 58
    # rows after it stops: 92 iterations, or a stall once the multipliers are kept centred; the
    # analytic centre of the a_x rows then solved it in 14. With an interior thinner than eps / 10
    # the window is refused (status error, the caller falls back): no limit is widened to find one.
    from qpwash.scenario import load_scenario

    x0 = [-5.430895090420386, -9.76612899317141, -0.11353739171153804, 1.8291870800893262]
    x0 += [4.039378149826611, 12.12864133621475, -1.4185587121385237, 93.43606170749064]
    p0 = [0.6530099426447953, 0.07143164307404798, 0.034600784984805996]
    window = _window_of(load_scenario("experiments/scenarios/pitch-surge.toml"), None, 270, x0, p0)
    _refused(window, "high")


def test_the_roll_sway_window_of_the_six_dof_mpc_braking_at_the_limit() -> None:
    # tests/test_mpc.py::_six(), roll-sway, H = 1 s, every = 5, high, step 4: p0 brakes at the
    # acceleration limit to stop next to the travel limit (phase-one margin 1.3e-11, below eps / 10):
    # refused, the MPC falls back there.
    from .test_mpc import _six

    x0 = [-0.19394746475331945, 0.011136894605605447, 0.0003100670622847616, -0.042984765869495775]
    x0 += [-0.3020301289981273, -0.02773321610449691, -0.31735150797586653, 0.5244879385782326]
    p0 = [0.04736567078125838, -0.16659999997161257, -0.02308800000390546]
    _refused(_window_of(_six(), 1, 20, x0, p0), "high")


@pytest.mark.parametrize("accuracy", ["mid", "high"])
@pytest.mark.parametrize("m", [8, 20])
def test_a_window_with_no_interior_is_refused(m: int, accuracy: str) -> None:
    # Full braking for m samples stops exactly at the travel limit: the only feasible a_x on those
    # samples is -a_max (phase-one margin 0: no interior). fftcg says so (status error); before, it
    # solved the window with every limit widened by eps / 10, an answer beyond the true limits.
    problem = _problem("telban-cardullo", 1.0, theta_max=0.3)
    lim = problem.limit_vector()
    v0 = -m * lim[1] * problem.dt
    p0 = np.array([0.0, v0, -lim[4] - 0.5 * v0 * m * problem.dt])
    window = problem.window(np.ascontiguousarray(problem.u_a[50 : 50 + WINDOW]), p0=p0, terminal=True)
    ref = _refused(window, accuracy)
    assert math.isfinite(ref)


def test_the_roll_sway_window_at_high_with_a_thin_interior_is_refused() -> None:
    # _six(), roll-sway, H = 1 s, every = 5, high, step 5: phase-one margin below eps / 10; it was
    # solved widened by 1e-10 (the multipliers' safeguard off there: with it the method stalled).
    from .test_mpc import _six

    x0 = [-0.2860178800256613, 0.060776407602747023, 0.0016786990267053607, -0.15908245649378905]
    x0 += [-0.6349507415007789, -0.06687572107839186, -0.22077110057461635, 0.3715034640137824]
    p0 = [0.0500000000049571, -0.06859999999932904, -0.03484800000389898]
    _refused(_window_of(_six(), 1, 25, x0, p0), "high")


def test_a_window_converging_onto_active_rows_keeps_its_dual_residual() -> None:
    # The 60 s random ride, H = 2 s (201 samples), mid, step 1291 of fftcg's closed loop: a wide
    # window (margin 0.5). Capping s z at 100 mu as well (the upper half of the safeguard) cut the
    # multipliers of rows converging to active: the dual residual grew from 1e-13 to 0.5, a stall.
    from qpwash.scenario import load_scenario

    x0 = [1.4015838814576016, -0.8996897933289657, -0.010184904292602036, 0.30043284765576966]
    x0 += [-1.0071081790215388, 2.0631492223956682, -0.34807642112233667, 24.7748945346214]
    p0 = [-2.0480027364143987, 0.0695749278849491, -0.019211333274833493]
    window = _window_of(load_scenario("results/mpc6/random-ride-60s.toml"), None, 1291, x0, p0, 2.0)
    assert window.n == 201
    ref = _reference(window, "mid")
    cost, cert, _ = _solve(window, "fftcg", "mid")
    assert cert.passes(1e-6), cert.failures(1e-6)
    assert abs(cost - ref) <= 1e-6 * abs(ref)


COUPLED = sorted(
    (__import__("pathlib").Path(__file__).parent / "data" / "coupled_windows").glob("window-*.pkl")
)


def _both_ways(stages: Any, **settings: Any) -> tuple[Any, Any]:
    """The interior point on ``stages`` compiled (the loop and its steps, :mod:`.gen_step`) and from Python."""
    from qpwash.solvers.ipm.loop import Settings, solve

    return solve(stages, Settings(eps=1e-6, compiled_step=True, **settings)), solve(
        stages, Settings(eps=1e-6, compiled_step=False, **settings)
    )


def _same(a: Any, b: Any) -> None:
    assert (a.status, a.iterations, a.message) == (b.status, b.iterations, b.message)
    for name in ("x", "z", "z_box"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert [h["cost"] for h in a.history] == [h["cost"] for h in b.history]


@pytest.mark.parametrize(("preset", "head", "terminal", "seed"), CASES)
def test_a_compiled_step_is_the_python_step_to_the_last_bit_on_a_window(
    preset: str, head: float, terminal: bool, seed: int
) -> None:
    """The compiled Mehrotra step (``solvers/ipm/gen_step.py``) against the one orchestrated from Python.

    Every iterate, multiplier and cost equal to the bit on the seeded windows, with and without a
    terminal condition: one step, not two that agree to a tolerance.
    """
    from qpwash.solvers.ipm.structure import Stages

    _same(*_both_ways(Stages.of_pair(operator_form(_random_window(preset, head, terminal, seed)))))


@pytest.mark.parametrize("path", COUPLED, ids=[p.stem for p in COUPLED])
def test_a_compiled_step_is_the_python_step_on_a_coupled_window(path: Any) -> None:
    """The same on three coupled c1722 windows (SIMONA legs, cylinder; tests/data/coupled_windows).

    Three pairs in one structure, 14 coupled rows, the terminal equality of each pair (its Schur
    complement solved by ``numpy.linalg.solve`` in both): bit for bit too.
    """
    import pickle

    from qpwash.solvers.ipm.loop import stages_of
    from qpwash.solvers.ipm.structure import split_coupled

    from qpwash.forms import build_form

    joint, _, _ = split_coupled(build_form(pickle.loads(path.read_bytes()), "operator"))
    _same(*_both_ways(stages_of(joint)))


def test_an_offline_ride_takes_the_compiled_step_when_asked() -> None:
    """A whole ride (no window) steps from Python by default; compiled on request, the same bits."""
    from qpwash.solvers.ipm.loop import stages_of

    problem = _problem("telban-cardullo", 1.0, seed=4)
    _same(*_both_ways(stages_of(operator_form(problem))))


def test_a_compiled_step_loads_from_the_disk_cache_in_a_new_process() -> None:
    """The compiled step of a window, solved in two fresh processes: the second loads it from disk.

    The step's module links helpers compiled apart (``gen_step._sum`` and the others); a helper
    that called the recursive ``_pairwise`` with literal arguments compiled and ran in the first
    process and aborted the second (LLVM "symbol not found" for the literal specialisation).
    """
    import subprocess
    import sys

    code = (
        "import sys; sys.path.insert(0, '.'); "
        "from tests.test_fftcg_windows import _random_window, operator_form; "
        "from qpwash.solvers.ipm.structure import Stages; "
        "from qpwash.solvers.ipm.loop import Settings, solve; "
        "r = solve(Stages.of_pair(operator_form(_random_window('reid-nahon', 1.0, True, 5))), "
        "Settings(eps=1e-6, compiled_step=True)); print(r.status, r.iterations)"
    )
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    outputs = [
        subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=600)
        for _ in range(2)
    ]
    for out in outputs:
        assert out.returncode == 0, out.stderr[-2000:]
    assert outputs[0].stdout == outputs[1].stdout and outputs[0].stdout.startswith("optimal")


def test_a_compiled_window_solve_stops_at_its_time_limit_as_the_python_loop_does() -> None:
    """A time limit already passed: both loops stop at their first test, ``time_limit``, the start unchanged.

    The compiled loop reads the clock without leaving compiled code (``gen_step._now``); the limit
    is judged on the clock ``time.perf_counter`` reads, so the two loops agree.
    """
    from qpwash.solvers.ipm.structure import Stages

    stages = Stages.of_pair(operator_form(_random_window("reid-nahon", 1.0, True, 5)))
    compiled, python = _both_ways(stages, time_limit_s=1e-9)
    _same(compiled, python)
    assert compiled.status == "time_limit" and compiled.iterations == 0


def test_the_compiled_clock_is_the_clock_perf_counter_reads() -> None:
    """``gen_step._now`` between two ``time.perf_counter`` readings (the compiled loop's time limit)."""
    import time

    from qpwash.solvers.ipm.gen_step import _now

    _now()
    before = time.perf_counter()
    now = _now()
    after = time.perf_counter()
    assert before <= now <= after


def test_elsewhere_than_linux_a_finite_time_limit_keeps_the_python_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The compiled loop reads Linux's monotonic clock; elsewhere a time limit is judged from Python.

    Where the monotonic clock is not ``perf_counter``'s, a window with a finite time limit must not
    enter the compiled loop, and one without a limit must (it reads no clock).
    """
    import qpwash.solvers.ipm.loop as loop
    from qpwash.solvers.ipm.structure import Stages

    stages = Stages.of_pair(operator_form(_random_window("telban-cardullo", 0.0, True, 2)))
    monkeypatch.setattr(loop, "_MONOTONIC_IS_PERF_COUNTER", False)  # as on another system
    entered: list[bool] = []
    compiled_loop = loop._compiled_loop

    def recorded(*args: Any, **kwargs: Any) -> Any:
        entered.append(True)
        return compiled_loop(*args, **kwargs)

    monkeypatch.setattr(loop, "_compiled_loop", recorded)
    limited = loop.solve(stages, loop.Settings(eps=1e-6, time_limit_s=100.0))
    assert not entered and limited.status == "optimal"
    unlimited = loop.solve(stages, loop.Settings(eps=1e-6))
    assert entered
    _same(limited, unlimited)
