"""Backends kept alive across receding-horizon windows: set up once, then updated and warm-started.

The windows of a receding horizon have the same matrices as long as their
length is the same (the dynamics, the weights, the terminal rows); only the
linear cost, the initial states and the limits' right-hand sides move. A
session keeps one solver object per structure and, from the second window
on, calls its update interface instead of a new set-up:

* **OSQP** (``osqp.OSQP``): ``update(q, l, u)`` and ``warm_start(x)`` with the
  previous plan shifted (the solver also keeps its previous dual);
* **PIQP** (``piqp.SparseSolver``): ``update(c, b, h_u, x_l, x_u)``, which
  reuses its symbolic factorisation (PIQP has no primal warm start);
* **HPIPM** (:class:`qpwash.solvers.hpipm_.HpipmSolver`): its dim, qp, sol,
  arg and workspace are allocated once; each window's stage data is copied
  into them and the IPM starts from the previous plan shifted
  (``warm_start = 1``, primal: HPIPM pushes the slacks and multipliers off
  zero itself);
* **qpOASES** (through CasADi, :class:`qpwash.solvers.casadi_.Conic`): one
  constructed solver; from the second call on CasADi calls qpOASES's
  ``hotstart`` from the previous window's active set and factorisation
  (CasADi passes ``H`` and ``A`` again, so qpOASES refactorises them);
* **FATROP** (through CasADi, :class:`qpwash.solvers.casadi_.FatropNlp`): one
  constructed solver per window length (CasADi's construction is the
  expensive part), started from the shifted plan (``x0``).

The profile's options are those of the stateless adapters
(:func:`qpwash.solvers.qpsolvers_.profile_options`,
:class:`~qpwash.solvers.hpipm_.HpipmSolver`,
:func:`qpwash.solvers.casadi_.conic_options`), so a session solves the same
problem to the same tolerances; the answer is translated into the same
:class:`~qpwash.solvers.base.BackendResult` (qpsolvers' multiplier
convention). Every other backend goes through its stateless adapter.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from .forms.ocp import ocp_form
from .solvers import AccuracyProfile, BackendResult
from .solvers.qpsolvers_ import _map_status, profile_options

__all__ = ["FFTCG_SESSIONS", "NATIVE_SESSIONS", "WARM_SESSIONS", "FftcgSession", "Session", "make_session"]

NATIVE_SESSIONS = ("osqp", "piqp", "hpipm", "qpoases", "fatrop")
"""Backends with a session (an update interface used across windows)."""
FFTCG_SESSIONS = ("fftcg", "fftcg_stored")
"""The in-house backends' window sessions (:class:`FftcgSession`)."""
WARM_SESSIONS = frozenset({"osqp", "hpipm", "fatrop"})
"""Sessions that take the shifted previous plan as a primal start (qpOASES warm-starts by itself)."""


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


