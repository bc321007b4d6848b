"""``qpwash recommend --online``: the backend that meets a deadline over a receding horizon.

From recorded mpc results (by default the ``results/*/`` written by ``qpwash
run`` from an mpc grid), at the requested horizon ``H`` (and accuracy, if
given), each backend and form is judged on equal terms: only the rides every
backend ran at that horizon count. A backend is eligible when, on every such
ride, no step fell back to its previous plan and nothing it emitted exceeded a
limit (``emitted_excess_rel`` 0; on a hexapod, the exact legs of every emitted
pose within the stroke). Among the eligible ones, a backend **meets** the
deadline ``S`` when no step of any of its runs took longer than ``S`` (every
step's latency is recorded); the others are ranked by the share of steps over
``S``, then by their 99th percentile. The answer gives each one's step latency
(median, p99, max over the rides), the share of steps over ``S`` and ``J_mpc /
J_offline``, with the machine the runs were made on: latencies are the
machine's, not the backend's.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import InputError
from .reportlib import grid_meta, unique_text
from .results import load_results, table_kind
from .stats import format_number

__all__ = ["OnlineCandidate", "OnlineRecommendation", "default_mpc_dirs", "recommend_online"]


@dataclass(frozen=True)
class OnlineCandidate:
    """One backend and form at the horizon, over the rides every backend ran."""

    solver: str
    form: str
    accuracy: str
    rides: int
    steps: int
    over: int
    """Steps that took longer than the deadline asked."""
    median_s: float
    p99_s: float
    max_s: float
    J_ratio: float
    """The largest ``J_mpc / J_offline`` over the rides."""
    reason: str = ""
    """Why the backend is not eligible (``""``: it is)."""

    @property
    def meets(self) -> bool:
        """Eligible and no step over the deadline."""
        return not self.reason and self.over == 0

    def line(self) -> str:
        """One line of figures."""
        share = 100.0 * self.over / self.steps if self.steps else math.nan
        stats = (("p50", self.median_s), ("p99", self.p99_s), ("max", self.max_s))
        ms = {k: format_number(1e3 * v) for k, v in stats}
        return (
            f"{self.solver} ({self.form}, {self.accuracy}): step median {ms['p50']} ms, "
            f"p99 {ms['p99']} ms, max {ms['max']} ms; "
            f"{format_number(share)} % of {self.steps} steps over the deadline; "
            f"J_mpc/J_offline <= {format_number(self.J_ratio, 6)} ({self.rides} ride(s))"
        )


@dataclass(frozen=True)
class OnlineRecommendation:
    """The answer of :func:`recommend_online`."""

    horizon_s: float
    deadline_s: float
    best: OnlineCandidate | None
    candidates: tuple[OnlineCandidate, ...] = ()
    rejected: tuple[OnlineCandidate, ...] = ()
    sources: tuple[str, ...] = ()
    context: dict[str, str] = field(default_factory=dict)

    def text(self) -> str:
        """The answer in words, with the figures behind it."""
        H, S = f"{self.horizon_s:g} s", f"{format_number(1e3 * self.deadline_s)} ms"
        if self.best is not None and self.best.meets:
            lines = [f"Meets a {S} deadline at H = {H}: {self.best.solver} (form {self.best.form})"]
        elif self.best is not None:
            lines = [f"No backend met a {S} deadline at H = {H} in every step; closest: {self.best.solver}"]
        else:
            lines = [f"No backend ran every ride at H = {H} without a fallback or an excess"]
        lines.append("  results: " + ", ".join(self.sources))
        lines += [f"  {k}: {v}" for k, v in self.context.items()]
        if self.candidates:
            lines += ["", "Eligible (no fallback, nothing emitted beyond a limit), best first:"]
            lines += [f"  {c.line()}" for c in self.candidates]
        if self.rejected:
            lines += ["", "Not eligible:"]
            lines += [f"  {c.solver} ({c.form}, {c.accuracy}): {c.reason}" for c in self.rejected]
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""

        def one(c: OnlineCandidate) -> dict[str, Any]:
            return {**c.__dict__, "meets": c.meets}

        return {
            "horizon_s": self.horizon_s,
            "deadline_s": self.deadline_s,
            "best": one(self.best) if self.best else None,
            "candidates": [one(c) for c in self.candidates],
            "rejected": [one(c) for c in self.rejected],
            "sources": list(self.sources),
            "context": dict(self.context),
        }


def default_mpc_dirs() -> list[Path]:
    """The mpc results shipped with qpwash: every ``results/*/`` whose ``grid.json`` says ``kind = "mpc"``."""
    root = Path(__file__).resolve().parents[2] / "results"
    return [sub for sub in sorted(root.glob("*/")) if grid_meta(sub).get("kind") == "mpc"]


