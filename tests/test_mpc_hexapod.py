"""The receding horizon on a hexapod (issue 22): coupled windows, exact legs, fallbacks, ``--relinearise``."""

from __future__ import annotations

import copy
import functools
import json
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from qpwash.solvers import Status, get_backend, get_profile

import qpwash.mpc_coupled as mpc_coupled
from qpwash.cli import main
from qpwash.errors import InputError
from qpwash.forms import build_form
from qpwash.hexapod import exact_leg_report
from qpwash.mpc import MAX_RELINEARISE, MPCSettings, _Plant, run_mpc6
from qpwash.pipeline import reduce
from qpwash.scenario import scenario_from_dict
from qpwash.sixdof import SixDofProblem, certify6
from qpwash.workspace import coupling_rows

from .reference import certified_reference

HEXAPOD = {"preset": "generic", "l_min": 0.288, "l_max": 0.31, "relinearise": 6}  # binds on this ride
CYLINDER = {"radius": 0.03}
SIX: dict[str, Any] = {
    "dof": 6,
    "dt": 0.02,
    "trajectory": {"builtin": "random6", "duration": 0.6, "seed": 2, "rate_rms": 0.4, "acc_rms": 1.0},
    "vestibular": {"preset": "reid-nahon"},
    "simulator": {
        "preset": "eclipse-ii",
        "phi_max": 0.1,
        "theta_max": 0.1,
        "psi_max": 0.1,
        "hexapod": HEXAPOD,
        "cylinder": CYLINDER,
    },
}
SETTINGS = MPCSettings(horizon_s=0.2, deadline_s=math.inf, relinearise=3)


def problem(**simulator: Any) -> SixDofProblem:
    data = copy.deepcopy(SIX)
    data["simulator"].update(simulator)
    out = reduce(scenario_from_dict(data))
    assert isinstance(out, SixDofProblem)
    return out


@functools.cache
def reference() -> Any:
    """The certified offline optimum of the same problem (the sequential QP, PIQP or Clarabel)."""
    return certified_reference(problem(), "mid")


def exact_checks(six: SixDofProblem, u_s: np.ndarray) -> tuple[float, float]:
    """The closed loop's exact legs' worst excess [m] and the cylinder's relative excess, recomputed."""
    pose = six.pose(u_s)[: six.n]  # by each pair's kinematics, not the loop's sums
    ws = six.workspace
    assert ws is not None and ws.hexapod is not None
    cylinder = coupling_rows(None, cylinder_radius=ws.cylinder_radius, sides=ws.cylinder_sides)
    assert cylinder is not None
    return exact_leg_report(ws.hexapod, pose).worst, cylinder.excess_rel(pose)


@pytest.mark.parametrize(
    ("solver", "form"),
    [
        ("fftcg", "operator"),
        ("piqp", "lifted"),
        # The condensed window's terminal row v_n = 0 (its A_eq): the standard-form view once
        # dropped it, and reading the multipliers failed ("expected 0 entries, got 3").
        ("piqp", "condensed"),
    ],
)
def test_a_hexapod_ride_emits_within_the_exact_legs_and_every_limit(solver: str, form: str) -> None:
    six = problem()
    result = run_mpc6(six, solver, form, "mid", SETTINGS, offline=False)
    summary = result.summary()
    assert summary["coupled_pairs"] == ["pitch-surge", "roll-sway", "yaw-heave"]  # one joint window
    traj = result.trajectory
    legs, cylinder = exact_checks(six, traj.u_s)
    assert legs == 0.0 and cylinder == 0.0 and traj.max_violation_rel == 0.0
    assert summary["leg_excess_m"] == 0.0 and summary["emitted_excess_rel"] == 0.0
    # The legs matter here: some leg comes within 2 % of its stroke's end.
    assert min(summary["legs"]["margin"]) < 0.02 * (HEXAPOD["l_max"] - HEXAPOD["l_min"])
    assert result.fallbacks == 0, summary["fallback_reasons"]
    # Every plan applied was audited by its window's certificate, after the step's clock.
    assert summary["certified_steps"] >= result.steps, summary["certified_steps"]
    ref = reference()
    assert traj.cost >= ref.lower_bound - 1e-9 * max(1.0, abs(traj.cost)), (traj.cost, ref)


