"""Where a row was measured: CPU, package versions, git revision, memory of the process.

Everything here is cheap and read-only; the runner adds it to every row.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from functools import cache
from pathlib import Path

from .. import __version__

__all__ = [
    "cpu_model",
    "git_revision",
    "lifetime_peak_rss",
    "process_memory",
    "read_peak_rss",
    "reset_peak_rss",
    "versions",
]

_PACKAGES = ("numpy", "scipy", "qpsolvers")
_PEAK_BEFORE_RESETS = [0.0]  # the largest high-water mark seen before a reset [MiB]


@cache
def cpu_model() -> str:
    """CPU model name and logical core count, e.g. ``"AMD EPYC 7B13 (2 cores)"``."""
    name = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    name = name or platform.processor() or platform.machine() or "unknown CPU"
    return f"{name} ({os.cpu_count() or 1} cores)"


@cache
def versions() -> str:
    """``"python 3.12.3; qpwash 0.1.0; numpy 2.1.0; ..."`` for the packages every run uses."""
    parts = [f"python {platform.python_version()}", f"qpwash {__version__}"]
    for package in _PACKAGES:
        try:
            parts.append(f"{package} {importlib.metadata.version(package)}")
        except importlib.metadata.PackageNotFoundError:
            continue
    return "; ".join(parts)


def git_revision(path: str | Path | None = None) -> str:
    """Short git revision of the checkout holding ``path`` (default: this package).

    ``-dirty`` is appended when tracked files differ from the commit; ``""``
    outside a git checkout.
    """
    where = Path(path) if path is not None else Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=where, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()

    try:
        rev = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return ""
    return f"{rev}-dirty" if dirty else rev


def read_peak_rss(pid: int) -> float:
    """High-water mark of the resident set of process ``pid`` (``VmHWM``) [MiB]; NaN if unreadable.

    Unlike ``ru_maxrss``, which survives ``execve`` and so includes the RSS of
    the parent that forked the child, ``VmHWM`` belongs to the child's own image.
    """
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


def process_memory() -> dict[str, float]:
    """``rss``, ``peak`` (high-water mark since the last reset) and ``vsize`` of this process [MiB].

    Read from ``/proc/self/status``; on other systems ``peak`` falls back to
    ``ru_maxrss`` and ``rss``/``vsize`` are NaN.
    """
    out = {"rss": float("nan"), "peak": float("nan"), "vsize": float("nan")}
    fields = {"VmRSS": "rss", "VmHWM": "peak", "VmSize": "vsize"}
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key in fields:
                    out[fields[key]] = float(value.split()[0]) / 1024.0
    except OSError:
        from .._util import peak_rss_mb

        out["peak"] = peak_rss_mb()
    return out


def reset_peak_rss() -> bool:
    """Reset this process's RSS high-water mark to its current RSS (Linux >= 4.0).

    Returns ``False`` where that is not possible, in which case ``peak`` in
    :func:`process_memory` keeps counting from the start of the process.
    """
    peak = process_memory()["peak"]
    if peak == peak:
        _PEAK_BEFORE_RESETS[0] = max(_PEAK_BEFORE_RESETS[0], peak)
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
    except OSError:
        return False
    return True


def lifetime_peak_rss() -> float:
    """Peak RSS of this process since it started [MiB], across :func:`reset_peak_rss` calls."""
    return max(_PEAK_BEFORE_RESETS[0], process_memory()["peak"])
