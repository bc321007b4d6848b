"""Minimal reproducer: DAQP dies of SIGSEGV, not MemoryError, when an allocation is refused.

Issue 22's SIGSEGV of DAQP in results/mpc (60 s random ride, H = 1 and 2 s, K = 1) came from the
offline reference solve of each mpc run, not from a window: ``run_mpc`` solved the whole ride
(N = 6000, a dense condensed QP of 12002 variables and ~24000 rows, several GiB) with the same
backend, under the runner's 8 GiB address-space limit (peak RSS 7.48 GiB in those rows). DAQP does
not check its ``malloc`` results (darnstrom/daqp ``src/api.c``, ``allocate_daqp_ldp`` writes
``work->scaling[i] = 1`` right after ``work->scaling = malloc(...)``), so the refused allocation is a
write through NULL. The windows themselves ran to the end at H = 1 and 2 s without a crash
(6001 windows each, no memory limit).

This script shows it on a QP of 800 variables and 1600 rows: each case runs in a forked child with
``RLIMIT_AS`` set a few MiB above what the child already maps, so that DAQP's workspace (its ``M``
alone is 10 MiB) does not fit:

1. ``daqp.solve`` itself: the child dies of SIGSEGV (up to ~10 MiB of headroom; at 20 MiB it solves);
2. qpwash's ``daqp`` backend on the same QP: ``status error``, ``native_status memory`` (the guard in
   ``qpwash.solvers.qpsolvers_.daqp_memory_shortfall`` refuses to call it), no crash;
3. DAQP inside CasADi (``casadi.conic("daqp")``): no more robust, the child dies of SIGABRT
   (``std::bad_alloc`` thrown where it cannot be caught); with room to spare, CasADi's bundled DAQP
   stops at ``EXIT_ITERLIMIT`` (-4) on this QP, which DAQP 0.11 solves.

    python experiments/daqp/oom_segfault.py
"""

from __future__ import annotations

import multiprocessing
import resource
import signal
from collections.abc import Callable

import numpy as np

from qpwash._util import mapped_bytes

N_VAR, N_ROW = 800, 1600


def _qp() -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(0)
    L = rng.standard_normal((N_VAR, N_VAR))
    H = L @ L.T / N_VAR + np.eye(N_VAR)
    f = rng.standard_normal(N_VAR)
    A = rng.standard_normal((N_ROW, N_VAR))
    return H, f, A, np.ones(N_ROW), -np.ones(N_ROW)


def direct(headroom_mib: float) -> str:
    import daqp

    H, f, A, bu, bl = _qp()
    sense = np.zeros(N_ROW, dtype=np.int32)
    _limit(headroom_mib)
    _x, _obj, exitflag, _info = daqp.solve(H, f, A, bu, bl, sense)
    return f"exitflag {exitflag}"


def qpwash_backend(headroom_mib: float) -> str:
    from qpwash.solvers import get_backend, get_profile

    H_, f, A, bu, _bl = _qp()

    class Form:  # the condensed form's attributes the adapter reads
        form = "condensed"
        dense = True
        n_var = N_VAR
        H = H_
        c = f
        G = A
        h = bu
        A_eq = b_eq = None
        lb = -10 * np.ones(N_VAR)
        ub = 10 * np.ones(N_VAR)

    solve = get_backend("daqp").solve
    _limit(headroom_mib)
    result = solve(Form(), get_profile("mid"))
    return f"status {result.status}, native {result.native_status}: {result.message}"


def casadi_daqp(headroom_mib: float) -> str:
    import casadi

    H, f, A, bu, bl = _qp()
    pattern = {"h": casadi.DM(H).sparsity(), "a": casadi.DM(A).sparsity()}
    solver = casadi.conic("s", "daqp", pattern, {"error_on_fail": False})
    Hd, Ad = casadi.DM(H), casadi.DM(A)
    _limit(headroom_mib)
    try:
        solver(h=Hd, g=f, a=Ad, lba=bl, uba=bu)
    except RuntimeError as exc:
        return "RuntimeError " + str(exc).strip().splitlines()[-1]
    return f"DAQP exit flag {solver.stats()['return_status']}"


def _limit(headroom_mib: float) -> None:
    limit = int(mapped_bytes()) + int(headroom_mib * 2**20)
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.RLIM_INFINITY))


def _child(case: Callable[[float], str], headroom: float) -> None:
    print(f"  headroom {headroom:5g} MiB: {case(headroom)}", flush=True)


def main() -> None:
    ctx = multiprocessing.get_context("fork")
    for case in (direct, qpwash_backend, casadi_daqp):
        print(f"{case.__name__} (n = {N_VAR}, m = {N_ROW}):", flush=True)
        for headroom in (5.0, 10.0, 200.0):
            child = ctx.Process(target=_child, args=(case, headroom))
            child.start()
            child.join()
            if child.exitcode:
                how = signal.Signals(-child.exitcode).name if child.exitcode < 0 else f"exit {child.exitcode}"
                print(f"  headroom {headroom:5g} MiB: the child died: {how}", flush=True)


if __name__ == "__main__":
    main()
