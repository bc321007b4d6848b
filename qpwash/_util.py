"""Small helpers shared by the modules (not public API)."""

from __future__ import annotations

import difflib
import resource
import sys
from collections.abc import Iterable

__all__ = ["did_you_mean", "mapped_bytes", "peak_rss_mb"]


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, with the full list.

    The closest is the most similar name (:func:`difflib.get_close_matches`, so
    ``fftcg_store`` suggests ``fftcg_stored`` rather than its prefix ``fftcg``);
    a name that starts one of the choices, or is started by one, is suggested
    only when no name is similar enough.
    """
    options = sorted(choices)
    close = difflib.get_close_matches(name, options, n=1, cutoff=0.5)
    close = close or [o for o in options if o.startswith(name) or name.startswith(o)]
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"{hint}; choices: {', '.join(options)}"


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far [MiB]."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports KiB, macOS bytes.
    return peak / 1024.0 if sys.platform != "darwin" else peak / 2**20


def mapped_bytes() -> float:
    """Virtual memory this process maps now (``VmSize``) [bytes]; NaN where ``/proc`` is not there.

    What counts against an address-space limit (``RLIMIT_AS``).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")
