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
machine's, not the backend's: only the runs on the machine of the newest run
count, and runs that predate the exact check of what is emitted are set aside
(both said in the answer).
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
    elif (group["emitted_excess_rel"] > 0).any():  # every run here has it (_comparable)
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


def _comparable(data: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """The runs that can be compared: with the exact check, on the machine of the newest run.

    Runs without ``emitted_excess_rel`` predate the exact check of what is emitted: they prove
    nothing about limits, so they are set aside rather than held against the backend (a run that
    ended in error is kept: it is evidence at any revision). Latencies are
    the machine's: of several machines (CPU model and instruction set), only the newest run's counts
    (and any run that ended in error).
    Returns the runs kept and one line per group set aside.
    """
    aside = []
    checked = data["emitted_excess_rel"].notna() if "emitted_excess_rel" in data else False
    old = ~(checked | (data["status"] == "error"))  # a run that crashed is evidence at any revision
    if old.any():
        aside.append(f"{int(old.sum())} run(s) that predate the exact check of what is emitted")
        data = data[~old]
    if data.empty or "cpu" not in data:
        return data, aside
    isa = data["cpu_isa"] if "cpu_isa" in data else pd.Series("", index=data.index)
    machine = data["cpu"].fillna("unknown").astype(str) + " (" + isa.fillna("unknown").astype(str) + ")"
    started = pd.to_datetime(
        data["started_at"] if "started_at" in data else pd.Series(None, index=data.index, dtype=object),
        errors="coerce",
        utc=True,
    )
    when = started.to_numpy(dtype="datetime64[ns]")
    dated = np.flatnonzero(~np.isnat(when))
    newest = str(machine.iloc[int(dated[np.argmax(when[dated])]) if dated.size else len(machine) - 1])
    other = (machine != newest) & (data["status"] != "error")
    if other.any():
        names = ", ".join(sorted(set(machine[other])))
        aside.append(f"{int(other.sum())} run(s) on another machine ({names}): latencies are the machine's")
        data = data[~other]
    return data, aside


def recommend_online(
    directories: list[Path],
    *,
    horizon_s: float,
    deadline_s: float,
    accuracy: str | None = None,
    rides: list[str] | None = None,
) -> OnlineRecommendation:
    """The backend that meets ``deadline_s`` at horizon ``horizon_s`` in the recorded mpc runs.

    ``rides`` (scenario names) judges on those rides only, among the backends that ran all of
    them; by default every ride that all backends at the horizon ran.

    Raises
    ------
    InputError
        For a bad horizon or deadline, when the directories hold no mpc run at that horizon (or on
        a ride asked), or when no ride was run by every backend (the answer names the rides).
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
    data, aside = _comparable(data)
    if data.empty:
        raise InputError(
            f"the mpc results at H = {horizon_s:g} s all predate the exact check of what is emitted"
        )
    keys = ["solver", "form", "accuracy"]
    if rides:
        unknown = sorted(set(rides) - set(data["scenario"]))
        if unknown:
            known = ", ".join(sorted(set(data["scenario"])))
            raise InputError(
                f"no mpc run at H = {horizon_s:g} s on {', '.join(unknown)}; rides there: {known}"
            )
        ran = data.groupby(keys)["scenario"].apply(set)
        everywhere = [k for k, r in ran.items() if set(rides) <= r]
        data = data[data["scenario"].isin(rides) & data.set_index(keys).index.isin(everywhere)]
    ran = data.groupby(keys)["scenario"].apply(set)
    common = set.intersection(*ran.tolist())  # equal terms: the rides every backend ran
    if not common:
        by_ride = data.groupby("scenario")["solver"].apply(lambda s: "/".join(sorted(set(s))))
        listed = "; ".join(f"{ride}: {who}" for ride, who in by_ride.items())
        raise InputError(
            f"no ride at H = {horizon_s:g} s was run by every backend; choose with --ride ({listed})"
        )
    data = data[data["scenario"].isin(common)]
    judged = [_judge((str(k[0]), str(k[1]), str(k[2])), g, deadline_s) for k, g in data.groupby(keys)]
    good = sorted((c for c in judged if not c.reason), key=lambda c: (c.over / max(c.steps, 1), c.p99_s))
    bad = sorted((c for c in judged if c.reason), key=lambda c: (c.solver, c.form))
    context = {"rides": ", ".join(sorted(map(str, common))), "measured on": unique_text(data["cpu"])}
    if "cpu_isa" in data:
        context["instruction set"] = unique_text(data["cpu_isa"])
    if aside:
        context["set aside"] = "; ".join(aside)
    return OnlineRecommendation(
        horizon_s=horizon_s,
        deadline_s=deadline_s,
        best=good[0] if good else None,
        candidates=tuple(good),
        rejected=tuple(bad),
        sources=tuple(sources),
        context=context,
    )
