"""The CPU a backend runs on: its instruction set, and which build of PIQP is loaded.

PIQP ships three builds of its extension in one wheel (``piqp_python_avx512``,
``piqp_python_avx2`` and the generic ``piqp_python``) and its ``__init__``
loads the widest one the CPU supports (``piqp.instruction_set``). The three
take different iteration paths: a QP that ends ``optimal`` with one build may
end ``max_iter`` with another. So every timing and every status that depends
on the machine carries :func:`instruction_set` and :func:`piqp_build`, and the
environment variable ``QPWASH_PIQP_BUILD`` (``avx512``, ``avx2`` or
``generic``) forces a build, for instance to run the test suite on the AVX2 or
the generic path of an AVX-512 machine::

    QPWASH_PIQP_BUILD=generic python -m pytest

The variable is read when :mod:`qpwash.solvers` is imported, before any
adapter imports PIQP (qpsolvers imports it at its own import).
"""

from __future__ import annotations

import os
import sys
import types
from functools import cache

from qpwash.errors import InputError

__all__ = [
    "PIQP_BUILDS",
    "PIQP_BUILD_ENV",
    "apply_piqp_build",
    "cpu_flags",
    "force_piqp_build",
    "instruction_set",
    "loadable_piqp_builds",
    "native_piqp_build",
    "piqp_build",
]

PIQP_BUILD_ENV = "QPWASH_PIQP_BUILD"
"""The environment variable that forces PIQP's build."""

PIQP_BUILDS = {"avx512": "piqp_python_avx512", "avx2": "piqp_python_avx2", "generic": "piqp_python"}
"""PIQP's builds, by the name ``QPWASH_PIQP_BUILD`` takes, and the extension module of each."""

_NEEDS = {"avx512": "avx512f", "avx2": "avx2", "generic": ""}


@cache
def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (lower case), from ``/proc/cpuinfo`` or NumPy's CPU dispatch table."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    try:  # other systems: the features NumPy detected at start-up
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:
        return frozenset()
    return frozenset(name.lower() for name, present in __cpu_features__.items() if present)


def instruction_set() -> str:
    """The widest vector instruction set of the CPU, as PIQP chooses by it: ``avx512f``, ``avx2`` or ``sse``.

    ``+fma`` is appended when the CPU has fused multiply-add (``"avx2+fma"``).
    """
    flags = cpu_flags()
    widest = "avx512f" if "avx512f" in flags else "avx2" if "avx2" in flags else "sse"
    return widest + ("+fma" if "fma" in flags else "")


def native_piqp_build() -> str:
    """The build PIQP loads on this CPU by itself (the widest it runs)."""
    flags = cpu_flags()
    return "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags else "generic"


def loadable_piqp_builds() -> list[str]:
    """The builds this CPU can run (``QPWASH_PIQP_BUILD`` accepts them), widest first."""
    flags = cpu_flags()
    return [build for build, needs in _NEEDS.items() if not needs or needs in flags]


def piqp_build() -> str:
    """The PIQP build loaded in this process (``avx512``, ``avx2``, ``generic``), or ``""`` if none is.

    Only reads ``sys.modules``: it never imports PIQP.
    """
    for build, module in PIQP_BUILDS.items():
        if f"piqp.{module}" in sys.modules:
            return build
    return ""


def force_piqp_build(build: str) -> None:
    """Make the next ``import piqp`` load ``build`` (``avx512``, ``avx2`` or ``generic``).

    PIQP's ``__init__`` picks its build from the flags of ``piqp.instruction_set``;
    a stand-in for that module, put in ``sys.modules`` before the import, sets
    them. It must run before PIQP is first imported.

    Raises
    ------
    InputError
        If ``build`` is not one of :data:`PIQP_BUILDS`, the CPU cannot run it,
        or another build is already loaded.
    """
    if build not in PIQP_BUILDS:
        raise InputError(f"{PIQP_BUILD_ENV}={build!r}: expected one of {', '.join(PIQP_BUILDS)}")
    needs = _NEEDS[build]
    if needs and needs not in cpu_flags():
        raise InputError(f"{PIQP_BUILD_ENV}={build!r}: this CPU has no {needs} ({instruction_set()})")
    loaded = piqp_build()
    if loaded and loaded != build:
        raise InputError(f"{PIQP_BUILD_ENV}={build!r}: PIQP's {loaded} build is already loaded")
    flags = types.ModuleType("piqp.instruction_set", "qpwash's stand-in: which PIQP build to load")
    for name in ("avx", "avx2", "avx512f", "fma"):
        setattr(flags, name, False)
    if build == "avx512":
        flags.avx = flags.avx2 = flags.fma = flags.avx512f = True  # type: ignore[attr-defined]
    elif build == "avx2":
        flags.avx = flags.avx2 = flags.fma = True  # type: ignore[attr-defined]
    sys.modules["piqp.instruction_set"] = flags


def apply_piqp_build() -> str:
    """Apply ``QPWASH_PIQP_BUILD`` if it is set; return the build asked for (``""`` if none)."""
    build = os.environ.get(PIQP_BUILD_ENV, "").strip().lower()
    if build:
        force_piqp_build(build)
    return build
