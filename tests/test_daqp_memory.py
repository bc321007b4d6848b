"""DAQP under an address-space limit: qpwash refuses the call instead of letting DAQP crash.

DAQP does not check its allocations (a refused ``malloc`` is a SIGSEGV,
``experiments/daqp/oom_segfault.py``); the experiment runner sets
``RLIMIT_AS``, which is how the mpc grid's offline DAQP solves of a 60 s ride
died (issue 22). The guard must say ``error`` / ``memory`` and leave the
process alive.
"""

from __future__ import annotations

import multiprocessing
import os
import resource

import numpy as np
import pytest
from qpwash.solvers import Status, get_backend, get_profile
from qpwash.solvers.qpsolvers_ import daqp_memory_shortfall

from qpwash._util import mapped_bytes
from qpwash.forms import build_form
from qpwash.problem import build_problem

from .conftest import make_scenario


def _child(conn: object, headroom_mib: float) -> None:
    qp = build_form(
        build_problem(make_scenario(dt=0.01, trajectory={"duration": 12.0})), "condensed", dense=True
    )
    solve = get_backend("daqp").solve
    resource.setrlimit(
        resource.RLIMIT_AS, (int(mapped_bytes()) + int(headroom_mib * 2**20), resource.RLIM_INFINITY)
    )
    result = solve(qp, get_profile("mid"))
    conn.send((str(result.status), result.native_status, result.message))  # type: ignore[attr-defined]


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
def test_daqp_is_not_called_when_its_workspace_cannot_be_allocated() -> None:
    ctx = multiprocessing.get_context("fork")
    receiver, sender = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(sender, 4.0))
    child.start()
    child.join(120)
    assert child.exitcode == 0, f"the child died (exit {child.exitcode}): DAQP was called"
    status, native, message = receiver.recv()
    assert (status, native) == ("error", "memory")
    assert "address-space limit" in message and "SIGSEGV" in message


def test_no_shortfall_without_a_limit_or_for_small_problems() -> None:
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        assert daqp_memory_shortfall(10**5, 10**6) == ""  # no limit: nothing to refuse
    assert daqp_memory_shortfall(10, 30) == ""


def test_daqp_still_solves_under_a_generous_limit() -> None:
    scenario = make_scenario(dt=0.05)
    qp = build_form(build_problem(scenario), "condensed", dense=True)
    result = get_backend("daqp").solve(qp, get_profile("mid"))
    assert result.status is Status.OPTIMAL and result.x is not None and np.all(np.isfinite(result.x))


def test_mpc_offline_reference_of_a_dense_backend_beyond_the_cap_is_piqp_lifted() -> None:
    from qpwash.mpc import DENSE_OFFLINE_MAX_N, _offline

    long = build_problem(
        make_scenario(dt=0.01, trajectory={"builtin": "random", "duration": 21.0, "seed": 1})
    )
    assert long.N > DENSE_OFFLINE_MAX_N
    cost, status = _offline(long, "daqp", "condensed-dense", "mid")
    assert status == f"optimal (by piqp:lifted: the dense condensed form of N = {long.N} is not built)"
    short = build_problem(make_scenario(dt=0.05))
    cost_daqp, status_daqp = _offline(short, "daqp", "condensed-dense", "mid")
    cost_piqp, _ = _offline(short, "piqp", "lifted", "mid")
    assert status_daqp == "optimal" and cost_daqp == pytest.approx(cost_piqp, rel=1e-5)
    assert np.isfinite(cost)
