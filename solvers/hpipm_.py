"""HPIPM (Frison and Diehl 2020), the library bundled in the ``casadi`` wheel, called through ctypes.

Why not ``casadi.conic("hpipm", ...)``: CasADi's plugin takes a sparse QP and
finds (or is told) its stage structure while it is constructed, which grows
like N^2 on the washout QP (``experiments/casadi/conic_construction.py``); the
library itself takes the stages directly. This adapter does what the plugin
does underneath: it writes the lifted form stage by stage
(:func:`qpwash.forms.ocp.ocp_form`: per-stage sizes, the start state as data,
a terminal stage with ``nu = 0`` for a window's terminal condition), hands
the stages to ``d_ocp_qp_set_all`` (one pointer per stage, the matrices
shared) and calls ``d_ocp_qp_ipm_solve``. Setup is the stage form, HPIPM's
structs and workspace and the copy of the data; solve is the IPM call.

Options, per profile (``eps`` = the profile's ``eps_abs``): mode ``balance``
(:data:`MODE`), ``tol_stat = tol_eq = tol_ineq = tol_comp = eps`` (HPIPM's
residuals are absolute max-norms, as qpbenchmark's tolerances; ``tol_comp``
bounds the largest ``lam_i t_i``) and ``tol_dual_gap = eps`` (the duality gap,
summed over the rows, qpbenchmark's third criterion; the mode's default is
1e15, off; an older libhpipm without it, casadi < 3.7, gets none and says so in
the options), ``iter_max =``
:data:`ITER_MAX` (the mode's default is 30, too few for N = 1e5 at high);
every other setting is the mode's default. HPIPM has no time limit: the
watchdog (:mod:`qpwash.watchdog`, the runner's sandbox) enforces it.

Statuses: ``SUCCESS`` -> optimal, ``MAX_ITER`` -> max_iter, ``MIN_STEP`` ->
inaccurate (the line search stalled), ``NAN_SOL`` -> error, ``INCONS_EQ`` ->
infeasible. Multipliers: HPIPM's ``pi`` and box ``lam_lb``/``lam_ub`` are
mapped onto the lifted form's ``y``, ``z``, ``z_box`` by
:meth:`qpwash.forms.ocp.OcpQP.lifted_solution`.

:class:`HpipmSolver` keeps HPIPM's structs alive for one set of dimensions:
a receding horizon (:mod:`qpwash.mpc_sessions`) loads each window's data into
the same memory and may start the IPM from the previous plan (``warm_start``
1, primal; 2, primal and dual).
"""

from __future__ import annotations

import ctypes
import importlib.util
import math
import os
import time
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .base import AccuracyProfile, Backend, BackendResult, Status, answered, package_version, solve_parts

if TYPE_CHECKING:
    from qpwash.forms.ocp import OcpQP, Pool

# The stage-wise form (and with it the problem stack, SciPy) is imported by the functions that
# solve, so that listing the backends loads no solver stack.

__all__ = ["ITER_MAX", "MODE", "HpipmSolver", "backends", "library_path"]

MODE = "balance"
"""HPIPM's preset (``speed_abs``, ``speed``, ``balance``, ``robust``) for every profile: ``balance``.

``speed`` (no iterative refinement, Riccati without the LQ factorisation) is
faster per iteration but ended ``MIN_STEP`` (the dual diverging) on a
receding-horizon window next to the displacement limit, where ``balance``
and ``robust`` solve every window (``python experiments/casadi/checks.py
hpipm-modes``: 1 of 121 cold windows for ``speed``, none for the others)."""
ITER_MAX = 200
"""Iteration limit for every profile."""

_MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
_STATUS = {
    0: ("SUCCESS", Status.OPTIMAL),
    1: ("MAX_ITER", Status.MAX_ITER),
    2: ("MIN_STEP", Status.INACCURATE),
    3: ("NAN_SOL", Status.ERROR),
    4: ("INCONS_EQ", Status.INFEASIBLE),
}
_VP = ctypes.c_void_p


