"""The verdicts a report and ``qpwash recommend`` give, on equal terms, with their reasons in words.

* :func:`failure_reason`: why one run did not succeed, with the measured number
  and the tolerance ("relative dual residual 3e-06 > 1e-06").
* :func:`rank_at`: the backends that ran a size N at a profile, compared on
  the instances (scenarios) that all of them ran; an instance a backend did
  not run is "not run", never a success, and is left out of everybody's
  comparison. Those that succeeded on every compared instance are ranked by
  the shifted geometric mean of their solve time.
* :func:`disagreements`: instances where two runs that both claim optimal
  disagree in cost beyond tolerance, and which one the certified lower bound
  shows to be wrong.
* :func:`return_code_table`: how often a backend's "solved" is correct, by
  qpbenchmark's rule and by qpwash's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .stats import format_number, shgeom

__all__ = [
    "Ranked",
    "Ranking",
    "disagreements",
    "failure_reason",
    "rank_at",
    "return_code_table",
]


def _num(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def failure_reason(row: Any) -> str:
    """Why the run ``row`` (a results-table row) did not succeed, in words with numbers; ``""`` if it did."""
    if bool(row.get("success", False)):
        return ""
    eps = _num(row.get("eps_abs"))
    where = f" at N = {int(row['N'])}" if "N" in row else ""
    backend_said = str(row.get("backend_status", "")) == "optimal"
    if not backend_said:
        status = str(row.get("status", "")) or "no status"
        native = str(row.get("native_status", "") or "")
        message = str(row.get("message", "") or "")
        said = native + (": " + message if message and message != "nan" else "")
        return f"status {status}{where}" + (f" (backend: {said[:120]})" if said else "")
    parts = []
    excess = _num(row.get("max_violation_rel"))
    if not excess <= eps:
        parts.append(f"largest relative limit excess {format_number(excess, 2)} > {eps:g}")
    if bool(row.get("has_multipliers", False)):
        dual = _num(row.get("stationarity_rel"))
        if not dual <= eps:
            parts.append(f"relative dual residual {format_number(dual, 2)} > {eps:g}")
        gap, bound = _num(row.get("gap_rel")), _num(row.get("bound_gap_rel"))
        if not min(gap, bound) <= eps:
            parts.append(
                f"relative duality gap {format_number(gap, 2)} and certified bound gap "
                f"{format_number(bound, 2)} > {eps:g}"
            )
    else:
        gap = _num(row.get("cost_gap_cert"))
        if not gap <= eps:
            parts.append(
                f"no multipliers, and the cost is {format_number(gap, 2)} (relative) above the best "
                f"certified lower bound > {eps:g}"
            )
    if not parts:
        parts.append(f"status {row.get('status', '')}")
    return ", ".join(parts) + where + " (the backend said optimal)"


@dataclass(frozen=True)
class Ranked:
    """One backend (``solver (form)``) at one size and profile, on the common instances."""

    backend: str
    solver: str
    form: str
    instances: int
    succeeded: int
    runtime_shm_s: float
    total_median_s: float
    memory_mb: float
    peak_rss_mb: float
    reason: str = ""
    not_compared: tuple[str, ...] = ()

    @property
    def all_succeeded(self) -> bool:
        """Whether every compared instance succeeded."""
        return self.instances > 0 and self.succeeded == self.instances


@dataclass(frozen=True)
class Ranking:
    """The comparison of the backends that ran size ``N`` at ``accuracy``."""

    accuracy: str
    N: int
    common: tuple[str, ...]
    winners: tuple[Ranked, ...]
    rejected: tuple[Ranked, ...]
    left_out: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def line(self) -> str:
        """One sentence: the fastest backend that succeeded on every instance, then the others."""
        n_backends = len(self.winners) + len(self.rejected)
        head = f"N = {self.N} ({len(self.common)} instance(s) run by all {n_backends})"
        if not self.winners:
            return f"{head}: no backend succeeded on every instance."
        best = self.winners[0]
        text = f"{head}: **{best.backend}**, {format_number(best.runtime_shm_s)} s"
        others = [
            f"{r.backend} {format_number(r.runtime_shm_s / best.runtime_shm_s)}x slower"
            for r in self.winners[1:]
            if best.runtime_shm_s > 0
        ]
        if others:
            text += "; then " + ", ".join(others)
        if self.rejected:
            text += f"; failed at least one: {', '.join(r.backend for r in self.rejected)}"
        return text + "."


def _instances(frame: pd.DataFrame) -> pd.DataFrame:
    data = frame.assign(backend=frame["solver"] + " (" + frame["form"] + ")")
    data = data.assign(memory_mb=data["peak_rss_mb"] - data["baseline_rss_mb"])
    data = data.assign(reason=[failure_reason(r) for r in data.to_dict("records")])
    grouped = data.groupby(["backend", "solver", "form", "accuracy", "scenario", "N"], sort=True)
    return grouped.agg(
        success=("success", "all"),
        solve_time_s=("solve_time_s", "median"),
        total_time_s=("total_time_s", "median"),
        time_limit_s=("time_limit_s", "max"),
        memory_mb=("memory_mb", "median"),
        peak_rss_mb=("peak_rss_mb", "median"),
        reason=("reason", lambda s: next((x for x in s if x), "")),
    ).reset_index()


def rank_at(frame: pd.DataFrame, accuracy: str, N: int) -> Ranking:
    """Rank the backends that ran size ``N`` at ``accuracy`` on the instances all of them ran."""
    inst = _instances(frame[(frame["accuracy"] == accuracy) & (frame["N"] == N)])
    sets = {str(b): set(map(str, g["scenario"])) for b, g in inst.groupby("backend")}
    common = set.intersection(*sets.values()) if sets else set()
    union = set.union(*sets.values()) if sets else set()
    winners: list[Ranked] = []
    rejected: list[Ranked] = []
    for backend, group in inst.groupby("backend"):
        on = group[group["scenario"].astype(str).isin(common)]
        ok = on["success"].to_numpy(bool)
        charged = np.where(ok, on["solve_time_s"].fillna(0.0), on["time_limit_s"])
        failed = on[~on["success"]]
        reason = ""
        if len(failed):
            first = failed.iloc[0]
            reason = f"{len(failed)}/{len(on)} instance(s) failed; {first['scenario']}: {first['reason']}"
        ranked = Ranked(
            backend=str(backend),
            solver=str(group["solver"].iloc[0]),
            form=str(group["form"].iloc[0]),
            instances=len(on),
            succeeded=int(ok.sum()),
            runtime_shm_s=shgeom(charged) if len(on) else math.nan,
            total_median_s=float(np.median(on["total_time_s"])) if len(on) else math.nan,
            memory_mb=float(np.median(on["memory_mb"])) if len(on) else math.nan,
            peak_rss_mb=float(np.median(on["peak_rss_mb"])) if len(on) else math.nan,
            reason=reason,
            not_compared=tuple(sorted(union - common)),
        )
        (winners if ranked.all_succeeded else rejected).append(ranked)
    winners.sort(key=lambda r: r.runtime_shm_s)
    rejected.sort(key=lambda r: (-r.succeeded / max(r.instances, 1), r.runtime_shm_s))
    left_out = {b: tuple(sorted(union - s)) for b, s in sets.items() if union - s}
    return Ranking(accuracy, int(N), tuple(sorted(common)), tuple(winners), tuple(rejected), left_out)


def disagreements(frame: pd.DataFrame) -> list[dict[str, Any]]:
    """Instances where two runs that both claim optimal disagree in cost beyond tolerance.

    Two claims (``backend_status == "optimal"``, limits met within their
    profile) disagree when their costs differ by more than the looser of their
    tolerances relative to ``max(1, |J|)``. The certified lower bound of the
    instance decides: a claim whose cost is more than its tolerance above it
    (``cost_gap_cert``) is shown wrong; a claim within it is confirmed.
    """
    claims = frame[(frame["backend_status"] == "optimal") & (frame["max_violation_rel"] <= frame["eps_abs"])]
    out = []
    for (scenario, N), group in claims.groupby(["scenario", "N"]):
        costs = group["cost"].to_numpy(float)
        eps = group["eps_abs"].to_numpy(float)
        lo, hi = int(np.argmin(costs)), int(np.argmax(costs))
        scale = max(1.0, abs(costs[lo]))
        if (costs[hi] - costs[lo]) / scale <= max(eps[lo], eps[hi]):
            continue
        verdicts = []
        for row in group.sort_values("cost").to_dict("records"):
            gap = _num(row["cost_gap_cert"])
            if gap <= row["eps_abs"]:
                word = "confirmed by the certified bound"
            elif math.isfinite(gap):
                word = f"shown wrong: {format_number(gap, 2)} above the certified bound > {row['eps_abs']:g}"
            else:
                word = "no certified bound"
            verdicts.append(
                f"{row['solver']} ({row['form']}, {row['accuracy']}) J = {row['cost']:.10g}: {word}"
            )
        out.append(
            {
                "scenario": str(scenario),
                "N": int(str(N)),
                "spread_rel": float((costs[hi] - costs[lo]) / scale),
                "best_lower_bound": float(group["best_lower_bound"].max()),
                "claims": verdicts,
            }
        )
    return out


def return_code_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per backend and profile: runs, "found" claims, and how often a claim is correct (two rules)."""
    data = frame.assign(backend=frame["solver"] + " (" + frame["form"] + ")")
    rows = []
    for (backend, accuracy), group in data.groupby(["backend", "accuracy"]):
        found = group[group["found"]]
        rows.append(
            {
                "backend": str(backend),
                "accuracy": str(accuracy),
                "runs": len(group),
                "found": len(found),
                "correct_qpbenchmark_pct": 100.0 * found["success_qpbenchmark"].mean()
                if len(found)
                else math.nan,
                "correct_qpwash_pct": 100.0 * found["success"].mean() if len(found) else math.nan,
            }
        )
    return pd.DataFrame(rows)
