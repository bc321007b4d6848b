"""The child process of one job: ``python -m qpwash.runner.child SPEC.json RESULT.json``.

The child imports everything first, measures its memory baseline, then caps
its address space at that baseline plus the job's memory limit
(``RLIMIT_AS``), so that an allocation beyond the limit fails with
``MemoryError`` instead of taking the machine down. It then touches
``ready`` beside ``RESULT.json`` (the job's time limit starts there), runs the job and
writes ``{"key": ..., "rows": [...]}`` to ``RESULT.json`` (atomically). A
child that is killed, crashes or runs out of memory in native code writes
nothing; :mod:`qpwash.runner.sandbox` records that outcome instead. A child
whose runner has died exits by itself (nobody would enforce its time limit).
"""

from __future__ import annotations

import json
import math
import os
import resource
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ..pipeline import solve
from ..simulator import LIMIT_NAMES
from ..solvers import get_backend, get_profile
from ..solvers.cpu import instruction_set, piqp_build
from .env import cpu_model, git_revision, lifetime_peak_rss, process_memory, versions
from .gridscenario import ScenarioRef, scenario_at
from .jobs import Job, MPCJob, SolveJob, Table1Job, job_from_dict
from .plugins import load_plugins
from .table1 import measure_table1

__all__ = ["failure_row", "main", "run_job", "solve_row"]

PARENT_ENV = "QPWASH_RUNNER_PARENT"
"""Process id of the runner, set by :mod:`qpwash.runner.sandbox` in the child's environment."""

_MEMORY_WORDS = ("MemoryError", "bad_alloc", "Cannot allocate memory", "out of memory")


def is_memory_message(text: str) -> bool:
    """Whether an error message says that memory ran out."""
    return any(word in text for word in _MEMORY_WORDS)


def failure_row(job: Job, status: str, native_status: str, event: str, message: str) -> dict[str, Any]:
    """The row of a job that produced no measurement (an exception, a kill, a crash)."""
    row: dict[str, Any] = {**job.identity(), "status": status, "native_status": native_status}
    row.update({"runner_event": event, "message": message.replace("\n", " ")[:500]})
    if isinstance(job, SolveJob):
        row["backend_status"] = status
    return row


def solve_row(job: SolveJob) -> dict[str, Any]:
    """Solve one job in this process and return its row (the tidy columns it owns)."""
    scenario = scenario_at_job(job)
    outcome = solve(scenario, job.solver, job.form, job.accuracy, time_limit_s=job.time_limit_s)
    summary = outcome.summary()
    violation = summary["violation"] or {}
    row: dict[str, Any] = {**job.identity(), "dt": job.dt}
    for key in ("status", "backend_status", "native_status", "cost", "max_violation_rel"):
        row[key] = summary[key]
    for name in LIMIT_NAMES:
        # A six-DOF run calls its pitch-surge v and d v_x and x; max_violation_rel covers every DOF.
        six_name = {"v": "v_x", "d": "x"}.get(name, name)
        row[f"violation_{name}"] = (
            violation.get(name, violation.get(six_name, math.nan)) if violation else math.nan
        )
    for key in (
        "primal_residual",
        "dual_residual",
        "duality_gap",
        "iterations",
        "build_time_s",
        "compile_time_s",
        "setup_time_s",
        "solve_time_s",
        "n_var",
        "n_con",
        "nnz",
        "message",
    ):
        row[key] = summary[key]
    row["found"] = summary["found"]
    legs = summary.get("legs") or {}
    row["leg_excess_m"] = legs.get("worst", math.nan)
    row["leg_excess_rel"] = legs.get("worst_rel", math.nan)
    row["sqp_iterations"] = summary.get("sqp_iterations", math.nan)
    # 1 or 0 (a sequential QP's last answer held by its trust region or not); nan without a hexapod
    row["trust_active"] = float(summary["trust_active"]) if "trust_active" in summary else math.nan
    # how many samples carry a trust region at the end (0: never used); nan without a hexapod
    row["trust_samples"] = float(summary["trust_samples"]) if "trust_samples" in summary else math.nan
    step = summary.get("sqp_last_step_m")
    row["sqp_last_step_m"] = math.nan if step is None else step
    row["sqp_stop"] = summary.get("sqp_stop", "")
    row["curvature"] = summary.get("curvature", "")
    kkt = summary.get("kkt_exact") or {}
    row["kkt_stationarity_rel"] = kkt.get("stationarity_rel", math.nan)
    row["kkt_complementarity_rel"] = kkt.get("complementarity_rel", math.nan)
    for key, value in (summary["certificate"] or {}).items():
        if key not in ("cost", "excess_rel"):
            row[key] = value
    row["eps_abs"] = get_profile(job.accuracy).eps_abs
    row["solver_version"] = get_backend(job.solver).version
    row["runner_event"] = "memory_limit" if is_memory_message(str(summary["message"])) else ""
    return row


