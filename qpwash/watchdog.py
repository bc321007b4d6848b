"""A solve under a watchdog: every backend honours the time limit, even those that have none.

Some backends have no time-limit option (PIQP, ProxQP, DAQP, quadprog, ECOS)
and some that have one overrun it. :func:`solve_with_watchdog` runs
:func:`qpwash.pipeline.solve` in a forked child process (``multiprocessing``'s
``fork`` context, so nothing is re-imported and the scenario need not be
shipped); the child sends its :class:`~qpwash.pipeline.SolveOutcome` back
pickled through a pipe. If no answer has arrived ``time_limit_s + grace_s``
after the fork, the child is killed (``SIGKILL``) and the outcome says
``time_limit``; a child that dies without an answer (a signal, as a crashing
native backend gives) is an ``error`` naming the signal.

The peak RSS in a returned outcome is the child's own (``ru_maxrss`` taken in
the child, which after a fork counts from the child's own start), not the
parent's.
"""

from __future__ import annotations

import math
import multiprocessing
import signal
import time
from multiprocessing.connection import Connection
from typing import Any

from .pipeline import SolveOutcome, solve
from .problem import WashoutProblem
from .scenario import Scenario
from .scenario6 import Scenario6
from .sixdof import SixDofProblem
from .solvers import AccuracyProfile, Status, get_backend, get_profile, preferred_form, resolve_form

__all__ = ["DEFAULT_GRACE_S", "WATCHDOG_STATUS", "solve_with_watchdog", "unanswered_outcome"]

DEFAULT_GRACE_S = 10.0
"""Wall time past the time limit before the child is killed [s] (the grid's default ``grace_s``)."""

WATCHDOG_STATUS = "watchdog"
"""``native_status`` of a solve the watchdog killed."""

_CRASH_STATUS = "crash"
"""``native_status`` of a child that died without an answer."""