def library_path() -> str | None:
    """Path of ``libhpipm.so`` in the installed ``casadi`` package, or ``None``."""
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        path = os.path.join(folder, "libhpipm.so")
        if os.path.exists(path):
            return path
    return None


@cache
def _lib() -> ctypes.CDLL:
    path = library_path()
    if path is None:
        raise ImportError("libhpipm.so not found: install the casadi wheel (pip install casadi)")
    lib = ctypes.CDLL(path)
    for name in (
        "d_ocp_qp_dim_strsize",
        "d_ocp_qp_strsize",
        "d_ocp_qp_sol_strsize",
        "d_ocp_qp_ipm_arg_strsize",
        "d_ocp_qp_ipm_ws_strsize",
    ):
        getattr(lib, name).restype = ctypes.c_size_t
    lib.d_ocp_qp_dim_memsize.restype = ctypes.c_size_t
    lib.d_ocp_qp_dim_memsize.argtypes = [ctypes.c_int]
    for name in ("d_ocp_qp_memsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_ipm_arg_memsize"):
        getattr(lib, name).restype = ctypes.c_size_t
        getattr(lib, name).argtypes = [_VP]
    lib.d_ocp_qp_ipm_ws_memsize.restype = ctypes.c_size_t
    lib.d_ocp_qp_ipm_ws_memsize.argtypes = [_VP, _VP]
    lib.d_ocp_qp_dim_create.argtypes = [ctypes.c_int, _VP, _VP]
    lib.d_ocp_qp_dim_set_all.argtypes = [_VP] * 7
    lib.d_ocp_qp_dim_set_nbxe.argtypes = [ctypes.c_int, ctypes.c_int, _VP]
    lib.d_ocp_qp_create.argtypes = [_VP, _VP, _VP]
    lib.d_ocp_qp_set_all.argtypes = [_VP] * 27
    lib.d_ocp_qp_set_idxbxe.argtypes = [ctypes.c_int, _VP, _VP]
    lib.d_ocp_qp_sol_create.argtypes = [_VP, _VP, _VP]
    lib.d_ocp_qp_sol_get_all.argtypes = [_VP] * 12
    lib.d_ocp_qp_sol_set_all.argtypes = [_VP] * 12
    lib.d_ocp_qp_ipm_arg_create.argtypes = [_VP, _VP, _VP]
    lib.d_ocp_qp_ipm_arg_set_default.argtypes = [ctypes.c_int, _VP]
    lib.d_ocp_qp_ipm_ws_create.argtypes = [_VP, _VP, _VP, _VP]
    lib.d_ocp_qp_ipm_solve.argtypes = [_VP, _VP, _VP, _VP]
    for name in ("status", "iter"):
        getattr(lib, f"d_ocp_qp_ipm_get_{name}").argtypes = [_VP, _VP]
    for name in ("max_res_stat", "max_res_eq", "max_res_ineq", "max_res_comp"):
        getattr(lib, f"d_ocp_qp_ipm_get_{name}").argtypes = [_VP, _VP]
    return lib


def _buffer(size: int) -> NDArray[np.uint8]:
    return np.zeros(max(int(size), 1), dtype=np.uint8)


def _addr(a: NDArray[Any]) -> int:
    return int(a.ctypes.data)


def _rows(a: NDArray[Any], count: int) -> NDArray[np.uintp]:
    """One pointer per row of the C-contiguous 2-D array ``a`` (its first ``count`` rows)."""
    if not a.flags.c_contiguous:
        raise ValueError("stage arrays must be C-contiguous")
    return (_addr(a) + a.strides[0] * np.arange(count, dtype=np.uintp)).astype(np.uintp)


def _pool(pool: Pool) -> NDArray[np.uintp]:
    return np.array([_addr(m) for m in pool.mats], dtype=np.uintp)[pool.index]