def test_a_plan_that_breaks_the_exact_legs_falls_back_to_the_previous_plan(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Rows widened by 2 % of the stroke on purpose (a fault injected: never done outside a test):
    # the window's plans reach beyond the exact legs and must not be applied.
    monkeypatch.setattr(mpc_coupled, "LEG_MARGIN_REL", -0.02)
    emitted: list[tuple[int, int, np.ndarray, np.ndarray | None]] = []  # (k0, plant, applied, previous plan)
    reasons: dict[int, str] = {}
    emit, step = _Plant.emit, mpc_coupled.CoupledWindow.step

    def spy_emit(self: _Plant, apply: np.ndarray, k0: int, plan: np.ndarray) -> None:
        emitted.append((k0, id(self), apply.copy(), None if self.plan is None else self.plan.copy()))
        emit(self, apply, k0, plan)

    def spy_step(self: Any, k0: int, *args: Any) -> Any:
        answer = step(self, k0, *args)
        reasons[k0] = answer.reason
        return answer

    monkeypatch.setattr(_Plant, "emit", spy_emit)
    monkeypatch.setattr(mpc_coupled.CoupledWindow, "step", spy_step)
    six = problem()
    settings = MPCSettings(horizon_s=0.2, deadline_s=math.inf)
    result = run_mpc6(six, "fftcg", "operator", "mid", settings, offline=False)
    summary = result.summary()
    assert summary["fallback_reasons"].get("the plan breaks the exact legs", 0) >= 1
    assert result.fallbacks == sum(1 for r in reasons.values() if r)  # one fallback per coupled window
    assert summary["refused_plan_legs_m"] > 0
    broken = [k0 for k0, r in reasons.items() if r == "the plan breaks the exact legs"]
    later = [
        (k0, applied, previous)
        for k0, _, applied, previous in emitted
        if k0 in broken and previous is not None
    ]
    assert later, "a fallback after the first step"
    for _, applied, previous in later:  # K = 1: the previous plan's next input, bit for bit
        np.testing.assert_array_equal(applied, previous[1:2])
    legs, cylinder = exact_checks(six, result.trajectory.u_s)
    assert legs == 0.0 and cylinder == 0.0 and summary["leg_excess_m"] == 0.0
    assert result.emitted_excess_rel == 0.0 and result.trajectory.max_violation_rel == 0.0


@pytest.mark.parametrize("value", [-1, True, 1.5, MAX_RELINEARISE + 1, "2"])
def test_relinearise_is_an_integer_in_range(value: Any) -> None:
    with pytest.raises(InputError, match="relinearise"):
        MPCSettings(horizon_s=1.0, relinearise=value)


def _toml(tmp_path: Path, hexapod: bool = True) -> Path:
    text = (
        'dof = 6\ndt = 0.02\n[trajectory]\nbuiltin = "random6"\nduration = 0.3\nseed = 2\n'
        "rate_rms = 0.4\nacc_rms = 1.0\n"
        '[simulator]\npreset = "eclipse-ii"\nphi_max = 0.1\ntheta_max = 0.1\npsi_max = 0.1\n'
        + ('[simulator.hexapod]\npreset = "generic"\nl_min = 0.288\nl_max = 0.31\n' if hexapod else "")
        + "[simulator.cylinder]\nradius = 0.03\n"
    )
    path = tmp_path / "hexapod.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text", ["-1", "x", str(MAX_RELINEARISE + 1)])
