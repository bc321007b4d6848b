"""fftcg's window session (issue 22, parts 2 and 4): graded limits, the shifted plan as the start, thin windows."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from qpwash.solvers.ipm.loop import Settings, solve
from qpwash.solvers.ipm.rows import Rows
from qpwash.solvers.ipm.session import GRADE_STEP, WindowSession, grade, window_form
from qpwash.solvers.ipm.structure import Stages

from qpwash.forms import operator_form
from qpwash.mpc import MPCSettings, run_mpc
from qpwash.problem import build_problem
from qpwash.scenario import load_scenario
from qpwash.simulator import platform_states

SCENARIOS = Path(__file__).resolve().parents[1] / "experiments" / "scenarios"


def short(name: str, seconds: float) -> Any:
    return load_scenario(SCENARIOS / f"{name}.toml").shortened(seconds)


def _window(problem: Any, k0: int, size: int, p0: Any = None, x0: Any = None) -> Any:
    return problem.window(
        np.ascontiguousarray(problem.u_a[k0 : k0 + size]), x0=x0, p0=p0, terminal=k0 + size < problem.n
    )


def test_the_window_form_matches_the_operator_form() -> None:
    problem = build_problem(short("pitch-surge", 1.0))
    x0 = np.linspace(-0.1, 0.1, problem.model.A.shape[0])
    wp = _window(problem, 10, 40, p0=np.array([0.01, 0.2, -0.05]), x0=x0)
    light, full = window_form(wp), operator_form(wp)
    np.testing.assert_allclose(light.c, full.c, rtol=1e-9, atol=1e-12 * np.max(np.abs(full.c)))
    assert light.constant == pytest.approx(full.constant, rel=1e-12)
    np.testing.assert_array_equal(light.lim, full.lim)
    assert (light.terminal, light.n_samples, light.at_rest) == (full.terminal, full.n_samples, full.at_rest)


def test_graded_limits_are_never_wider_and_grow_along_the_window() -> None:
    wp = _window(build_problem(short("pitch-surge", 1.0)), 0, 30)
    form = window_form(wp)
    stages = Stages.of_pair(form, grade(form.n_samples, form.terminal))
    bounds = stages.bounds
    assert bounds.shape == (form.n_samples + 1, len(stages.columns))
    assert np.all(bounds <= stages.lim) and np.all(bounds[0] == stages.lim)
    assert np.all(np.diff(bounds, axis=0) < 0)  # every finite limit tighter at the next sample
    np.testing.assert_allclose(bounds[-1], stages.lim * (1 - GRADE_STEP * form.n_samples))
    with pytest.raises(ValueError, match="grade"):
        Stages.of_pair(form, np.full(form.n_samples + 1, 1.0))


def test_the_session_plan_equals_the_stateless_solve() -> None:
    # Window 1 of a short ride: the session's warm start (window 0's plan shifted) and a cold
    # solve of the same graded window reach the same optimum, to the tolerance.
    problem = build_problem(short("pitch-surge", 2.0))
    settings = Settings(eps=1e-9)
    session = WindowSession(settings)
    size = 51
    first = session.solve(session.form(_window(problem, 0, size)))
    assert first.status == "optimal" and not first.warm_start
    plan = first.x.reshape(size, 2)
    theta, v, d = platform_states(plan[:2], problem.dt)
    p1 = np.array([theta[1], v[1], d[1]])
    x1 = problem.model.A @ np.zeros(problem.model.A.shape[0]) + problem.model.B @ (plan[0] - problem.u_a[0])
    form = session.form(_window(problem, 1, size, p0=p1, x0=x1))
    shifted = np.vstack([plan[1:], np.zeros((1, 2))])
    warm = session.solve(form, shifted)
    cold = solve(Stages.of_pair(form, grade(size, True)), settings)
    assert warm.status == cold.status == "optimal" and warm.warm_start
    assert session.setups == 1 and session.updates == 1
    J = [float(h["cost"]) for h in (warm.history[-1], cold.history[-1])]
    assert J[0] == pytest.approx(J[1], rel=1e-8)
    lim = form.lim[:2]
    assert np.max(np.abs(warm.x.reshape(size, 2) - cold.x.reshape(size, 2)) / lim) < 1e-4


def test_a_window_without_an_interior_is_refused_not_widened() -> None:
    # The platform must brake at exactly a_max from its start to stop exactly at d_max: the
    # window's feasible set is one point in a_x. No start, no phase-one LP: refused (error).
    problem = build_problem(short("surge-ramp", 1.0))
    lim = problem.limit_vector()
    dt, a_max, m = problem.dt, lim[1], 20
    v0 = m * dt * a_max
    d0 = lim[4] - 0.5 * dt * dt * a_max * m * m
    form = window_form(_window(problem, 0, 40, p0=np.array([0.0, v0, d0])))
    braking = np.zeros((40, 2))
    braking[:m, 1] = -a_max
    result = WindowSession(Settings(eps=1e-6)).solve(form, braking)
    assert result.status in ("error", "infeasible") and not result.warm_start
    np.testing.assert_array_equal(result.x, 0.0)


def test_the_shifted_plan_is_inside_every_graded_limit() -> None:
    # Window 0's plan braking near a limit: shifted, it is strictly inside the next window's graded rows.
    problem = build_problem(short("surge-ramp", 2.0))
    size = 101
    session = WindowSession(Settings(eps=1e-6))
    first = session.solve(session.form(_window(problem, 0, size)))
    plan = first.x.reshape(size, 2)
    theta, v, d = platform_states(plan[:2], problem.dt)
    form = window_form(_window(problem, 1, size, p0=np.array([theta[1], v[1], d[1]])))
    stages = Stages.of_pair(form, grade(size, True))
    rows = Rows(stages)
    shifted = np.ascontiguousarray(np.vstack([plan[1:], np.zeros((1, 2))]))
    s_l, s_h = rows.slacks(shifted)
    rel = np.minimum(s_l, s_h)[:size] / stages.lim  # every row but the terminal ones
    assert np.min(rel[rows.active[:size]]) > 0.5 * GRADE_STEP


@pytest.mark.parametrize("solver", ["fftcg", "fftcg_stored"])
def test_thin_windows_emit_nothing_beyond_a_limit(solver: str) -> None:
    # The pitch-surge ride at H = 1 s brakes at its rate, acceleration and travel limits (the
    # windows whose interior is thinnest); every window is solved (no fallback) and what is
    # emitted is within every limit exactly.
    scenario = short("pitch-surge", 3.0)
    result = run_mpc(
        scenario, solver, None, "mid", MPCSettings(horizon_s=1.0, deadline_s=math.inf), offline=False
    )
    assert result.fallbacks == 0 and result.emitted_excess_rel == 0.0
    assert result.warm_started >= result.steps - 2  # the session starts from the shifted plan
    u = np.asarray(result.trajectory.u_s)
    theta, v, d = platform_states(u, scenario.dt)
    lim = build_problem(scenario).limit_vector()
    y = np.column_stack([u, theta, v, d])
    assert np.all(np.abs(y) <= lim)
    binds = np.max(np.abs(y), axis=0) / lim  # the check is not vacuous: the limits are reached
    assert binds[0] > 1 - 1e-5 and binds[1] > 1 - 1e-5 and binds[4] > 1 - 1e-3, binds


@pytest.mark.parametrize("solver", ["fftcg", "fftcg_stored"])
def test_a_shifted_plan_too_thin_to_start_from_goes_to_the_graded_phase_one(solver: str) -> None:
    # The random-attitude ride (d_max = 3.7 cm, theta at its limit) at H = 0.5 s: the shifted
    # plan's terminal rows sit a rounding error inside (1e-9 to 1e-12 of a limit), no braking
    # start is inside, and the window is feasible by a margin (1.6e-6) smaller than the grade
    # takes at its end (5.2e-6). The session used to return "no strictly feasible start" (7
    # fallbacks in these 13 s) without the phase-one LP, whose rows were not graded either.
    scenario = short("random-attitude", 13.0)
    result = run_mpc(
        scenario, solver, None, "mid", MPCSettings(horizon_s=0.5, deadline_s=math.inf), offline=False
    )
    assert result.fallbacks == 0, result.summary()["fallback_reasons"]
    assert result.emitted_excess_rel == 0.0


def test_the_session_closed_loop_equals_the_stateless_one() -> None:
    # The same short ride with the session (graded windows, warm starts) and stateless (each
    # window from its own start, the limits as they are): the same closed loop to the tolerance.
    scenario = short("doublet-pitch", 1.5)
    settings = MPCSettings(horizon_s=0.5, deadline_s=math.inf)
    kept = run_mpc(scenario, "fftcg_stored", None, "mid", settings, offline=False)
    cold = run_mpc(scenario, "fftcg_stored", None, "mid", settings, offline=False, native=False)
    assert kept.fallbacks == cold.fallbacks == 0
    assert kept.warm_started >= kept.steps - 2 and cold.warm_started == 0
    assert kept.extras["session_setups"] >= 1 and cold.extras["session_setups"] is None
    assert kept.trajectory.cost == pytest.approx(cold.trajectory.cost, rel=1e-6)
    lim = build_problem(scenario).limit_vector()[:2]
    du = np.abs(np.asarray(kept.trajectory.u_s) - np.asarray(cold.trajectory.u_s)) / lim
    assert np.max(du) < 1e-3


BUILTINS = ("doublet-pitch", "surge-ramp", "pitch-surge")
"""The committed builtin scenarios (4 s at 100 Hz; the random rides are in results/mpc_rides)."""


def _emitted_within_limits(scenario: Any, result: Any) -> None:
    u = np.asarray(result.trajectory.u_s)
    theta, v, d = platform_states(u, scenario.dt)
    lim = build_problem(scenario).limit_vector()
    assert np.all(np.abs(np.column_stack([u, theta, v, d])) <= lim)
    assert result.emitted_excess_rel == 0.0


@pytest.mark.parametrize("horizon", [0.5, 1.0, 2.0, 4.0])
@pytest.mark.parametrize("ride", BUILTINS)
def test_every_builtin_at_every_horizon_has_no_fallback(ride: str, horizon: float) -> None:
    # Issue 22: 0 fallbacks and 0 excess on every builtin at H = 0.5 .. 4 s, every sample a step.
    scenario = load_scenario(SCENARIOS / f"{ride}.toml")
    result = run_mpc(
        scenario,
        "fftcg_stored",
        None,
        "mid",
        MPCSettings(horizon_s=horizon, deadline_s=math.inf),
        offline=False,
    )
    assert result.fallbacks == 0, result.summary()["fallback_reasons"]
    _emitted_within_limits(scenario, result)


@pytest.mark.parametrize("solver", ["fftcg", "fftcg_stored"])
@pytest.mark.parametrize("ride", BUILTINS)
def test_a_window_longer_than_each_builtin_is_its_offline_optimum(ride: str, solver: str) -> None:
    # Every window is the tail of the offline problem from the state now (the principle of
    # optimality), so the closed loop's cost is the offline optimum: to 1e-6, never below it.
    scenario = load_scenario(SCENARIOS / f"{ride}.toml")
    settings = MPCSettings(horizon_s=100.0, every=10, deadline_s=math.inf)
    result = run_mpc(scenario, solver, None, "mid", settings)
    assert result.fallbacks == 0, result.summary()["fallback_reasons"]
    _emitted_within_limits(scenario, result)
    assert result.offline_status == "optimal"
    assert result.trajectory.cost == pytest.approx(result.J_offline, rel=1e-6)
    assert result.trajectory.cost >= result.J_offline * (1 - 1e-9)


@pytest.mark.parametrize("solver", ["fftcg", "fftcg_stored"])
def test_every_window_structure_is_prepared_before_the_loop(
    solver: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No window's kernels or compiled step are compiled or loaded inside the loop's clock.

    The windows prepared before the loop start at rest, so by its values the last of them (no
    terminal condition) is no window; the loop's later windows without a terminal condition are.
    Prepared as what they were, the first such window loaded its compiled step inside its step
    (35 ms against a median of 2 ms, the builtins at H = 0.5 .. 100 s). Every ``prepare`` the
    interior point runs inside a window's solve must find the structure prepared (0 s).
    """
    import qpwash.solvers.ipm.loop as loop

    monkeypatch.setattr(loop, "_PREPARED", set())
    inside: list[float] = []
    prepare = loop.prepare

    def recorded(stages: Any, model: Any = None, *, window: bool | None = None) -> float:
        seconds = prepare(stages, model, window=window)
        if window is None:  # the solve's own call (the loop's), not the backend's before the loop
            inside.append(seconds)
        return seconds

    monkeypatch.setattr(loop, "prepare", recorded)
    result = run_mpc(
        short("doublet-pitch", 2.0),
        solver,
        None,
        "mid",
        MPCSettings(horizon_s=0.5, deadline_s=math.inf),
        offline=False,
    )
    assert result.fallbacks == 0
    assert inside and max(inside) == 0.0
