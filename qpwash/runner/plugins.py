"""Extra backends for grid runs, named by the ``QPWASH_PLUGINS`` environment variable.

``QPWASH_PLUGINS="pkg.mod_a,pkg.mod_b"`` imports each module and adds the
backends of its ``backends() -> list[Backend]`` function (the interface of
the adapter modules in :mod:`qpwash.solvers`) to the registry, in the runner's
own process and, since the variable is inherited, in every child process
and Dask worker it starts. The built-in backends are never replaced. The
test-suite uses it for backends that raise, hang or exhaust memory.
"""

from __future__ import annotations

import importlib
import os

from ..errors import InputError
from ..solvers import register_backend

__all__ = ["PLUGINS_ENV", "load_plugins"]

PLUGINS_ENV = "QPWASH_PLUGINS"


def load_plugins(spec: str | None = None) -> list[str]:
    """Register the backends of the modules in ``spec`` (default: ``$QPWASH_PLUGINS``).

    Returns
    -------
    list of str
        Names of the backends added.

    Raises
    ------
    InputError
        If a module cannot be imported or has no ``backends()``.
    """
    spec = os.environ.get(PLUGINS_ENV, "") if spec is None else spec
    added = []
    for module_name in (m.strip() for m in spec.split(",")):
        if not module_name:
            continue
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise InputError(f"{PLUGINS_ENV}: cannot import {module_name!r} ({exc})") from None
        provider = getattr(module, "backends", None)
        if not callable(provider):
            raise InputError(f"{PLUGINS_ENV}: module {module_name!r} has no backends() function")
        for backend in provider():
            if register_backend(backend):
                added.append(backend.name)
    return added
