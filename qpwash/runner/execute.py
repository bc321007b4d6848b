"""Run a grid: every job not yet in the journal, locally or on a Dask cluster.

Local runs use ``jobs`` threads, each driving one child process at a time
(:func:`~qpwash.runner.sandbox.run_isolated`); ``--dask ADDRESS`` submits the
same function to an existing ``dask.distributed`` scheduler, so the child
processes, their limits and the rows are the same, and only the client
writes the journal. A progress bar (tqdm) shows the ETA. Whatever stops the
run, the table is rebuilt from the journal before returning.
"""

from __future__ import annotations

import collections
import concurrent.futures
import json
import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..cli import write_json
from ..errors import InputError, QpwashError
from .env import git_revision
from .grid import Grid
from .jobs import Job
from .journal import JOURNAL_NAME, Journal
from .results import assemble, write_results
from .sandbox import Cancelled, run_isolated

__all__ = ["CONNECT_TIMEOUT_S", "RunError", "RunSummary", "run_grid"]

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 10.0
"""How long ``--dask`` waits for the scheduler [s]."""


class RunError(QpwashError, RuntimeError):
    """The runner itself cannot go on (e.g. no Dask scheduler at the address)."""


@dataclass
class RunSummary:
    """What one ``qpwash run`` did."""

    total: int
    skipped: int
    ran: int = 0
    lost: int = 0
    statuses: collections.Counter[str] = field(default_factory=collections.Counter)
    elapsed_s: float = 0.0
    table: Path | None = None

    def line(self) -> str:
        """One-line summary for the terminal."""
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items())) or "none"
        text = (
            f"{self.ran} run(s) in {self.elapsed_s:.0f} s, {self.skipped} already done, "
            f"{self.total} in the grid; statuses of this run: {counts}"
        )
        if self.lost:
            text += f"; {self.lost} not recorded (rerun to retry them)"
        return text


def _matches(job: Job, backends: set[str]) -> bool:
    """Whether ``job`` runs one of ``backends`` (``NAME`` or ``NAME:FORM``); Table 1 jobs never do."""
    solver, form = getattr(job, "solver", None), getattr(job, "form", None)
    return solver is not None and (solver in backends or f"{solver}:{form}" in backends)


def _label(record: dict[str, Any]) -> str:
    row = record["rows"][0]
    what = row.get("solver") or row.get("method", "")
    return f"{what} N={row.get('N')}: {row.get('status')}"


def _run_local(
    jobs: list[Job], workers: int, finish: Callable[[dict[str, Any]], None], summary: RunSummary
) -> None:
    cancel = threading.Event()
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="qpwash-run")
    futures = [pool.submit(run_isolated, job.to_dict(), cancel=cancel) for job in jobs]
    try:
        for future in concurrent.futures.as_completed(futures):
            try:
                finish(future.result())
            except Cancelled:  # pragma: no cover - only after an interrupt
                summary.lost += 1
    except BaseException:
        cancel.set()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _run_dask(
    jobs: list[Job], address: str, finish: Callable[[dict[str, Any]], None], summary: RunSummary
) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
        raise RunError(f"--dask needs dask.distributed: {exc}") from None
    try:
        client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise RunError(f"cannot connect to the Dask scheduler at {address!r}: {exc}") from None
    futures: list[Any] = []
    try:
        futures = [client.submit(run_isolated, job.to_dict(), pure=False, retries=0) for job in jobs]
        for future in as_completed(futures):
            if future.status != "finished":
                summary.lost += 1
                log.warning("a Dask task failed and was not recorded: %s", future.exception())
                continue
            finish(future.result())
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    finally:
        client.close()