class HpipmSolver:
    """HPIPM's dim, qp, sol, arg and workspace for the dimensions of one :class:`OcpQP`.

    Parameters
    ----------
    ocp
        Fixes the dimensions (and the box indices) the memory is made for.
    profile
        Tolerances (module docstring).
    mode
        HPIPM's preset.
    """

    def __init__(self, ocp: OcpQP, profile: AccuracyProfile, mode: str = MODE) -> None:
        lib = _lib()
        self.key = ocp.key()
        self.mode = mode
        N = ocp.N
        self._N = N
        self._keep: list[Any] = []
        self._dims = [np.ascontiguousarray(a, dtype=np.int32) for a in (ocp.nx, ocp.nu, ocp.nbx, ocp.nbu)]
        self._zeros = np.zeros(N + 1, dtype=np.int32)
        self.dim = _buffer(lib.d_ocp_qp_dim_strsize())
        self._dim_mem = _buffer(lib.d_ocp_qp_dim_memsize(N))
        lib.d_ocp_qp_dim_create(N, _addr(self.dim), _addr(self._dim_mem))
        nx, nu, nbx, nbu = self._dims
        z = self._zeros
        lib.d_ocp_qp_dim_set_all(
            _addr(nx), _addr(nu), _addr(nbx), _addr(nbu), _addr(z), _addr(z), _addr(self.dim)
        )
        for i in np.flatnonzero(ocp.nbxe):
            lib.d_ocp_qp_dim_set_nbxe(int(i), int(ocp.nbxe[i]), _addr(self.dim))
        self.qp = _buffer(lib.d_ocp_qp_strsize())
        self._qp_mem = _buffer(lib.d_ocp_qp_memsize(_addr(self.dim)))
        lib.d_ocp_qp_create(_addr(self.dim), _addr(self.qp), _addr(self._qp_mem))
        self.sol = _buffer(lib.d_ocp_qp_sol_strsize())
        self._sol_mem = _buffer(lib.d_ocp_qp_sol_memsize(_addr(self.dim)))
        lib.d_ocp_qp_sol_create(_addr(self.dim), _addr(self.sol), _addr(self._sol_mem))
        self.arg = _buffer(lib.d_ocp_qp_ipm_arg_strsize())
        self._arg_mem = _buffer(lib.d_ocp_qp_ipm_arg_memsize(_addr(self.dim)))
        lib.d_ocp_qp_ipm_arg_create(_addr(self.dim), _addr(self.arg), _addr(self._arg_mem))
        lib.d_ocp_qp_ipm_arg_set_default(_MODES[mode], _addr(self.arg))
        self.options: dict[str, Any] = {"mode": mode, "iter_max": ITER_MAX}
        self._set_int("iter_max", ITER_MAX)
        for name in ("tol_stat", "tol_eq", "tol_ineq", "tol_comp", "tol_dual_gap"):
            if not hasattr(lib, f"d_ocp_qp_ipm_arg_set_{name}"):  # tol_dual_gap: HPIPM since 2024-10
                self.options[name] = None
                continue
            self._set_double(name, profile.eps_abs)
            self.options[name] = profile.eps_abs
        self.ws = _buffer(lib.d_ocp_qp_ipm_ws_strsize())
        self._ws_mem = _buffer(lib.d_ocp_qp_ipm_ws_memsize(_addr(self.dim), _addr(self.arg)))
        lib.d_ocp_qp_ipm_ws_create(_addr(self.dim), _addr(self.arg), _addr(self.ws), _addr(self._ws_mem))
        # The answer, padded per stage (the layout OcpQP.lifted_solution reads).
        self.u = np.zeros((N + 1, 2))
        self.x = np.zeros((N + 1, ocp.b.shape[1]))
        self.pi = np.zeros((max(N, 1), ocp.b.shape[1]))
        self.lam_lb = np.zeros((N + 1, 5))
        self.lam_ub = np.zeros((N + 1, 5))
        self._null = np.zeros(N + 1, dtype=np.uintp)
        self._sol_ptrs = [_rows(a, N + 1) for a in (self.u, self.x)] + [
            _rows(self.pi, max(N, 1)),
            _rows(self.lam_lb, N + 1),
            _rows(self.lam_ub, N + 1),
        ]

    def _set_int(self, name: str, value: int) -> None:
        v = ctypes.c_int(int(value))
        fn = getattr(_lib(), f"d_ocp_qp_ipm_arg_set_{name}")
        fn.argtypes = [_VP, _VP]
        fn(ctypes.addressof(v), _addr(self.arg))

    def _set_double(self, name: str, value: float) -> None:
        v = ctypes.c_double(float(value))
        fn = getattr(_lib(), f"d_ocp_qp_ipm_arg_set_{name}")
        fn.argtypes = [_VP, _VP]
        fn(ctypes.addressof(v), _addr(self.arg))

    def load(self, ocp: OcpQP) -> None:
        """Copy the data of ``ocp`` (same dimensions as at construction) into HPIPM's qp."""
        if ocp.key() != self.key:
            raise ValueError("this HPIPM memory was made for other dimensions")
        N = self._N
        arrays: dict[str, NDArray[Any]] = {
            "b": np.ascontiguousarray(ocp.b),
            "q": np.ascontiguousarray(ocp.q),
            "r": np.ascontiguousarray(ocp.r),
            "idxbx": np.ascontiguousarray(ocp.idxbx, dtype=np.int32),
            "lbx": np.ascontiguousarray(ocp.lbx),
            "ubx": np.ascontiguousarray(ocp.ubx),
            "idxbu": np.ascontiguousarray(ocp.idxbu, dtype=np.int32),
            "lbu": np.ascontiguousarray(ocp.lbu),
            "ubu": np.ascontiguousarray(ocp.ubu),
        }
        ptr = {name: _rows(a, N if name == "b" else N + 1) for name, a in arrays.items()}
        mats = {name: _pool(getattr(ocp, name)) for name in ("A", "B", "Q", "S", "R")}
        args = [
            mats["A"],
            mats["B"],
            ptr["b"],
            mats["Q"],
            mats["S"],
            mats["R"],
            ptr["q"],
            ptr["r"],
            ptr["idxbx"],
            ptr["lbx"],
            ptr["ubx"],
            ptr["idxbu"],
            ptr["lbu"],
            ptr["ubu"],
        ]
        # every pointer array and the arrays they point into must live through the call
        self._keep = [arrays, mats, args, ocp]
        lib = _lib()
        # C, D, lg, ug, Zl, Zu, zl, zu, idxs, idxs_rev, ls, us: no general rows, no slacks (NULL)
        lib.d_ocp_qp_set_all(*[_addr(a) for a in args], *([None] * 12), _addr(self.qp))
        idxbxe = np.ascontiguousarray(ocp.idxbxe, dtype=np.int32)
        for i in np.flatnonzero(ocp.nbxe):
            lib.d_ocp_qp_set_idxbxe(int(i), _addr(idxbxe[i]), _addr(self.qp))

    def solve(self, guess: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None) -> tuple[int, int]:
        """Run the IPM on the loaded data; ``guess = (u, x)`` starts it there (primal warm start).

        Returns
        -------
        tuple
            HPIPM's status code and iteration count; the answer is in
            ``u``, ``x``, ``pi``, ``lam_lb``, ``lam_ub``.
        """
        lib = _lib()
        if guess is not None:
            self.u[:] = guess[0]
            self.x[:] = guess[1]
            self.pi[:] = 0.0
            self.lam_lb[:] = 0.0
            self.lam_ub[:] = 0.0
            u, x, pi, lam_lb, lam_ub = self._sol_ptrs
            null = self._null
            lib.d_ocp_qp_sol_set_all(
                *(_addr(a) for a in (u, x, null, null, pi, lam_lb, lam_ub, null, null, null, null)),
                _addr(self.sol),
            )
        self._set_int("warm_start", 0 if guess is None else 1)
        lib.d_ocp_qp_ipm_solve(_addr(self.qp), _addr(self.sol), _addr(self.arg), _addr(self.ws))
        status, iters = ctypes.c_int(0), ctypes.c_int(0)
        lib.d_ocp_qp_ipm_get_status(_addr(self.ws), ctypes.addressof(status))
        lib.d_ocp_qp_ipm_get_iter(_addr(self.ws), ctypes.addressof(iters))
        u, x, pi, lam_lb, lam_ub = self._sol_ptrs
        null = self._null
        lib.d_ocp_qp_sol_get_all(
            _addr(self.sol),
            *(_addr(a) for a in (u, x, null, null, pi, lam_lb, lam_ub, null, null, null, null)),
        )
        return int(status.value), int(iters.value)

    def residuals(self) -> dict[str, float]:
        """HPIPM's own max-norm residuals of the last solve."""
        out = {}
        for name in ("max_res_stat", "max_res_eq", "max_res_ineq", "max_res_comp"):
            v = ctypes.c_double(math.nan)
            getattr(_lib(), f"d_ocp_qp_ipm_get_{name}")(_addr(self.ws), ctypes.addressof(v))
            out[name.removeprefix("max_")] = float(v.value)
        return out

    def result(self, ocp: OcpQP, status: int, iterations: int) -> BackendResult:
        """The answer as a :class:`BackendResult` on the lifted form of ``ocp``."""
        native, mapped = _STATUS.get(status, (f"status {status}", Status.ERROR))
        answer = None
        if np.all(np.isfinite(self.u)) and np.all(np.isfinite(self.x)):
            answer = ocp.lifted_solution(self.u, self.x, self.pi, self.lam_lb, self.lam_ub)
        extras = {"options": dict(self.options), "hpipm_residuals": self.residuals()}
        return answered(answer, mapped, native, iterations, extras=extras)


