"""Solver backends, registered at one point (installed as ``qpwash.solvers``).

Each adapter module (``qpsolvers_``, ``cvxpy_``, ``ipm.backend``, ``papercg_``, ``hpipm_``,
``casadi_``) lists its
backends through a ``backends()`` function; this registry imports the
adapter modules by try-import, so a missing optional package only marks its
backends as not installed. Look-ups of an unknown or missing backend raise
:class:`~qpwash.errors.SolverNotFound` naming the installed ones and the
install command.
"""

from __future__ import annotations

import importlib
from functools import cache

from qpwash.errors import FormError, InputError, SolverNotFound

from .base import (
    FORM_KINDS,
    PROFILES,
    AccuracyProfile,
    Backend,
    BackendResult,
    Status,
    get_profile,
)
from .cpu import apply_piqp_build

__all__ = [
    "FORM_KINDS",
    "PROFILES",
    "AccuracyProfile",
    "Backend",
    "BackendResult",
    "Status",
    "all_backends",
    "get_backend",
    "get_profile",
    "installed_backends",
    "preferred_form",
    "register_backend",
    "resolve_form",
]

_ADAPTERS = ("qpsolvers_", "cvxpy_", "ipm.backend", "papercg_", "hpipm_", "casadi_")


def _piqp_build_error() -> InputError | None:
    """Apply ``QPWASH_PIQP_BUILD`` now, before anything imports PIQP (cvxpy and qpsolvers do at import)."""
    try:
        apply_piqp_build()
    except InputError as exc:  # raised by the registry's first use, where the CLI reports it
        return exc
    return None


_PIQP_BUILD_ERROR = _piqp_build_error()


@cache
def all_backends() -> dict[str, Backend]:
    """Every backend qpwash knows, keyed by name (installed or not).

    Raises
    ------
    InputError
        If ``QPWASH_PIQP_BUILD`` (:mod:`.cpu`, applied when this package is
        imported) names a build that cannot be loaded.
    """
    if _PIQP_BUILD_ERROR is not None:
        raise _PIQP_BUILD_ERROR
    registry: dict[str, Backend] = {}
    for module_name in _ADAPTERS:
        try:
            module = importlib.import_module(f"{__name__}.{module_name}")
        except ImportError:
            continue
        for backend in module.backends():
            registry[backend.name] = backend
    return registry


def register_backend(backend: Backend) -> bool:
    """Add ``backend`` to the registry unless its name is taken; return whether it was added.

    The one point where backends from outside the adapter modules (plugins,
    test doubles) enter; built-in backends are never replaced.
    """
    registry = all_backends()
    if backend.name in registry:
        return False
    registry[backend.name] = backend
    return True


def installed_backends() -> list[str]:
    """Names of the installed backends."""
    return sorted(name for name, b in all_backends().items() if b.installed)


def get_backend(name: str) -> Backend:
    """Return the installed backend ``name``.

    Raises
    ------
    SolverNotFound
        If ``name`` is unknown or not installed; the message lists the
        installed backends and, for a known one, the install command.
    """
    registry = all_backends()
    installed = ", ".join(installed_backends())
    if name not in registry:
        from qpwash._util import did_you_mean

        hint = did_you_mean(name, registry).split(";")[0]
        raise SolverNotFound(f"unknown solver {name!r}{hint}; installed solvers: {installed}")
    backend = registry[name]
    if not backend.installed:
        raise SolverNotFound(
            f"solver {name!r} is not installed (install it with: {backend.install}); "
            f"installed solvers: {installed}"
        )
    return backend


def preferred_form(backend: Backend) -> str:
    """The form used when none is asked for: ``lifted``, else ``operator``, else ``condensed``.

    The lifted form (sparse, stage-ordered) is the one most backends solve
    fastest; a backend that does not take it gets its operator form (fftcg) or
    its condensed form (dense active-set backends such as DAQP and quadprog).

    Parameters
    ----------
    backend
        A registered backend.

    Returns
    -------
    str
        A form request that :func:`resolve_form` accepts for ``backend``.
    """
    if "lifted" in backend.forms:
        return "lifted"
    if "operator" in backend.forms:
        return "operator"
    return "condensed"


def resolve_form(backend: Backend, form: str) -> str:
    """Turn a requested form into the concrete kind the backend accepts.

    The request is ``condensed``, ``lifted``, ``operator`` or a concrete kind.
    ``condensed`` means the backend's sparse condensed form when it has one, else
    the dense one.

    Raises
    ------
    FormError
        If the form is unknown or the backend does not accept it.
    """
    if form == "condensed":
        for kind in ("condensed-sparse", "condensed-dense"):
            if kind in backend.forms:
                return kind
    elif form in FORM_KINDS and form in backend.forms:
        return form
    known = ("condensed", *FORM_KINDS)
    if form not in known:
        from qpwash._util import did_you_mean

        raise FormError(f"unknown form {form!r}{did_you_mean(form, known)}")
    raise FormError(
        f"solver {backend.name!r} does not take the {form!r} form; it takes: {', '.join(backend.forms)}"
    )