def check_same_grid(grid: Grid, out: Path) -> None:
    """Refuse to write ``grid``'s runs into a folder that holds another grid's.

    The folder's ``grid.json`` names the grid its journal belongs to; a grid
    of another name or kind would be merged into that journal (and overwrite
    its ``grid.json``). Rerunning the same grid, edited or not, resumes.

    Raises
    ------
    InputError
        If ``out/grid.json`` names another grid, or ``out`` holds a journal but
        no readable ``grid.json``.
    """
    meta_path = out / "grid.json"
    if not meta_path.is_file():
        if (out / JOURNAL_NAME).is_file():
            raise InputError(
                f"--out {str(out)!r} holds a journal of runs but no grid.json: not writing {grid.name!r} "
                "into it (--force to merge)"
            )
        return
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        theirs = (str(meta["name"]), str(meta["kind"]))
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{meta_path}: not a grid.json of qpwash (--force to write into {out})") from None
    if theirs != (grid.name, grid.kind):
        raise InputError(
            f"--out {str(out)!r} holds the results of grid {theirs[0]!r} ({theirs[1]}); not merging "
            f"grid {grid.name!r} ({grid.kind}) into it: choose another folder, or --force to merge"
        )


def run_grid(
    grid: Grid,
    out: str | Path,
    *,
    jobs: int = 1,
    dask: str | None = None,
    progress: bool = True,
    refresh_s: float = 60.0,
    only: Iterable[str] | None = None,
    rerun: Iterable[str] = (),
    force: bool = False,
) -> RunSummary:
    """Run every job of ``grid`` that ``out/journal.jsonl`` does not hold yet.

    Parameters
    ----------
    grid
        A validated grid.
    out
        Output directory: ``journal.jsonl``, ``grid.json``, ``results.csv``, ``results.parquet``.
    jobs
        Local jobs at a time (ignored with ``dask``).
    dask
        Address of a running ``dask.distributed`` scheduler, e.g. ``tcp://host:8786``.
    progress
        Show a progress bar on stderr.
    refresh_s
        Rebuild the table at most this often while running [s].
    only
        Run only these job keys (the others are neither run nor skipped).
    rerun
        Backends (``NAME`` or ``NAME:FORM``) whose jobs run again although the
        journal holds them; the new records are appended and replace the old ones.
    force
        Write into ``out`` although it holds the results of another grid
        (:func:`check_same_grid`); their journals are then merged.

    Returns
    -------
    RunSummary
        Counts, statuses and the path of ``results.csv``.
    """
    out = Path(out)
    if not force:
        check_same_grid(grid, out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "grid.json", grid.meta())
    journal = Journal(out)
    done = journal.records()
    wanted = None if only is None else set(only)
    selected = [job for job in grid.jobs if wanted is None or job.key in wanted]
    again = set(rerun)
    pending = [job for job in selected if job.key not in done or _matches(job, again)]
    summary = RunSummary(total=len(selected), skipped=len(selected) - len(pending))
    context = {
        "grid": grid.name,
        "git_revision": git_revision(),
        "jobs": 1 if dask else jobs,
        "executor": f"dask {dask}" if dask else "local",
    }
    bar = tqdm(
        total=len(selected),
        initial=summary.skipped,
        unit="run",
        disable=not progress,
        dynamic_ncols=True,
        desc=grid.name,
    )
    last_write = time.monotonic()
    t0 = time.perf_counter()

    def write_table() -> None:
        rows = journal.rows()
        if rows:
            summary.table = write_results(assemble(rows, grid.kind), out)[0]

    def finish(record: dict[str, Any]) -> None:
        nonlocal last_write
        for row in record["rows"]:
            for key, value in context.items():
                row.setdefault(key, value)  # a row's own git_revision (its process's) wins
        journal.append(record)
        summary.ran += 1
        summary.statuses.update(str(row.get("status")) for row in record["rows"][:1])
        bar.update(1)
        bar.set_postfix_str(_label(record), refresh=False)
        if time.monotonic() - last_write > refresh_s:
            write_table()
            last_write = time.monotonic()

    try:
        if pending:
            if dask:
                _run_dask(pending, dask, finish, summary)
            else:
                _run_local(pending, max(1, jobs), finish, summary)
    finally:
        bar.close()
        summary.elapsed_s = time.perf_counter() - t0
        write_table()
    return summary
