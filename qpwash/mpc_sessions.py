"""Backends kept alive across receding-horizon windows: set up once, then updated and warm-started.

The windows of a receding horizon have the same matrices as long as their
length is the same (the dynamics, the weights, the terminal rows); only the
linear cost, the initial states and the limits' right-hand sides move. A
session keeps one solver object per structure and, from the second window
on, calls its update interface instead of a new set-up:

* **OSQP** (``osqp.OSQP``): ``update(q, l, u)`` and ``warm_start(x)`` with the
  previous plan shifted (the solver also keeps its previous dual);
* **PIQP** (``piqp.SparseSolver``): ``update(c, b, h_u, x_l, x_u)``, which
  reuses its symbolic factorisation (PIQP has no primal warm start).

The profile's options are those of :func:`qpwash.solvers.qpsolvers_.profile_options`,
so a session solves the same problem to the same tolerances as the stateless
adapter; the answer is translated into the same
:class:`~qpwash.solvers.base.BackendResult` (qpsolvers' multiplier
convention). Every other backend goes through its stateless adapter.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from .solvers import AccuracyProfile, BackendResult
from .solvers.qpsolvers_ import _map_status, profile_options

__all__ = ["NATIVE_SESSIONS", "Session", "make_session"]

NATIVE_SESSIONS = ("osqp", "piqp")
"""Backends with a session (an update interface used across windows)."""


def _pieces(qp: Any) -> tuple[Any, ...]:
    """``P, q, A, b, G, h, lb, ub`` of a condensed or lifted form (sparse matrices)."""
    if qp.form == "lifted":
        P, q, A, b, G, h = qp.P, qp.q, qp.A, qp.b, qp.G, qp.h
    elif qp.form == "condensed":
        P, q, A, b, G, h = qp.H, qp.c, qp.A_eq, qp.b_eq, qp.G, qp.h
    else:
        raise ValueError(f"a session takes the condensed or the lifted form, not {qp.form!r}")
    n = qp.n_var
    P = sp.csc_matrix(P)
    A = sp.csc_matrix((0, n)) if A is None else sp.csc_matrix(A)
    b = np.zeros(0) if b is None else np.asarray(b, dtype=float)
    G = sp.csc_matrix((0, n)) if G is None else sp.csc_matrix(G)
    h = np.zeros(0) if h is None else np.asarray(h, dtype=float)
    return (
        P,
        np.asarray(q, dtype=float),
        A,
        b,
        G,
        h,
        np.asarray(qp.lb, dtype=float),
        np.asarray(qp.ub, dtype=float),
    )


class Session:
    """One backend across the windows; :meth:`solve` sets up or updates as the structure allows."""

    def __init__(self, solver: str, profile: AccuracyProfile) -> None:
        if solver not in NATIVE_SESSIONS:
            raise ValueError(f"no session for {solver!r}; sessions exist for {', '.join(NATIVE_SESSIONS)}")
        self.solver = solver
        self.profile = profile
        self._engine: Any = None
        self._key: tuple[Any, ...] | None = None
        self._sizes = (0, 0)
        self.setups = 0
        self.updates = 0

    def solve(self, qp: Any, initial: np.ndarray | None = None) -> tuple[BackendResult, bool]:
        """Solve the window ``qp``; return the result and whether a warm start was used."""
        P, q, A, b, G, h, lb, ub = _pieces(qp)
        key = (qp.form, qp.n_var, A.shape, G.shape, P.nnz, A.nnz, G.nnz)
        t0 = time.perf_counter()
        fresh = key != self._key
        if fresh:
            self._setup(P, q, A, b, G, h, lb, ub)
            self._key = key
            self.setups += 1
        setup_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        if not fresh:
            self._update(q, b, h, lb, ub)
            self.updates += 1
        warm = False
        if self.solver == "osqp" and initial is not None:
            self._engine.warm_start(x=np.asarray(initial, dtype=float))
            warm = True
        result = self._solve()
        result.setup_time_s = setup_s
        result.solve_time_s = time.perf_counter() - t1
        result.extras["updated"] = not fresh
        return result, warm

    # ------------------------------------------------------------ OSQP and PIQP
    def _setup(self, P: Any, q: Any, A: Any, b: Any, G: Any, h: Any, lb: Any, ub: Any) -> None:
        options = profile_options(self.solver, self.profile)
        self._sizes = (A.shape[0], G.shape[0])
        if self.solver == "osqp":
            import osqp

            engine = osqp.OSQP()
            C, lower, upper = self._stack(A, b, G, h, lb, ub)
            engine.setup(sp.triu(P, format="csc"), q, C, lower, upper, verbose=False, **options)
        else:
            import piqp

            engine = piqp.SparseSolver()
            engine.settings.verbose = False
            for name, value in options.items():
                setattr(engine.settings, name, value)
            engine.setup(P, q, A, b, G, None, h, lb, ub)
        self._engine = engine

    @staticmethod
    def _stack(A: Any, b: Any, G: Any, h: Any, lb: Any, ub: Any) -> tuple[Any, Any, Any]:
        n = A.shape[1]
        C = sp.vstack([A, G, sp.eye(n, format="csc")], format="csc")
        lower = np.concatenate([b, np.full(G.shape[0], -np.inf), lb])
        upper = np.concatenate([b, h, ub])
        return C, lower, upper

    def _update(self, q: Any, b: Any, h: Any, lb: Any, ub: Any) -> None:
        if self.solver == "osqp":
            lower = np.concatenate([b, np.full(h.size, -np.inf), lb])
            upper = np.concatenate([b, h, ub])
            self._engine.update(q=q, l=lower, u=upper)
        else:
            self._engine.update(c=q, b=b, h_u=h, x_l=lb, x_u=ub)

    def _solve(self) -> BackendResult:
        m_eq, m_g = self._sizes
        if self.solver == "osqp":
            res = self._engine.solve(raise_error=False)
            native = str(getattr(res.info, "status", ""))
            found = native == "solved"
            x, y_all, iters = res.x, res.y, res.info.iter
            y = y_all[:m_eq] if m_eq else None
            z = y_all[m_eq : m_eq + m_g] if m_g else None
            z_box = y_all[m_eq + m_g :]
        else:
            import piqp

            status = self._engine.solve()
            native = str(status).split(".")[-1]
            found = status == piqp.PIQP_SOLVED
            r = self._engine.result
            x, iters = r.x, r.info.iter
            y = r.y if m_eq else None
            z = r.z_u if m_g else None
            z_box = r.z_bu - r.z_bl
        status_ = _map_status(native, found)
        finite = x is not None and np.all(np.isfinite(x))
        return BackendResult(
            x=np.array(x, dtype=float) if finite else None,
            status=status_,
            native_status=native,
            iterations=int(iters) if iters is not None else None,
            y=None if y is None else np.array(y, dtype=float),
            z=None if z is None else np.array(z, dtype=float),
            z_box=np.array(z_box, dtype=float),
            extras={"found": bool(found)},
        )


def make_session(solver: str, profile: AccuracyProfile) -> Session | None:
    """A :class:`Session` for ``solver`` if it has one, else ``None``."""
    return Session(solver, profile) if solver in NATIVE_SESSIONS else None