def _latencies(row: pd.Series) -> np.ndarray:
    try:
        return np.asarray(json.loads(str(row["step_latencies_s"])), dtype=float)
    except (TypeError, ValueError, KeyError):
        return np.zeros(0)


def _judge(key: tuple[str, str, str], group: pd.DataFrame, deadline_s: float) -> OnlineCandidate:
    solver, form, accuracy = key
    times = np.concatenate([_latencies(r) for _, r in group.iterrows()] or [np.zeros(0)])
    reason = ""
    if (group["status"] == "error").any():
        reason = "a run ended in error: " + str(group.loc[group["status"] == "error", "message"].iloc[0])
    elif (pd.to_numeric(group["fallbacks"], errors="coerce").fillna(1) > 0).any():
        reason = f"{int(pd.to_numeric(group['fallbacks'], errors='coerce').sum())} step(s) fell back"
    elif "emitted_excess_rel" not in group or group["emitted_excess_rel"].isna().any():
        reason = "its runs predate the exact check of what is emitted (no emitted_excess_rel)"
    elif (group["emitted_excess_rel"] > 0).any():
        reason = f"emitted a limit exceeded by {group['emitted_excess_rel'].max():.2g} (relative)"
    elif "leg_excess_m" in group and (pd.to_numeric(group["leg_excess_m"], errors="coerce") > 0).any():
        reason = f"an emitted pose's exact legs exceeded the stroke by {group['leg_excess_m'].max():.2g} m"
    elif times.size == 0:
        reason = "no step latencies recorded"
    ratios = pd.to_numeric(group["J_ratio"], errors="coerce")
    return OnlineCandidate(
        solver=solver,
        form=form,
        accuracy=accuracy,
        rides=int(group["scenario"].nunique()),
        steps=int(times.size),
        over=int(np.sum(times > deadline_s)),
        median_s=float(np.median(times)) if times.size else math.nan,
        p99_s=float(np.percentile(times, 99)) if times.size else math.nan,
        max_s=float(np.max(times)) if times.size else math.nan,
        J_ratio=float(ratios.max()) if ratios.notna().any() else math.nan,
        reason=reason,
    )


def recommend_online(
    directories: list[Path], *, horizon_s: float, deadline_s: float, accuracy: str | None = None
) -> OnlineRecommendation:
    """The backend that meets ``deadline_s`` at horizon ``horizon_s`` in the recorded mpc runs.

    Raises
    ------
    InputError
        For a bad horizon or deadline, or when the directories hold no mpc run at that horizon.
    """
    if not (horizon_s > 0 and math.isfinite(horizon_s)):
        raise InputError(f"--horizon must be a number of seconds > 0, got {horizon_s}")
    if not (deadline_s > 0 and math.isfinite(deadline_s)):
        raise InputError(f"--deadline must be a number of seconds > 0, got {deadline_s}")
    frames, sources = [], []
    for directory in directories:
        frame = load_results(directory)
        if table_kind(frame) == "mpc":
            frames.append(frame)
            sources.append(str(directory))
    if not frames:
        where = ", ".join(str(d) for d in directories) or "results/"
        raise InputError(f"no mpc results found in {where}; run an mpc grid and pass --results DIR")
    data = pd.concat(frames, ignore_index=True)
    data = data[np.isclose(pd.to_numeric(data["horizon_s"], errors="coerce"), horizon_s)]
    if accuracy is not None:
        data = data[data["accuracy"] == accuracy]
    if data.empty:
        raise InputError(
            f"the mpc results hold no run at H = {horizon_s:g} s" + (f", {accuracy}" if accuracy else "")
        )
    keys = ["solver", "form", "accuracy"]
    rides = data.groupby(keys)["scenario"].apply(set)
    common = set.intersection(*rides.tolist())  # equal terms: the rides every backend ran
    data = data[data["scenario"].isin(common)]
    judged = [_judge((str(k[0]), str(k[1]), str(k[2])), g, deadline_s) for k, g in data.groupby(keys)]
    good = sorted((c for c in judged if not c.reason), key=lambda c: (c.over / max(c.steps, 1), c.p99_s))
    bad = sorted((c for c in judged if c.reason), key=lambda c: (c.solver, c.form))
    context = {"rides": ", ".join(sorted(map(str, common))), "measured on": unique_text(data["cpu"])}
    if "cpu_isa" in data:
        context["instruction set"] = unique_text(data["cpu_isa"])
    return OnlineRecommendation(
        horizon_s=horizon_s,
        deadline_s=deadline_s,
        best=good[0] if good else None,
        candidates=tuple(good),
        rejected=tuple(bad),
        sources=tuple(sources),
        context=context,
    )