class _QpsolversEngine:
    """OSQP or PIQP: set up on the sparse pieces, then ``update`` the vectors."""

    def __init__(self, solver: str, profile: AccuracyProfile) -> None:
        self.solver = solver
        self.profile = profile
        self.engine: Any = None
        self.sizes = (0, 0)
        self.pieces: tuple[Any, ...] = ()

    def key(self, qp: Any) -> tuple[Any, ...]:
        self.pieces = _pieces(qp)
        P, _, A, _, G, *_ = self.pieces
        return (qp.form, qp.n_var, A.shape, G.shape, P.nnz, A.nnz, G.nnz)

    def setup(self, qp: Any) -> None:
        P, q, A, b, G, h, lb, ub = self.pieces
        options = profile_options(self.solver, self.profile)
        self.sizes = (A.shape[0], G.shape[0])
        if self.solver == "osqp":
            import osqp

            engine = osqp.OSQP()
            C = sp.vstack([A, G, sp.eye(A.shape[1], format="csc")], format="csc")
            lower = np.concatenate([b, np.full(G.shape[0], -np.inf), lb])
            upper = np.concatenate([b, h, ub])
            engine.setup(sp.triu(P, format="csc"), q, C, lower, upper, verbose=False, **options)
        else:
            import piqp

            engine = piqp.SparseSolver()
            engine.settings.verbose = False
            for name, value in options.items():
                setattr(engine.settings, name, value)
            engine.setup(P, q, A, b, G, None, h, lb, ub)
        self.engine = engine

    def update(self, qp: Any) -> None:
        _, q, _, b, _, h, lb, ub = self.pieces
        if self.solver == "osqp":
            lower = np.concatenate([b, np.full(h.size, -np.inf), lb])
            upper = np.concatenate([b, h, ub])
            self.engine.update(q=q, l=lower, u=upper)
        else:
            self.engine.update(c=q, b=b, h_u=h, x_l=lb, x_u=ub)

    def run(self, qp: Any, initial: np.ndarray | None) -> tuple[BackendResult, bool]:
        m_eq, m_g = self.sizes
        warm = False
        if self.solver == "osqp":
            if initial is not None:
                self.engine.warm_start(x=np.asarray(initial, dtype=float))
                warm = True
            res = self.engine.solve(raise_error=False)
            native = str(getattr(res.info, "status", ""))
            found = native == "solved"
            x, y_all, iters = res.x, res.y, res.info.iter
            y = y_all[:m_eq] if m_eq else None
            z = y_all[m_eq : m_eq + m_g] if m_g else None
            z_box = y_all[m_eq + m_g :]
        else:
            import piqp

            status = self.engine.solve()
            native = str(status).split(".")[-1]
            found = status == piqp.PIQP_SOLVED
            r = self.engine.result
            x, iters = r.x, r.info.iter
            y = r.y if m_eq else None
            z = r.z_u if m_g else None
            z_box = r.z_bu - r.z_bl
        finite = x is not None and np.all(np.isfinite(x))
        return (
            BackendResult(
                x=np.array(x, dtype=float) if finite else None,
                status=_map_status(native, found),
                native_status=native,
                iterations=int(iters) if iters is not None else None,
                y=None if y is None else np.array(y, dtype=float),
                z=None if z is None else np.array(z, dtype=float),
                z_box=np.array(z_box, dtype=float),
                extras={"found": bool(found)},
            ),
            warm,
        )


class _HpipmEngine:
    """HPIPM's structs allocated once per stage dimensions; each window's data loaded into them."""

    def __init__(self, profile: AccuracyProfile) -> None:
        self.profile = profile
        self.engine: Any = None
        self.ocp: Any = None

    def key(self, qp: Any) -> tuple[Any, ...]:
        self.ocp = ocp_form(qp)
        return self.ocp.key()

    def setup(self, qp: Any) -> None:
        from .solvers.hpipm_ import HpipmSolver

        self.engine = HpipmSolver(self.ocp, self.profile)
        self.engine.load(self.ocp)

    def update(self, qp: Any) -> None:
        self.engine.load(self.ocp)

    def run(self, qp: Any, initial: np.ndarray | None) -> tuple[BackendResult, bool]:
        guess = self.ocp.stage_guess(initial) if initial is not None else None
        status, iterations = self.engine.solve(guess)
        return self.engine.result(self.ocp, status, iterations), guess is not None


class _CasadiEngine:
    """One constructed CasADi solver per window structure (qpOASES, FATROP)."""

    def __init__(self, solver: str, profile: AccuracyProfile) -> None:
        from .solvers import casadi_

        self.module = casadi_
        self.plugin = solver
        self.profile = profile
        self.engine: Any = None
        self.data: dict[str, Any] = {}
        self.ocp: Any = None
        self.layout: dict[str, Any] = {}

    def key(self, qp: Any) -> tuple[Any, ...]:
        if self.plugin == "fatrop":
            self.ocp = ocp_form(qp)
            self.layout = self.module.casadi_ocp(self.ocp)
            self.data = {k: self.layout[k] for k in ("g", "lba", "uba", "lbx", "ubx")}
            return ("fatrop", *self.ocp.key())
        self.data = self.module.condensed_data(qp)
        return (self.plugin, self.data["h"].shape, self.data["a"].shape)

    def setup(self, qp: Any) -> None:
        options = self.module.conic_options(self.plugin, self.profile)
        if self.plugin == "fatrop":
            self.engine = self.module.FatropNlp(self.layout, options)
        else:
            self.engine = self.module.Conic(self.plugin, self.data["h"], self.data["a"], options)

    def update(self, qp: Any) -> None:
        """Nothing to do: the data go in with the call."""

    def run(self, qp: Any, initial: np.ndarray | None) -> tuple[BackendResult, bool]:
        data = {k: v for k, v in self.data.items() if k != "m_g"}
        warm = self.engine.calls > 0 and self.plugin == "qpoases"  # qpOASES hot-starts by itself
        if self.plugin == "fatrop" and initial is not None:
            data["x0"] = self.module.layout_point(self.ocp, self.layout, initial)
            warm = True
        if self.plugin == "fatrop":
            result = self.module.call(
                self.engine, data, self.profile, lambda a: self.module.ocp_answer(self.ocp, self.layout, a)
            )
        else:
            result = self.module.call(
                self.engine, data, self.profile, lambda a: self.module.condensed_answer(self.data, a)
            )
        return result, warm