def mpc_row(job: MPCJob) -> dict[str, Any]:
    """Run one receding-horizon job in this process and return its row (with every step's latency)."""
    import json as _json

    from ..mpc import MPCSettings, run_mpc, run_mpc6
    from ..scenario6 import Scenario6

    scenario = scenario_at_job(job)
    settings = MPCSettings(
        horizon_s=job.horizon_s,
        every=job.every,
        preview=job.preview,
        deadline_s=job.deadline_s,
        relinearise=job.relinearise,
    )
    run = run_mpc6 if isinstance(scenario, Scenario6) else run_mpc
    result = run(scenario, job.solver, job.form, job.accuracy, settings)
    summary = result.summary()
    row: dict[str, Any] = {**job.identity(), "dt": job.dt}
    for key in (
        "window_samples",
        "steps",
        "fallbacks",
        "infeasible_steps",
        "warm_start_used",
        "certified_steps",
        "max_window_excess_rel",
        "J_mpc",
        "J_offline",
        "offline_status",
        "J_ratio",
        "max_violation_rel",
        "deadline_s",
        "budget_s",
        "deadline_misses",
        "deadline_miss_rate",
        "over_budget_steps",
        "emitted_excess_rel",
    ):
        row[key] = summary[key]
    for which in ("solve", "step"):
        for stat, value in summary[f"{which}_latency_s"].items():
            row[f"{which}_latency_{stat}_s"] = value
    row["iterations_median"] = summary["iterations"]["median"]
    row["iterations_max"] = summary["iterations"]["max"]
    legs = summary.get("legs") or {}
    row["leg_excess_m"] = legs.get("worst", math.nan)
    row["leg_excess_rel"] = legs.get("worst_rel", math.nan)
    clean = (
        result.fallbacks == 0
        and result.misses == 0
        and result.emitted_excess_rel == 0.0
        and not legs.get("worst", 0.0) > 0.0
    )
    row["status"] = "optimal" if clean else "inaccurate"
    row["fallback_reasons"] = _json.dumps(summary["fallback_reasons"])
    row["step_statuses"] = _json.dumps(summary["step_statuses"])
    row["step_latencies_s"] = _json.dumps([float(f"{t:.6g}") for t in result.step_time_s])
    row["solve_latencies_s"] = _json.dumps([float(f"{t:.6g}") for t in result.solve_time_s])
    row["solver_version"] = get_backend(job.solver).version
    row["runner_event"] = ""
    row["message"] = ""
    return row


def scenario_at_job(job: Job) -> Any:
    """The job's scenario with its ride rebuilt at the job's N."""
    ref = ScenarioRef(job.scenario, job.scenario_path, job.scenario_text, job.dt, job.csv_N)
    return scenario_at(ref, job.N)


def run_job(job: Job) -> list[dict[str, Any]]:
    """Run ``job`` in this process; a Python exception becomes a failure row."""
    try:
        if isinstance(job, MPCJob):
            return [mpc_row(job)]
        if isinstance(job, SolveJob):
            return [solve_row(job)]
        if isinstance(job, Table1Job):
            return measure_table1(job, scenario_at_job(job))
        raise TypeError(f"unknown job type {type(job).__name__}")  # pragma: no cover
    except MemoryError as exc:
        limit = f"memory limit of {job.memory_limit_gb:g} GB"
        return [failure_row(job, "error", "memory_limit", "memory_limit", f"MemoryError: {limit} ({exc})")]
    except Exception as exc:  # recorded as the row's status, never fatal to the grid
        message = f"{type(exc).__name__}: {exc}".splitlines()[0]
        event = "memory_limit" if is_memory_message(message) else "exception"
        return [failure_row(job, "error", "exception", event, message)]


def _warm_up(job: Job) -> None:
    """Import the job's backend (all adapters) and run its warm-up, before the baseline.

    The memory baseline is then the interpreter with everything the run
    imports or loads; failures are left for :func:`run_job` to report.
    """
    if not isinstance(job, SolveJob):
        return
    try:
        from ..certificate import warmup as judge_warmup

        judge_warmup()  # the yardstick's compiled kernels, which every solve job runs
        backend = get_backend(job.solver)
        if backend.warmup is not None:
            backend.warmup()
    except Exception:  # reported by the run itself
        pass


def _limit_memory(job: Job, vsize_mib: float) -> None:
    _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = int(vsize_mib * 2**20) + job.memory_limit_bytes
    if hard != resource.RLIM_INFINITY:
        want = min(want, hard)
    resource.setrlimit(resource.RLIMIT_AS, (want, hard))


def _exit_with_parent(parent: int) -> None:
    """Exit when the runner that started this child is gone (it enforced the time limit)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(70)


def main(argv: list[str] | None = None) -> int:
    """Run the job in ``argv[0]`` (a JSON spec) and write its rows to ``argv[1]``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m qpwash.runner.child SPEC.json RESULT.json", file=sys.stderr)
        return 2
    spec_path, result_path = Path(args[0]), Path(args[1])
    job = job_from_dict(json.loads(spec_path.read_text(encoding="utf-8")))
    # Watch the runner from the start: the warm-up below can take seconds.
    parent = int(os.environ.get(PARENT_ENV, os.getppid()))
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    load_plugins()
    revision = git_revision()  # the code this process imported (a grid may span commits)
    _warm_up(job)
    start = process_memory()
    _limit_memory(job, start["vsize"])
    (result_path.parent / "ready").touch()  # the job's time limit starts now
    t0 = time.perf_counter()
    rows = run_job(job)
    elapsed = time.perf_counter() - t0
    common = {
        "peak_rss_mb": lifetime_peak_rss(),
        "baseline_rss_mb": start["rss"],
        "child_time_s": elapsed,
        "cpu": cpu_model(),
        "cpu_isa": instruction_set(),
        "piqp_build": piqp_build(),  # "" where the job never loaded PIQP
        "n_cpus": os.cpu_count() or 1,
        "host": socket.gethostname(),
        "versions": versions(),
        "git_revision": revision,
    }
    for row in rows:
        for key, value in common.items():
            row.setdefault(key, value)
    text = json.dumps({"key": job.key, "rows": rows})
    tmp = result_path.with_name(result_path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, result_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
