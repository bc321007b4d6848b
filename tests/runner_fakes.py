"""Misbehaving backends for the runner tests, loaded through ``QPWASH_PLUGINS=tests.runner_fakes``.

* ``fake-raise`` raises inside the backend;
* ``fake-sleep`` never returns (the runner must kill it at the time limit);
* ``fake-hog`` allocates and touches 100 MB blocks up to 6 GB, which only the
  runner's memory limit stops (without it, it returns after using 6 GB);
* ``fake-crash`` aborts the process (SIGABRT), as a segfaulting native backend would.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from qpwash.solvers import AccuracyProfile, Backend, BackendResult, Status


def _raise(form: Any, profile: AccuracyProfile) -> BackendResult:
    raise RuntimeError("deliberate failure inside the backend")


def _sleep(form: Any, profile: AccuracyProfile) -> BackendResult:
    time.sleep(3600)
    raise AssertionError("unreachable")  # pragma: no cover


def _hog(form: Any, profile: AccuracyProfile) -> BackendResult:
    blocks = [np.ones(100 * 2**20 // 8) for _ in range(60)]  # 6 GB, touched
    return BackendResult(x=None, status=Status.ERROR, native_status=f"allocated {len(blocks)} blocks")


def _crash(form: Any, profile: AccuracyProfile) -> BackendResult:
    os.abort()


def backends() -> list[Backend]:
    """The fake backends (all take the lifted form)."""
    table = {"fake-raise": _raise, "fake-sleep": _sleep, "fake-hog": _hog, "fake-crash": _crash}
    return [
        Backend(
            name=name,
            family="test",
            forms=("lifted",),
            installed=True,
            version="0",
            install="(test only)",
            solve=solve,
            description="misbehaving test backend",
        )
        for name, solve in table.items()
    ]