def test_the_cli_refuses_a_bad_relinearise_in_one_line(tmp_path: Path, capsys: Any, text: str) -> None:
    args = ["mpc", str(_toml(tmp_path)), "--solver", "fftcg", "--horizon", "0.2", "--relinearise", text]
    assert main([*args, "-o", str(tmp_path / "m.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--relinearise" in err[0]


@pytest.mark.parametrize("hexapod", [True, False])
def test_the_cli_takes_a_hexapod_or_cylinder_scenario(tmp_path: Path, hexapod: bool) -> None:
    out = tmp_path / "m.csv"
    args = [
        "mpc",
        str(_toml(tmp_path, hexapod)),
        "--solver",
        "fftcg",
        "--horizon",
        "0.2",
        "--deadline",
        "none",
    ]
    code = main([*args, "--relinearise", "3", "--no-offline", "-o", str(out)])
    summary = json.loads(out.with_suffix(".json").read_text())
    assert code == (1 if summary["fallbacks"] or summary["deadline_misses"] else 0)
    assert summary["emitted_excess_rel"] == 0.0 and summary["relinearise"] == 3
    if hexapod:
        assert summary["coupled_pairs"] == ["pitch-surge", "roll-sway", "yaw-heave"]
        assert summary["leg_excess_m"] == 0.0
    else:  # the cylinder reads x and y only: yaw-heave stays a window of its own
        assert summary["coupled_pairs"] == ["pitch-surge", "roll-sway"] and summary["legs"] is None


def test_a_pose_held_at_the_windows_end_keeps_its_leg_cut() -> None:
    # The whole c1722 ride (H = 1 s): the followed plan holds its last pose at the window's end,
    # where it met the same cut one step before. Kept inside by the ramp's step, that row lost a
    # ramp's step of its cut at every step, down to 3e-12 m, and from 63.5 s on every window had
    # no start (13547 fallbacks in a row). The cut must survive a hint a hair inside it.
    from qpwash.solvers import get_profile

    six = problem()
    margin = (1e-9, 1e-9)
    plants = [_Plant(p, margin) for p in six.problems]
    window = mpc_coupled.CoupledWindow(six, plants, None, "operator", get_profile("mid"), margin, 0)
    hexapod = six.workspace.hexapod  # type: ignore[union-attr]
    rows = 11

    def true_rows(z: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        q = np.tile([0.0, 0.0, z, 0.0, 0.0, 0.0], (rows, 1))
        c = coupling_rows(hexapod, pose0=q)
        assert c is not None
        F, lo, hi = (np.asarray(a) for a in c.at(rows))
        return q, F[:, :6], lo[:, :6], hi[:, :6]

    def slack(z: float) -> float:
        q, F, lo, hi = true_rows(z)
        v = F[-1] @ q[-1]
        return float(np.min(np.minimum(hi[-1] - v, v - lo[-1])))

    _, _, lo, hi = true_rows(0.0)
    width = float(hi[-1, 0] - lo[-1, 0])
    full = (
        margin[0] + margin[1] * 0.5 * width + window.leg_margin_m + (rows - 1) * mpc_coupled.RAMP_REL * width
    )
    target = full + 1e-9  # the previous plan converged a barrier's width inside its cut
    a, b = 0.0, 0.05  # heaves [m] whose tightest leg's slack is above / below the target
    assert slack(a) > target > slack(b)
    for _ in range(200):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if slack(mid) > target else (a, mid)
    q, F, lo_true, hi_true = true_rows(a)
    cut_rows = window.rows_about(q, q)
    assert cut_rows is not None
    v = F[-1] @ q[-1]
    upper = np.min(hi_true[-1] - v) < np.min(v - lo_true[-1])
    leg = int(np.argmin(hi_true[-1] - v if upper else v - lo_true[-1]))
    cut = hi_true[-1, leg] - cut_rows.hi[-1, leg] if upper else cut_rows.lo[-1, leg] - lo_true[-1, leg]
    assert cut == pytest.approx(full, rel=1e-9, abs=1e-15)  # a ramp's step (2.2e-8 m) less before
    inside = cut_rows.hi[-1, leg] - v[leg] if upper else v[leg] - cut_rows.lo[-1, leg]
    assert inside > 0.0  # and the hint is still strictly inside


WINDOWS = sorted((Path(__file__).parent / "data" / "coupled_windows").glob("window-*.pkl"))


def fftcg_and_piqp(window: SixDofProblem) -> dict[str, float]:
    """The cost of fftcg (operator) and of PIQP (lifted) on a coupled window, each if certified (mid)."""
    profile = get_profile("mid")
    costs = {}
    for name, kind in (("fftcg", "operator"), ("piqp", "lifted")):
        qp = build_form(window, kind)
        result = get_backend(name).solve(qp, profile)
        u6 = qp.to_inputs(result.x)
        lams = qp.limit_multipliers(result.y, result.z, result.z_box)
        cert = certify6(window, u6, lams, qp.coupling_multipliers(result.z))
        if result.status is Status.OPTIMAL and cert.passes(profile.eps_abs):
            costs[name] = cert.cost
    return costs


@pytest.mark.piqp
@pytest.mark.parametrize("path", WINDOWS, ids=[p.stem for p in WINDOWS])
def test_a_coupled_window_that_cycled_is_solved_and_certified(path: Path) -> None:
    """Three c1722 windows on which the interior point cycled (tests/data/coupled_windows/README.md).

    Fails without plain centring after a stall (``solvers/ipm/loop.py: _PLAIN_AFTER``) and with
    the stall rule that read alternating measures as progress (``_Progress``). The reference is
    the certificate; PIQP on the lifted form must agree where it is certified too.
    """
    costs = fftcg_and_piqp(pickle.loads(path.read_bytes()))
    assert "fftcg" in costs  # optimal, and its certificate passes
    if "piqp" in costs:
        assert costs["fftcg"] == pytest.approx(costs["piqp"], rel=1e-6, abs=1e-9)


@pytest.mark.piqp
@pytest.mark.parametrize("seed", [3, 4, 5])
def test_seeded_hexapod_rides_every_fftcg_window_is_piqps(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Seeded random rides on binding legs: the windows fftcg solved, solved again by PIQP.

    The two backends' closed loops differ by design (fftcg's cuts keep the followed plan
    inside, `HINT_KEEP_REL`; PIQP's rows are cut in full, so their legs are linearised about
    different plans): the comparison is window by window, on the windows fftcg's loop met. Every
    fourth window with coupled rows is solved by PIQP on the lifted form; where both certificates
    pass, the costs agree. fftcg's loop has no fallback and emits nothing beyond a limit.
    """
    data = copy.deepcopy(SIX)
    data["trajectory"].update(seed=seed, duration=0.5)
    six = reduce(scenario_from_dict(data))
    assert isinstance(six, SixDofProblem)
    windows: list[SixDofProblem] = []
    stack = mpc_coupled.stacked_form  # fftcg's windows: the session's pair forms, stacked

    def kept(window: SixDofProblem, kind: str, **kwargs: Any) -> Any:
        if window.coupling is not None:
            windows.append(window)
        return stack(window, kind, **kwargs)

    monkeypatch.setattr(mpc_coupled, "stacked_form", kept)
    result = run_mpc6(six, "fftcg", "operator", "mid", SETTINGS, offline=False)
    legs, cylinder = exact_checks(six, result.trajectory.u_s)
    assert legs == 0.0 and cylinder == 0.0 and result.emitted_excess_rel == 0.0
    assert result.fallbacks == 0, result.summary()["fallback_reasons"]
    compared = 0
    for window in windows[::4]:
        costs = fftcg_and_piqp(window)
        assert "fftcg" in costs
        if "piqp" in costs:
            compared += 1
            assert costs["fftcg"] == pytest.approx(costs["piqp"], rel=1e-6, abs=1e-9)
    assert windows and compared >= len(windows[::4]) // 2, (compared, len(windows[::4]))


def test_every_window_structure_of_a_hexapod_ride_is_prepared_before_the_loop(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """No kernel or compiled loop of a coupled ride's windows is loaded inside the loop's clock.

    The ride's last window (one sample: no coupled row reads a variable) solves its pairs apart;
    the three pairs share shapes and rows but not models, and the preparation before the loop took
    them for one structure: the last step loaded the other two (87-130 ms on the c1722 ride at
    H = 1 s, against a median of 13 ms). Every ``prepare`` inside a window's solve must find its
    structure prepared (0 s).
    """
    import qpwash.solvers.ipm.loop as loop

    monkeypatch.setattr(loop, "_PREPARED", set())
    inside: list[float] = []
    prepare = loop.prepare

    def recorded(stages: Any, model: Any = None, *, window: bool | None = None) -> float:
        seconds = prepare(stages, model, window=window)
        if window is None:  # the solve's own call, not the backend's before the loop
            inside.append(seconds)
        return seconds

    monkeypatch.setattr(loop, "prepare", recorded)
    result = run_mpc6(problem(), "fftcg", "operator", "mid", SETTINGS, offline=False)
    assert result.fallbacks == 0
    assert inside and max(inside) == 0.0, max(inside)