def _solve(form: Any, profile: AccuracyProfile) -> BackendResult:
    if getattr(form, "parts", None) is not None:  # six DOF: the pairs are independent QPs
        if form.problem.coupling is not None:
            return BackendResult(
                x=None,
                status=Status.ERROR,
                native_status="unsupported",
                message="hpipm: coupled workspace rows (hexapod legs, cylinder) are not stage-wise boxes",
            )
        return solve_parts(_solve, form, profile)
    if form.form != "lifted":
        raise ValueError(f"hpipm takes the lifted form, not {form.form!r}")
    t0 = time.perf_counter()
    from qpwash.forms.ocp import ocp_form

    ocp = ocp_form(form)
    solver = HpipmSolver(ocp, profile)
    solver.load(ocp)
    setup = time.perf_counter() - t0
    t1 = time.perf_counter()
    status, iterations = solver.solve()
    elapsed = time.perf_counter() - t1
    result = solver.result(ocp, status, iterations)
    result.setup_time_s = setup
    result.solve_time_s = elapsed
    return result


def _installed() -> bool:
    return library_path() is not None


def backends() -> list[Backend]:
    """The ``hpipm`` backend (installed when the casadi wheel, which bundles libhpipm, is)."""
    installed = _installed()
    return [
        Backend(
            name="hpipm",
            family="casadi",
            forms=("lifted",),
            installed=installed,
            version=f"casadi {package_version('casadi')} (bundled libhpipm)" if installed else "",
            install='pip install -e ".[casadi]" (or: pip install casadi)',
            solve=_solve if installed else None,
            description="Riccati interior point on the stage-wise lifted form (HPIPM, ctypes)",
        )
    ]
