"""qpwash's profile -> option mapping and status mapping against qpbenchmark's (issue 10).

``solvers/qpsolvers_.py`` claims qpbenchmark's mapping of the accuracy
profiles onto each backend's options; this checks it against qpbenchmark's own
``TestSet.define_solver_settings`` where qpbenchmark is installed (skipped
otherwise: it is not a test dependency).
"""

from __future__ import annotations

import pytest
from qpwash.solvers import PROFILES, Status
from qpwash.solvers.qpsolvers_ import _KNOWN, _map_status, profile_options

LIMIT_S = 10.0
EXTRA: dict[str, set[str]] = {}
"""Options qpwash passes that qpbenchmark does not (none: Clarabel's ``time_limit`` was one, see issue 10)."""


def _qpbenchmark_settings() -> dict[str, object]:
    qpbenchmark = pytest.importorskip("qpbenchmark")

    class _Empty(qpbenchmark.TestSet):
        description = title = "empty"
        sparse_only = False

        def __iter__(self):  # type: ignore[override]
            return iter(())

    return _Empty().solver_settings


@pytest.mark.parametrize("profile", ["low", "mid", "high"])
@pytest.mark.parametrize("solver", sorted(_KNOWN))
def test_profile_options_are_qpbenchmarks(solver: str, profile: str) -> None:
    settings = _qpbenchmark_settings()[f"{profile}_accuracy"]
    theirs = {k: v for k, v in settings[solver].items() if k not in ("predefined_options", "verbose")}
    ours = profile_options(solver, PROFILES[profile].with_time_limit(LIMIT_S))
    extra = EXTRA.get(solver, set())
    assert {k: v for k, v in ours.items() if k not in extra} == theirs
    assert set(ours) - set(theirs) == extra


@pytest.mark.parametrize(
    ("native", "found", "status"),
    [
        ("Solved", True, Status.OPTIMAL),
        ("PIQP_SOLVED", True, Status.OPTIMAL),
        ("PROXQP_SOLVED", True, Status.OPTIMAL),
        ("solved", True, Status.OPTIMAL),
        ("found", True, Status.OPTIMAL),
        ("not found", False, Status.ERROR),
        ("maximum iterations reached", False, Status.MAX_ITER),
        ("MaxIterations", False, Status.MAX_ITER),
        ("time limit exceeded", False, Status.TIME_LIMIT),
        ("run time limit reached", False, Status.TIME_LIMIT),
        ("solved (inaccurate - reached time_limit_secs)", False, Status.INACCURATE),
        ("solved_inaccurate", False, Status.INACCURATE),
        ("AlmostSolved", False, Status.INACCURATE),
        ("primal infeasible", False, Status.INFEASIBLE),
    ],
)
def test_optimal_iff_qpsolvers_found(native: str, found: bool, status: Status) -> None:
    """``backend_status == 'optimal'`` is qpsolvers' ``found`` on the statuses these backends give."""
    assert _map_status(native, found) is status
    assert (_map_status(native, found) is Status.OPTIMAL) == found
