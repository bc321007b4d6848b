"""Run one job in its own process, with its time and memory limits enforced.

:func:`run_isolated` starts ``python -m qpwash.runner.child`` in a new
session and polls it. The child touches a ``ready`` file once its imports
are done; its process group is killed when the job's time limit plus grace
has passed since then (or when it is not ready within :data:`STARTUP_S`), so
that the interpreter's start-up is not charged to the job. Whatever happens,
it returns a record ``{"key", "rows"}``:

* the child's rows when it finished (an exception inside it is already a row
  with ``status = error``);
* ``status = time_limit``, ``runner_event = timeout`` when it was killed;
* ``status = error``, ``runner_event = memory_limit`` when it ran out of its
  address space in native code, else ``runner_event = crash`` with the
  signal or exit code and the last line it printed.

Peak memory is the child's own high-water mark (``VmHWM``): reported by the
child when it finishes, else the last value polled from ``/proc`` before it
was killed or crashed (``ru_maxrss`` from ``wait4`` is not used: it survives
``execve`` and would include this process's own RSS).

It is a plain function of a JSON-ready dict, so local threads and Dask
workers call the same code.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from .env import read_peak_rss
from .jobs import Job, job_from_dict

__all__ = ["POLL_S", "STARTUP_S", "Cancelled", "child_environment", "run_isolated"]

POLL_S = 0.02
"""Polling period of the child [s]."""

STARTUP_S = 120.0
"""Longest start-up (imports) of a child before it is killed [s]."""

_LOG_TAIL = 4000


class Cancelled(Exception):
    """The run was cancelled (its child was killed and nothing is recorded)."""


def _tail(path: Path) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - _LOG_TAIL))
            text = fh.read().decode("utf-8", errors="replace")
    except OSError:
        return ""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else ""


_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def child_environment(job: Job) -> dict[str, str]:
    """Environment of a job's child: this one, the runner's pid, and the job's thread count.

    Every child also gets ``MALLOC_MMAP_THRESHOLD_=131072``, a fixed glibc
    threshold, so that freed arrays go back to the system and peak resident
    memory measures what a run needs, not what the allocator keeps cached
    (glibc's adaptive threshold otherwise keeps freed arrays of up to 32 MiB
    in the heap).
    """
    env = {**os.environ, "QPWASH_RUNNER_PARENT": str(os.getpid())}
    if job.threads is not None:
        env.update(dict.fromkeys(_THREAD_VARIABLES, str(job.threads)))
    env["MALLOC_MMAP_THRESHOLD_"] = "131072"
    return env


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def run_isolated(
    spec: dict[str, Any], *, python: str | None = None, cancel: threading.Event | None = None
) -> dict[str, Any]:
    """Run the job ``spec`` (a :meth:`~qpwash.runner.jobs.Job.to_dict`) in a child process.

    Parameters
    ----------
    spec
        The job.
    python
        Interpreter of the child (default: this one).
    cancel
        When this event is set, the child is killed and :class:`Cancelled` raised.

    Returns
    -------
    dict
        ``{"key": job key, "rows": [row, ...]}``; every row has ``wall_time_s``
        (from start to exit of the child), ``peak_rss_mb`` (the child's peak
        resident set size [MiB], ``VmHWM``), ``started_at`` (UTC) and
        ``load_avg_1m`` (the machine's load average when the child started).

    Raises
    ------
    Cancelled
        If ``cancel`` was set while the child ran.
    """
    job = job_from_dict(spec)
    with tempfile.TemporaryDirectory(prefix="qpwash-job-") as tmp_name:
        tmp = Path(tmp_name)
        spec_path, result_path, log_path = tmp / "spec.json", tmp / "result.json", tmp / "log.txt"
        ready_path = tmp / "ready"
        spec_path.write_text(json.dumps(spec), encoding="utf-8")
        started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        t0 = time.perf_counter()
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                [python or sys.executable, "-m", "qpwash.runner.child", str(spec_path), str(result_path)],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                env=child_environment(job),
            )
        killed = False
        ready_at: float | None = None
        polled = float("nan")
        try:
            while True:
                peak = read_peak_rss(proc.pid)
                if math.isnan(polled) or peak > polled:
                    polled = peak
                pid, status = os.waitpid(proc.pid, os.WNOHANG)
                if pid:
                    break
                if cancel is not None and cancel.is_set():
                    raise Cancelled(job.key)
                now = time.perf_counter()
                if ready_at is None and ready_path.exists():
                    ready_at = now
                late = now - t0 > STARTUP_S if ready_at is None else now - ready_at > job.kill_after_s
                if late and not killed:
                    os.killpg(proc.pid, signal.SIGKILL)
                    killed = True
                time.sleep(POLL_S)
        except BaseException:
            # Interrupted (Ctrl-C, a cancelled Dask task): never leave the child behind.
            try:
                os.killpg(proc.pid, signal.SIGKILL)
                os.waitpid(proc.pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
            proc.returncode = -signal.SIGKILL
            raise
        wall = time.perf_counter() - t0
        code = os.waitstatus_to_exitcode(status)
        proc.returncode = code  # reaped by waitpid; keeps Popen from waiting again
        if result_path.exists() and not killed:
            record: dict[str, Any] = json.loads(result_path.read_text(encoding="utf-8"))
        else:
            from .child import failure_row, is_memory_message

            last = _tail(log_path)
            if killed:
                row = failure_row(
                    job,
                    "time_limit",
                    f"killed after {wall:.0f} s",
                    "timeout",
                    f"no answer within the time limit of {job.time_limit_s:g} s (+{job.grace_s:g} s grace); "
                    f"the child was killed after {wall:.1f} s"
                    + ("" if ready_at is not None else f" (it did not start within {STARTUP_S:g} s)"),
                )
            elif is_memory_message(last):
                row = failure_row(
                    job, "error", "memory_limit", "memory_limit", f"{_describe_exit(code)}: {last}"
                )
            else:
                row = failure_row(
                    job,
                    "error",
                    "crash",
                    "crash",
                    f"child {_describe_exit(code)}" + (f": {last}" if last else ""),
                )
            record = {"key": job.key, "rows": [row]}
        for row in record["rows"]:
            row["wall_time_s"] = wall
            row.setdefault("peak_rss_mb", polled)
            row["started_at"] = started
            row["load_avg_1m"] = load
            row.setdefault("time_limit_s", job.time_limit_s)
            row.setdefault("threads", job.threads)
            row.setdefault("memory_limit_gb", job.memory_limit_gb)
        return record
