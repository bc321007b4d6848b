"""``qpwash recommend``: the fastest backend that succeeded reliably at a size and accuracy.

From recorded solver results (by default those shipped in ``results/``),
for each backend and form at the requested accuracy:

* **measured**: the requested N was run; its figures are used as they are;
* **interpolated**: N lies between two recorded sizes; the median time and
  memory are interpolated on log-log axes between them, and both sizes must
  be reliable;
* **extrapolated**: N is above the largest recorded size but at most
  :data:`EXTRAPOLATE_FACTOR` times it; the log-log slope of the (up to) three
  largest sizes (at least 1 for time) carries the time and the memory above
  the import baseline up, and the two largest sizes must be reliable;
* **nearest**: N is below the smallest recorded size (down to
  1/:data:`EXTRAPOLATE_FACTOR` of it); the smallest size's figures are used,
  an upper bound.

Reliable means a success rate (the ``success`` column: qpwash's verdict, the
same yardstick for every form, :mod:`qpwash.certificate`) of at least
``min_success`` at every size used. Backends are compared on equal terms: at
each recorded size only the instances (scenarios) that every backend recorded
at that size ran are used, so an instance that one backend never ran counts
for nobody (it is never a success, nor a failure that another backend is
charged alone). A rejection says why in words, with the measured number and
the tolerance of the first failed run. The reliable candidates measured
or interpolated at N rank first, by estimated time (build + setup + solve);
extrapolated or nearest-size ones follow, by time, and are chosen only when
no backend was recorded around N. The answer lists every candidate with its
figures and says how they were obtained.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import InputError
from ..solvers import get_profile
from .reportlib import grid_meta
from .results import load_results, table_kind
from .stats import fit_slope, format_number
from .verdict import failure_reason

__all__ = [
    "EXTRAPOLATE_FACTOR",
    "RESULTS_ENV",
    "Candidate",
    "Recommendation",
    "default_results_dirs",
    "recommend",
]

EXTRAPOLATE_FACTOR = 10.0
"""How far beyond (or below) the recorded sizes an estimate may reach."""

_AT_SIZE = ("measured", "interpolated")
"""Bases that rest on recorded sizes around N; they rank before extrapolated or nearest ones."""

RESULTS_ENV = "QPWASH_RESULTS"
"""Environment variable naming default results directories (``os.pathsep``-separated)."""


@dataclass(frozen=True)
class Candidate:
    """One backend and form, judged at the requested size.

    Attributes
    ----------
    solver, form
        The backend and concrete form.
    basis
        ``measured``, ``interpolated``, ``extrapolated``, ``nearest`` or ``none``.
    sizes
        The recorded sizes the estimate uses.
    success
        ``(successful runs, runs)`` at each of those sizes.
    time_s, memory_mb
        Estimated median time (build + setup + solve) [s] and peak RSS [MiB] at N.
    reliable
        Whether every size used reached the success threshold.
    reason
        Why it was rejected, or ``""``.
    """

    solver: str
    form: str
    basis: str
    sizes: tuple[int, ...]
    success: tuple[tuple[int, int], ...]
    time_s: float
    memory_mb: float
    reliable: bool
    reason: str = ""

    def describe(self) -> str:
        """``"interpolated between N = 10000 and 30000 (6/6, 6/6 runs succeeded)"``."""
        counts = ", ".join(f"{ok}/{n}" for ok, n in self.success)
        sizes = " and ".join(str(n) for n in self.sizes)
        where = {
            "measured": f"measured at N = {sizes}",
            "interpolated": f"interpolated (log-log) between N = {sizes}",
            "extrapolated": f"extrapolated from N = {sizes}",
            "nearest": f"nearest recorded size N = {sizes} (an upper bound)",
        }.get(self.basis, "no usable size")
        return f"{where} ({counts} runs succeeded)" if counts else where

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (non-finite numbers as ``None``)."""

        def clean(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "solver": self.solver,
            "form": self.form,
            "basis": self.basis,
            "sizes": list(self.sizes),
            "success": [list(s) for s in self.success],
            "time_s": clean(self.time_s),
            "peak_rss_mb": clean(self.memory_mb),
            "reliable": self.reliable,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class Recommendation:
    """The answer of :func:`recommend`: the choice, the other candidates and the rejected ones."""

    N: int
    accuracy: str
    min_success: float
    sources: tuple[str, ...]
    best: Candidate | None
    candidates: tuple[Candidate, ...] = ()
    rejected: tuple[Candidate, ...] = ()
    context: dict[str, str] = field(default_factory=dict)

    def text(self) -> str:
        """Human-readable answer with the figures behind it."""
        lines = []
        if self.best is None:
            lines.append(
                f"No backend succeeded reliably (success rate >= {self.min_success:.0%}) near N = {self.N} "
                f"at accuracy {self.accuracy} in the recorded results."
            )
        else:
            b = self.best
            lines += [
                f"Recommended for N = {self.N}, accuracy {self.accuracy}: {b.solver} (form {b.form})",
                f"  {b.describe()}:",
                f"  median time {format_number(b.time_s)} s (build + setup + solve), "
                f"peak RSS {format_number(b.memory_mb)} MiB",
            ]
        lines.append("  results: " + ", ".join(self.sources))
        for key, value in self.context.items():
            lines.append(f"  {key}: {value}")
        if self.candidates:
            lines += ["", "Reliable candidates (recorded around N first, then estimated), fastest first:"]
            width = max(len(f"{c.solver} ({c.form})") for c in self.candidates)
            for c in self.candidates:
                name = f"{c.solver} ({c.form})"
                lines.append(
                    f"  {name:<{width}}  {format_number(c.time_s):>9} s  "
                    f"{format_number(c.memory_mb):>9} MiB  {c.describe()}"
                )
        if self.rejected:
            lines += ["", "Not recommended:"]
            width = max(len(f"{c.solver} ({c.form})") for c in self.rejected)
            for c in self.rejected:
                lines.append(f"  {c.solver + ' (' + c.form + ')':<{width}}  {c.reason}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "N": self.N,
            "accuracy": self.accuracy,
            "min_success": self.min_success,
            "sources": list(self.sources),
            "best": self.best.as_dict() if self.best else None,
            "candidates": [c.as_dict() for c in self.candidates],
            "rejected": [c.as_dict() for c in self.rejected],
            "context": dict(self.context),
        }


def default_results_dirs() -> list[Path]:
    """The solver results shipped with qpwash.

    ``$QPWASH_RESULTS`` if set, else every ``results/*/`` of the source tree
    written by ``qpwash run`` from a solver grid (its ``grid.json`` says
    ``kind = "solvers"``).
    """
    env = os.environ.get(RESULTS_ENV)
    if env:
        return [Path(p) for p in env.split(os.pathsep) if p]
    root = Path(__file__).resolve().parents[2] / "results"
    tables = ("results.parquet", "results.csv", "journal.jsonl")
    return [
        sub
        for sub in sorted(root.glob("*/"))
        if grid_meta(sub).get("kind") == "solvers" and any((sub / name).is_file() for name in tables)
    ]


def _loglog(n0: float, y0: float, n1: float, y1: float, n: float) -> float:
    if not (y0 > 0 and y1 > 0):
        return math.nan
    t = (math.log(n) - math.log(n0)) / (math.log(n1) - math.log(n0))
    return math.exp((1 - t) * math.log(y0) + t * math.log(y1))


def _judge(solver: str, form: str, group: pd.DataFrame, N: int, min_success: float) -> Candidate:
    runs: dict[int, int] = {}
    oks: dict[int, int] = {}
    times: dict[int, float] = {}
    extras: dict[int, float] = {}
    for n, rows in group.groupby("N"):
        size = int(str(n))
        success = rows["success"].to_numpy(bool)
        runs[size], oks[size] = int(success.size), int(success.sum())
        good = rows[success]
        times[size] = float(np.median(good["total_time_s"].to_numpy(float))) if len(good) else math.nan
        extra = (good["peak_rss_mb"] - good["baseline_rss_mb"]).to_numpy(float)
        extras[size] = max(float(np.median(extra)), 1e-3) if len(good) else math.nan
    sizes = sorted(runs)
    baseline = float(np.nanmedian(group["baseline_rss_mb"].to_numpy(float)))

    def make(basis: str, used: list[int], time_s: float, extra: float, reason: str = "") -> Candidate:
        success = tuple((oks[n], runs[n]) for n in used)
        reliable = bool(used) and all(ok >= min_success * total and ok > 0 for ok, total in success)
        if not reliable and not reason:
            worst = min(used, key=lambda n: oks[n] / runs[n])
            failed = group[(group["N"] == worst) & ~group["success"]]
            statuses = ", ".join(f"{k} {v}" for k, v in failed["status"].value_counts().items())
            first = failure_reason(failed.iloc[0].to_dict()) if len(failed) else ""
            reason = f"{oks[worst]}/{runs[worst]} runs succeeded at N = {worst} ({statuses}): {first}"
        return Candidate(
            solver, form, basis, tuple(used), success, time_s, baseline + extra, reliable, reason
        )

    def at(n: int) -> tuple[float, float]:
        """Median time [s] and peak RSS above the import baseline [MiB] of the successful runs at n."""
        return times[n], extras[n]

    if N in sizes:
        return make("measured", [N], *at(N))
    lower = [n for n in sizes if n < N]
    upper = [n for n in sizes if n > N]
    if lower and upper:
        lo, hi = max(lower), min(upper)
        (t0, m0), (t1, m1) = at(lo), at(hi)
        return make("interpolated", [lo, hi], _loglog(lo, t0, hi, t1, N), _loglog(lo, m0, hi, m1, N))
    if lower:
        top = max(lower)
        if N > EXTRAPOLATE_FACTOR * top:
            return make(
                "none", [], math.nan, math.nan, f"not measured near N = {N} (largest recorded N = {top})"
            )
        used = sorted(lower)[-3:]
        fit_t = fit_slope(used, [at(n)[0] for n in used])
        fit_m = fit_slope(used, [at(n)[1] for n in used])
        t_top, m_top = at(top)
        slope_t = max(fit_t.slope, 1.0) if math.isfinite(fit_t.slope) else math.nan
        slope_m = max(fit_m.slope, 0.0) if math.isfinite(fit_m.slope) else math.nan
        return make(
            "extrapolated",
            used[-2:] if len(used) >= 2 else used,
            t_top * (N / top) ** slope_t,
            m_top * (N / top) ** slope_m,
        )
    bottom = min(upper)
    if N * EXTRAPOLATE_FACTOR < bottom:
        return make(
            "none", [], math.nan, math.nan, f"not measured near N = {N} (smallest recorded N = {bottom})"
        )
    return make("nearest", [bottom], *at(bottom))


def _common_instances(data: pd.DataFrame) -> pd.DataFrame:
    """Keep, at each N, the scenarios that every backend recorded at that N ran (equal terms)."""
    keep = []
    for _, at_n in data.groupby("N"):
        sets = [set(g["scenario"].astype(str)) for _, g in at_n.groupby(["solver", "form"])]
        common = set.intersection(*sets)
        keep.append(at_n[at_n["scenario"].astype(str).isin(common)])
    return pd.concat(keep) if keep else data


def recommend(
    directories: list[Path], *, N: int, accuracy: str = "mid", min_success: float = 1.0
) -> Recommendation:
    """Pick the fastest reliable backend for rides of ``N`` samples at ``accuracy``.

    Raises
    ------
    InputError
        For an unknown profile, or when the directories hold no solver results.
    """
    get_profile(accuracy)
    frames = []
    sources = []
    for directory in directories:
        frame = load_results(directory)
        if table_kind(frame) != "solvers":
            continue
        frames.append(frame)
        sources.append(str(directory))
    if not frames:
        where = ", ".join(str(d) for d in directories) or "results/"
        raise InputError(f"no solver results found in {where}; run a grid and pass --results DIR")
    data = pd.concat(frames, ignore_index=True)
    data = data[data["accuracy"] == accuracy]
    if data.empty:
        raise InputError(f"the results hold no run at accuracy {accuracy!r}")
    data = _common_instances(data)
    judged = [
        _judge(str(solver), str(form), group, N, min_success)
        for (solver, form), group in data.groupby(["solver", "form"])
    ]
    good = sorted(
        (c for c in judged if c.reliable and math.isfinite(c.time_s)),
        key=lambda c: (c.basis not in _AT_SIZE, c.time_s),
    )
    bad = [c for c in judged if c not in good]
    load = pd.to_numeric(data["load_avg_1m"], errors="coerce")
    context = {
        "measured on": "; ".join(sorted(set(map(str, data["cpu"].dropna())))),
        "machine load": f"median 1-min load average {np.nanmedian(load):.2f} when the runs started"
        if load.notna().any()
        else "-",
    }
    return Recommendation(
        N=N,
        accuracy=accuracy,
        min_success=min_success,
        sources=tuple(sources),
        best=good[0] if good else None,
        candidates=tuple(good),
        rejected=tuple(bad),
        context=context,
    )
