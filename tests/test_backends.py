"""The backend battery: every installed backend on every form it takes, at every profile.

Each run is judged against a reference optimum computed independently (DAQP,
dense condensed, high, cross-checked against Clarabel lifted). A run that
reports ``optimal`` must have a recomputed cost within the profile's tolerance
of the reference and meet every limit; a run that does not must be listed in
``EXPECTED_NON_OPTIMAL`` with the statuses it honestly reports. The table is
data, measured on this problem family (2-core CI machine, N = 80).
"""

from __future__ import annotations

import pytest
from qpwash.solvers import PROFILES, all_backends

from qpwash.pipeline import solve

from .conftest import make_scenario

RIDES = {
    "doublet-pitch": {"trajectory": {"builtin": "doublet-pitch"}},
    "surge-ramp": {"trajectory": {"builtin": "surge-ramp"}},
    "pitch-surge": {"trajectory": {"builtin": "pitch-surge"}},
    "random-head-offset": {
        "trajectory": {"builtin": "random", "duration": 4.0, "seed": 3},
        "simulator": {"head_offset": 0.8},
        "vestibular": {"preset": "reid-nahon"},
    },
}
DT = 0.05  # N = 80: every backend finishes in seconds
TIME_LIMIT_S = 5.0
COST_TOL = {"low": 1e-2, "mid": 1e-4, "high": 1e-6}
"""Relative cost tolerance of an ``optimal`` answer, per profile."""

ANY = ("low", "mid", "high")
ITERATIVE = {"inaccurate", "max_iter", "time_limit"}
# (backend, form) -> (profiles, allowed non-optimal statuses, why)
EXPECTED_NON_OPTIMAL: dict[tuple[str, str], tuple[tuple[str, ...], set[str], str]] = {
    ("osqp", "condensed-sparse"): (ANY, ITERATIVE, "ADMM: 4000 iterations are not enough at mid/high"),
    ("osqp", "lifted"): (ANY, ITERATIVE, "ADMM on the lifted form"),
    ("cvxpy-osqp", "condensed-sparse"): (ANY, ITERATIVE, "ADMM"),
    ("cvxpy-osqp", "lifted"): (ANY, ITERATIVE, "ADMM"),
    ("scs", "condensed-sparse"): (ANY, ITERATIVE, "ADMM (homogeneous self-dual)"),
    ("scs", "lifted"): (ANY, ITERATIVE, "ADMM (homogeneous self-dual)"),
    ("cvxpy-scs", "condensed-sparse"): (ANY, ITERATIVE, "ADMM"),
    ("cvxpy-scs", "lifted"): (ANY, ITERATIVE, "ADMM"),
    ("qpalm", "condensed-sparse"): (ANY, ITERATIVE, "proximal ALM stops loose of the limits"),
    ("qpalm", "lifted"): (ANY, ITERATIVE, "proximal ALM stops loose of the limits"),
    ("cvxpy-qpalm", "condensed-sparse"): (ANY, ITERATIVE, "proximal ALM"),
    ("cvxpy-qpalm", "lifted"): (ANY, ITERATIVE, "proximal ALM"),
    ("proxqp", "condensed-dense"): (ANY, ITERATIVE | {"infeasible"}, "reports infeasible on some rides"),
    ("proxqp", "condensed-sparse"): (ANY, ITERATIVE | {"infeasible"}, "reports infeasible on some rides"),
    ("proxqp", "lifted"): (ANY, ITERATIVE | {"infeasible"}, "proximal ALM"),
    ("cvxpy-proxqp", "condensed-sparse"): (ANY, ITERATIVE | {"infeasible"}, "proximal ALM"),
    ("cvxpy-proxqp", "lifted"): (ANY, ITERATIVE | {"infeasible"}, "proximal ALM"),
    ("ecos", "condensed-dense"): (ANY, {"inaccurate"}, "SOCP interior point via epigraph, loose at high"),
    ("cvxpy-ecos", "condensed-sparse"): (ANY, {"inaccurate"}, "SOCP via epigraph"),
    ("cvxpy-ecos", "lifted"): (ANY, {"inaccurate"}, "far from optimal; caught by the KKT re-check"),
    ("highs", "lifted"): (ANY, {"time_limit", "inaccurate"}, "HiGHS QP stalls on the lifted form"),
    ("cvxpy-highs", "lifted"): (ANY, {"time_limit", "inaccurate"}, "HiGHS QP stalls on the lifted form"),
    ("highs", "condensed-sparse"): (ANY, {"inaccurate"}, "HiGHS QP loose at high"),
    ("cvxpy-highs", "condensed-sparse"): (ANY, {"inaccurate"}, "HiGHS QP loose at high"),
    ("cvxpy-daqp", "condensed-sparse"): (("low",), {"inaccurate"}, "dual active set at 1e-3"),
    ("cvxpy-daqp", "lifted"): (("low",), {"inaccurate"}, "dual active set at 1e-3"),
    ("daqp", "condensed-dense"): (("low",), {"inaccurate"}, "dual active set at 1e-3"),
    ("fatrop", "lifted"): (
        ANY,
        {"inaccurate"},
        "FATROP relaxes its bounds by about 1e-8 (as Ipopt) and its tol is a scaled KKT error: "
        "the limit excess or the summed gap misses the profile",
    ),
    ("paper-cg", "operator"): (
        ANY,
        {"inaccurate"},
        "the paper's CG ignores the limits: it stops at the unconstrained minimiser, limits violated",
    ),
}