def _child(conn: Connection, args: tuple[Any, ...], time_limit_s: float) -> None:
    """Body of the forked child: solve, then send ``("ok", outcome)`` or ``("raise", exc, text)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it kills the child
    try:
        outcome = solve(*args, time_limit_s=time_limit_s)
        message: tuple[Any, ...] = ("ok", outcome)
    except Exception as exc:  # re-raised in the parent, as a plain solve() would raise it
        message = ("raise", exc, f"{type(exc).__name__}: {exc}")
    try:
        conn.send(message)
    except Exception as exc:  # an unpicklable outcome or exception
        conn.send(("raise", None, f"cannot send the result back: {type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _read_peak_rss(pid: int) -> float:
    """``VmHWM`` of process ``pid`` [MiB]; NaN if unreadable (not Linux, or gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return math.nan


def unanswered_outcome(
    scenario: Scenario | Scenario6 | WashoutProblem | SixDofProblem,
    solver: str,
    form: str,
    accuracy: str,
    *,
    status: Status,
    native_status: str,
    message: str,
    peak_rss_mb: float = math.nan,
) -> SolveOutcome:
    """A :class:`~qpwash.pipeline.SolveOutcome` for a solve that gave no answer.

    Built from keyword arguments of the fields every outcome has: no
    trajectory, no residuals, NaN timings and ``n_var = n_con = nnz = 0`` (the
    QP form was built in the child, which gave no sizes back).

    Parameters
    ----------
    scenario
        The scenario (or problem) that was being solved; gives ``N`` and ``dt``.
    solver, form, accuracy
        The backend name, the concrete form kind and the profile name.
    status, native_status, message
        What the outcome says; ``status`` is also its ``backend_status``.
    peak_rss_mb
        Peak RSS of the child, if known [MiB].
    """
    return SolveOutcome(
        solver=solver,
        form=form,
        accuracy=accuracy,
        status=status,
        backend_status=status,
        native_status=native_status,
        trajectory=None,
        residuals=None,
        iterations=None,
        build_time_s=math.nan,
        setup_time_s=math.nan,
        solve_time_s=math.nan,
        peak_rss_mb=peak_rss_mb,
        N=scenario.N,
        dt=scenario.dt,
        n_var=0,
        n_con=0,
        nnz=0,
        message=message,
    )


def solve_with_watchdog(
    scenario: Scenario | Scenario6 | WashoutProblem | SixDofProblem,
    solver: str,
    form: str | None = None,
    accuracy: str | AccuracyProfile = "mid",
    *,
    time_limit_s: float | None = None,
    grace_s: float = DEFAULT_GRACE_S,
) -> SolveOutcome:
    """:func:`qpwash.pipeline.solve` in a forked child, killed past the time limit.

    Parameters
    ----------
    scenario, solver, form, accuracy
        As for :func:`qpwash.pipeline.solve`.
    time_limit_s
        The time limit [s]: passed to the backend, and the child is killed
        ``time_limit_s + grace_s`` after it was forked. ``None``: the profile's
        :attr:`~qpwash.solvers.AccuracyProfile.time_limit_s`.
    grace_s
        Wall time allowed past the time limit (building the QP form, judging
        the answer, sending it back) [s], >= 0.

    Returns
    -------
    SolveOutcome
        The child's outcome; or, if the child was killed, ``status``
        ``time_limit``, ``native_status`` ``"watchdog"``, no trajectory, a
        message saying after how many seconds; or, if the child died without
        an answer, ``status`` ``error``, ``native_status`` ``"crash"`` and a
        message naming the signal (or the exit status).

    Raises
    ------
    SolverNotFound, FormError, InputError
        For an unknown solver, form or profile, or a bad time limit (before
        anything is forked); whatever else :func:`~qpwash.pipeline.solve`
        raised in the child is raised again here.
    """
    backend = get_backend(solver)
    form = preferred_form(backend) if form is None else form
    kind = resolve_form(backend, form)
    profile = get_profile(accuracy) if isinstance(accuracy, str) else accuracy
    if time_limit_s is not None:
        profile = profile.with_time_limit(time_limit_s)
    if not (grace_s >= 0 and math.isfinite(grace_s)):
        from .errors import InputError

        raise InputError(f"grace_s must be finite and >= 0, got {grace_s}")
    limit = profile.time_limit_s
    deadline = limit + grace_s

    ctx = multiprocessing.get_context("fork")
    receiver, sender = ctx.Pipe(duplex=False)
    child = ctx.Process(
        target=_child, args=(sender, (scenario, solver, form, profile), limit), name=f"qpwash-{solver}"
    )
    t0 = time.monotonic()
    child.start()
    sender.close()  # the child holds the only write end: its death is an EOF here
    try:
        answer: tuple[Any, ...] | None = None
        if receiver.poll(deadline):
            try:
                answer = receiver.recv()
            except EOFError:  # died before it answered
                answer = None
            child.join(max(1.0, deadline - (time.monotonic() - t0)))
        else:
            elapsed = time.monotonic() - t0
            peak = _read_peak_rss(child.pid) if child.pid is not None else math.nan
            child.kill()
            child.join()
            return unanswered_outcome(
                scenario,
                solver,
                kind,
                profile.name,
                status=Status.TIME_LIMIT,
                native_status=WATCHDOG_STATUS,
                message=(
                    f"killed by the watchdog after {elapsed:.3g} s "
                    f"(time limit {limit:g} s + grace {grace_s:g} s)"
                ),
                peak_rss_mb=peak,
            )
    finally:
        receiver.close()
        if child.is_alive():  # interrupted (Ctrl-C) while waiting
            child.kill()
            child.join()
    if answer is not None and answer[0] == "ok":
        outcome: SolveOutcome = answer[1]
        return outcome
    if answer is not None:
        if isinstance(answer[1], BaseException):
            raise answer[1]
        raise RuntimeError(answer[2])
    code = child.exitcode
    if code is not None and code < 0:
        why = f"died of {_signal_name(-code)} ({-code})"
    else:
        why = f"exited with status {code}"
    return unanswered_outcome(
        scenario,
        solver,
        kind,
        profile.name,
        status=Status.ERROR,
        native_status=_CRASH_STATUS,
        message=f"the solver process {why} after {time.monotonic() - t0:.3g} s without an answer",
    )
