"""Vocabulary shared by all backends: statuses, accuracy profiles, results.

One status vocabulary (:class:`Status`) is used everywhere; each adapter maps
its backend's own codes onto it and keeps the native code next to it.
Accuracy profiles follow qpbenchmark (absolute tolerance, zero relative
tolerance, a time limit) and are mapped onto each backend's option names by
its adapter; a backend's other defaults are never changed.
"""

from __future__ import annotations

import enum
import importlib.metadata
import importlib.util
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwash.errors import InputError

__all__ = [
    "FORM_KINDS",
    "PROFILES",
    "AccuracyProfile",
    "Backend",
    "BackendResult",
    "Status",
    "answered",
    "get_profile",
    "package_installed",
    "package_version",
]


def package_version(package: str) -> str:
    """Installed version of the distribution ``package``, or ``""``."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return ""


def package_installed(module: str) -> bool:
    """Whether the top-level module ``module`` can be found, without importing it.

    The registry decides what is installed this way, so that listing the
    backends (``qpwash solvers``) imports no solver stack; a package that is
    found but fails to import shows as ``status = error`` with the message
    when it is used.
    """
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


class Status(enum.StrEnum):
    """Outcome of one solve, shared by every backend."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    INFEASIBLE = "infeasible"
    ERROR = "error"

    def __str__(self) -> str:
        return self.value


FORM_KINDS = ("condensed-dense", "condensed-sparse", "lifted", "operator")
"""The concrete QP forms a backend may accept."""


@dataclass(frozen=True)
class AccuracyProfile:
    """Requested accuracy of a solve.

    Parameters
    ----------
    name
        ``low``, ``mid`` or ``high``.
    eps_abs
        Absolute tolerance on the primal residual, dual residual and duality gap.
    eps_rel
        Relative tolerance (0, as in qpbenchmark).
    time_limit_s
        Wall-clock limit passed to backends that support one [s].
    """

    name: str
    eps_abs: float
    eps_rel: float = 0.0
    time_limit_s: float = 600.0

    def __post_init__(self) -> None:
        if not (self.eps_abs > 0 and math.isfinite(self.eps_abs)):
            raise InputError(f"eps_abs must be finite and > 0, got {self.eps_abs}")
        if not (self.eps_rel >= 0 and math.isfinite(self.eps_rel)):
            raise InputError(f"eps_rel must be finite and >= 0, got {self.eps_rel}")
        if not self.time_limit_s > 0:
            raise InputError(f"time_limit_s must be > 0, got {self.time_limit_s}")

    def with_time_limit(self, seconds: float) -> AccuracyProfile:
        """Return a copy with another time limit."""
        return AccuracyProfile(self.name, self.eps_abs, self.eps_rel, float(seconds))


PROFILES: dict[str, AccuracyProfile] = {
    "low": AccuracyProfile("low", 1e-3),
    "mid": AccuracyProfile("mid", 1e-6),
    "high": AccuracyProfile("high", 1e-9),
}
"""The three profiles of qpbenchmark (its ``low_accuracy``, ``mid_accuracy``, ``high_accuracy``)."""


def get_profile(name: str) -> AccuracyProfile:
    """Return the profile ``name`` or raise :class:`~qpwash.errors.InputError`."""
    try:
        return PROFILES[name]
    except KeyError:
        from qpwash._util import did_you_mean

        raise InputError(f"unknown accuracy profile {name!r}{did_you_mean(name, PROFILES)}") from None


@dataclass
class BackendResult:
    """What an adapter returns: the backend's answer, translated, not judged.

    Multipliers follow qpsolvers' convention for
    ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b, lb <= x <= ub``:
    ``z >= 0`` for ``G``, ``y`` free for ``A``, ``z_box`` negative on active
    lower bounds and positive on active upper bounds.
    """

    x: NDArray[np.float64] | None
    status: Status
    native_status: str
    iterations: int | None = None
    setup_time_s: float = math.nan
    solve_time_s: float = math.nan
    y: NDArray[np.float64] | None = None
    z: NDArray[np.float64] | None = None
    z_box: NDArray[np.float64] | None = None
    message: str = ""
    extras: dict[str, Any] = field(default_factory=dict)