LOOSE_COST: dict[tuple[str, str], tuple[str, ...]] = {
    # Says optimal but the recomputed cost is outside COST_TOL (measured up to 17 % at low).
    ("highs", "condensed-sparse"): ("low",),
    ("highs", "lifted"): ("low",),
    ("cvxpy-highs", "condensed-sparse"): ("low",),
    ("cvxpy-highs", "lifted"): ("low",),
    ("cvxpy-ecos", "lifted"): ("low",),
}
"""(backend, form) -> profiles at which an ``optimal`` answer may be off in cost."""


@pytest.fixture(scope="module")
def references() -> dict[str, float]:
    # Compiled kernels are loaded before any timed solve (the runner's children do the same):
    # a first fftcg call that compiles them would otherwise spend the battery's 5 s time limit.
    for backend in all_backends().values():
        if backend.installed and backend.warmup is not None:
            backend.warmup()
    refs = {}
    for name, sections in RIDES.items():
        scenario = make_scenario(dt=DT, **sections)
        a = solve(scenario, "daqp", "condensed-dense", "high")
        b = solve(scenario, "clarabel", "lifted", "high")
        assert a.trajectory is not None and b.trajectory is not None
        assert a.trajectory.cost == pytest.approx(b.trajectory.cost, rel=1e-7)
        refs[name] = a.trajectory.cost
    return refs


CASES = [
    (b.name, form)
    for b in sorted(all_backends().values(), key=lambda b: b.name)
    if b.installed
    for form in b.forms
]


SLOW_CASES = {("cvxpy-proxqp", "lifted", "low"), ("cvxpy-proxqp", "lifted", "mid")}
"""Battery cases of a minute or more each on a 2-core machine: run with ``-m slow`` (high stays)."""

BATTERY = [
    pytest.param(
        backend,
        form,
        profile,
        id=f"{profile}-{backend}-{form}",
        marks=[pytest.mark.slow] if (backend, form, profile) in SLOW_CASES else [],
    )
    for profile in sorted(PROFILES)
    for backend, form in CASES
]


@pytest.mark.parametrize("backend, form, profile", BATTERY)
def test_backend_battery(references, backend: str, form: str, profile: str) -> None:
    allowed_profiles, allowed, _why = EXPECTED_NON_OPTIMAL.get((backend, form), ((), set(), ""))
    for ride, sections in RIDES.items():
        outcome = solve(make_scenario(dt=DT, **sections), backend, form, profile, time_limit_s=TIME_LIMIT_S)
        status = str(outcome.status)
        where = f"{backend} {form} {profile} {ride}: {status} ({outcome.native_status})"
        if status == "optimal":
            assert outcome.trajectory is not None
            gap = abs(outcome.trajectory.cost / references[ride] - 1.0)
            if profile not in LOOSE_COST.get((backend, form), ()):
                assert gap <= COST_TOL[profile], f"{where}: cost gap {gap:.1e}"
            assert outcome.trajectory.max_violation_rel <= PROFILES[profile].eps_abs, where
        else:
            assert profile in allowed_profiles and status in allowed, f"unexpected {where}"
        if backend.startswith("fftcg"):
            # Issue 4's accuracy target: within 1e-6 of the high reference from mid on, no limit exceeded.
            assert outcome.trajectory is not None
            assert outcome.trajectory.max_violation_rel <= 1e-9, where
            gap = abs(outcome.trajectory.cost / references[ride] - 1.0)
            assert gap <= (COST_TOL["low"] if profile == "low" else 1e-6), f"{where}: cost gap {gap:.1e}"


def test_every_listed_exception_is_a_real_backend() -> None:
    names = {(b.name, f) for b in all_backends().values() for f in b.forms}
    assert set(EXPECTED_NON_OPTIMAL) <= names
    assert set(LOOSE_COST) <= names