class FftcgSession:
    """``fftcg`` / ``fftcg_stored`` across the windows (:class:`qpwash.solvers.ipm.session.WindowSession`).

    The session builds each window's form itself (:meth:`form`: O(n), no FFT), keeps the stage
    model per window length, solves within limits graded along the window (never wider than the
    window's) and starts from the previous plan shifted; a warm window that stalls is solved again
    from a braking start, then (where there is none) from the phase-one LP's; a window with no
    strictly feasible start is refused (``error``: the loop falls back).
    """

    takes_initial = True

    def __init__(self, solver: str, profile: AccuracyProfile, every: int = 1) -> None:
        from .solvers.ipm import backend, session

        self.solver = solver
        self.profile = profile
        self._backend = backend
        segment = backend.SEGMENT if solver == "fftcg" else None
        self._engine = session.WindowSession(backend.settings(profile, segment), every=every)

    @property
    def setups(self) -> int:
        """Window structures set up (one per window length and terminal condition)."""
        return self._engine.setups

    @property
    def updates(self) -> int:
        """Windows solved on a structure set up before."""
        return self._engine.updates

    def form(self, problem: Any) -> Any:
        """The window's form (:meth:`qpwash.solvers.ipm.session.WindowSession.form`)."""
        return self._engine.form(problem)

    def solve(self, qp: Any, initial: np.ndarray | None = None) -> tuple[BackendResult, bool]:
        """Solve the window ``qp`` from ``initial`` (the shifted plan, the form's ``x``) if given."""
        t0 = time.perf_counter()
        shifted = None if initial is None else np.asarray(initial, dtype=float).reshape(qp.n_samples, 2)
        result = self._engine.solve(qp, shifted)
        out = self._backend.backend_result(result, warm_start=result.warm_start)
        out.solve_time_s = time.perf_counter() - t0
        return out, result.warm_start


class Session:
    """One backend across the windows; :meth:`solve` sets up or updates as the structure allows."""

    def __init__(self, solver: str, profile: AccuracyProfile) -> None:
        if solver not in NATIVE_SESSIONS:
            raise ValueError(f"no session for {solver!r}; sessions exist for {', '.join(NATIVE_SESSIONS)}")
        self.solver = solver
        self.profile = profile
        self._engine: Any
        if solver in ("osqp", "piqp"):
            self._engine = _QpsolversEngine(solver, profile)
        elif solver == "hpipm":
            self._engine = _HpipmEngine(profile)
        else:
            self._engine = _CasadiEngine(solver, profile)
        self._key: tuple[Any, ...] | None = None
        self.setups = 0
        self.updates = 0

    @property
    def takes_initial(self) -> bool:
        """Whether :meth:`solve` uses an initial point (the shifted previous plan)."""
        return self.solver in WARM_SESSIONS

    def solve(self, qp: Any, initial: np.ndarray | None = None) -> tuple[BackendResult, bool]:
        """Solve the window ``qp``; return the result and whether a warm start was used."""
        key = self._engine.key(qp)  # the form's data in the backend's terms (not timed, as before)
        t0 = time.perf_counter()
        fresh = key != self._key
        if fresh:
            self._engine.setup(qp)
            self._key = key
            self.setups += 1
        setup_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        if not fresh:
            self._engine.update(qp)
            self.updates += 1
        result, warm = self._engine.run(qp, initial)
        result.setup_time_s = setup_s
        result.solve_time_s = time.perf_counter() - t1
        result.extras["updated"] = not fresh
        return result, warm


def make_session(solver: str, profile: AccuracyProfile, every: int = 1) -> Session | FftcgSession | None:
    """A :class:`Session` (:class:`FftcgSession` for fftcg) for ``solver`` if it has one, else ``None``.

    ``every``: the inputs applied per control step (fftcg's windows leave those rows ungraded).
    """
    if solver in FFTCG_SESSIONS:
        return FftcgSession(solver, profile, every)
    return Session(solver, profile) if solver in NATIVE_SESSIONS else None