def answered(
    answer: dict[str, Any] | None, status: Status, native_status: str, iterations: int | None, **fields: Any
) -> BackendResult:
    """A :class:`BackendResult` from a mapped answer ``{x, y, z, z_box}`` (``None``: none came back).

    Without an answer, or with a non-finite ``x``, there is no solution to
    judge: ``x`` is ``None`` and an ``optimal`` claim becomes ``error``.
    ``fields`` are the result's other fields (times, message, extras).
    """
    if answer is None or answer.get("x") is None or not np.all(np.isfinite(answer["x"])):
        if status is Status.OPTIMAL:
            status = Status.ERROR
        return BackendResult(
            x=None, status=status, native_status=native_status, iterations=iterations, **fields
        )
    return BackendResult(
        x=answer["x"],
        status=status,
        native_status=native_status,
        iterations=iterations,
        y=answer.get("y"),
        z=answer.get("z"),
        z_box=answer.get("z_box"),
        **fields,
    )


@dataclass(frozen=True)
class Backend:
    """One registered solver backend.

    Parameters
    ----------
    name
        Name used on the command line (``--solver NAME``).
    family
        Adapter family (``qpsolvers``, ``cvxpy``, ``qpwash``).
    forms
        Concrete forms accepted, a subset of :data:`FORM_KINDS`.
    installed
        Whether the backend's package imports.
    version
        Version of the backend package, or ``""``.
    install
        Command that installs the backend.
    solve
        ``solve(form, profile) -> BackendResult``; ``form`` is a
        :class:`~qpwash.forms.CondensedQP`, :class:`~qpwash.forms.LiftedQP` or
        :class:`~qpwash.forms.OperatorQP`.
    description
        One line on the algorithm.
    warmup
        Optional ``warmup()`` that loads what the first solve would load
        lazily (compiled kernels); benchmark children call it before they take
        their memory baseline and start the clock.
    prepare
        Optional ``prepare(form, *, windows=False) -> seconds`` that compiles (or loads from a
        disk cache) whatever a solve of ``form`` would compile (fftcg's kernels generated for the
        form's structure; ``windows``: the form stands for a receding horizon's windows). Every
        path that times a solve calls it first, outside the clock
        (:func:`qpwash.pipeline.solve`, the runner's children, :func:`qpwash.mpc.run_mpc`, the
        baselines' comparisons through the pipeline), and reports its seconds as
        ``compile_time_s``.
    fft_spectra
        Whether the backend multiplies by the operator form's FFT kernels.
        ``False`` (``fftcg``: Riccati steps and state-space products) lets
        :func:`qpwash.pipeline.solve` release the spectra before the solve
        (:meth:`qpwash.forms.operator.ToeplitzFFT.release`): 48 bytes per
        sample less, and the judge's products run the recursion.
    """

    name: str
    family: str
    forms: tuple[str, ...]
    installed: bool
    version: str
    install: str
    solve: Callable[[Any, AccuracyProfile], BackendResult] | None
    description: str = ""
    warmup: Callable[[], None] | None = None
    fft_spectra: bool = True
    prepare: Callable[..., float] | None = None


def solve_parts(
    solve: Callable[[Any, AccuracyProfile], BackendResult], form: Any, profile: AccuracyProfile
) -> BackendResult:
    """Solve a six-DOF form pair by pair with a backend that takes 2-DOF forms only.

    The pairs are independent QPs (:mod:`qpwash.forms.stacked`), so the
    union of their answers is the answer of the whole. The status is the
    worst of the pairs' (the first that is not optimal, its message kept),
    times and iterations add, and the time limit is shared: each pair gets
    what the pairs before it left.
    """
    import time

    results: list[BackendResult] = []
    start = time.perf_counter()
    for part in form.parts:
        left = profile.time_limit_s - (time.perf_counter() - start)
        results.append(solve(part, profile.with_time_limit(max(left, 1e-3))))
    worst = next((r for r in results if r.status is not Status.OPTIMAL), results[0])

    def joined(name: str) -> NDArray[np.float64] | None:
        values = [getattr(r, name) for r in results]
        if any(v is None for v in values):
            return None
        return np.concatenate([np.asarray(v, dtype=float) for v in values])

    counts = [r.iterations for r in results]
    return BackendResult(
        x=joined("x"),
        status=worst.status,
        native_status=worst.native_status,
        iterations=None if None in counts else sum(c for c in counts if c is not None),
        setup_time_s=sum(r.setup_time_s for r in results),
        solve_time_s=sum(r.solve_time_s for r in results),
        y=joined("y"),
        z=joined("z"),
        z_box=joined("z_box"),
        message="; ".join(
            f"{pair}: {r.message}" for pair, r in zip(form.problem.pairs, results, strict=True) if r.message
        ),
        extras={
            "pairs": [{"status": str(r.status), "iterations": r.iterations, **r.extras} for r in results]
        },
    )
