"""Grid files: which runs an experiment is made of, validated once.

A grid is a TOML file in ``experiments/``. Two kinds exist.

``kind = "solvers"`` (the default) is the cartesian product
scenario x N x solver:form x accuracy x repeat:

.. code-block:: toml

    name = "main"                                # default: the file stem
    description = "one line for the report"
    scenarios = ["scenarios/pitch-surge.toml"]   # relative to the grid file
    durations_s = [4, 40, 400]                   # each gives N = duration/dt (or: N = [...];
                                                 # neither: each scenario as written, its own N)
    solvers = ["piqp:lifted", "daqp:condensed"]  # NAME:FORM, see ``qpwash solvers``
    accuracy = ["mid"]                           # low, mid, high (a string or a list)
    repeats = 3
    time_limit_s = 600                           # per run, passed to the backend and enforced
    memory_limit_gb = 8                          # per run, above the child's import baseline
    grace_s = 10                                 # wall time past time_limit_s before the kill
    threads = 1                                  # BLAS/OpenMP threads per run (default: the library's)

    [[runs]]                                     # optional blocks; their union is the grid
    note = "condensed forms only up to N = 1000"
    solvers = ["daqp:condensed"]
    N = [400, 1000]                              # any top-level key may be overridden

    [[excluded]]                                 # combinations left out on purpose (reported)
    solvers = ["highs:lifted"]
    reason = "hits the 60 s time limit at N = 400"

When ``[[runs]]`` is present the top-level keys are defaults for the blocks
and not a run of their own. A block (or a ``[methods.*]`` table of Table 1)
with neither ``durations_s`` nor ``N`` runs each scenario as written: the
file unchanged, at its own ``duration / dt`` (or the length of its CSV ride).

``kind = "mpc"`` runs the washout online (:mod:`qpwash.mpc`): a solvers grid
whose runs are receding-horizon runs, with the extra keys ``horizons_s`` (a
list of window lengths in seconds), ``every`` (the control period in samples,
default 1), ``preview`` (``"perfect"``, ``"hold"`` or both in a list) and
``deadline_s`` (the deadline of a step in seconds, or ``"none"``; default the
control period), ``relinearise`` (on a hexapod, re-linearisations of the legs a
step may make, default 0). Each run records the closed-loop and offline costs, the
per-step latencies, the deadline misses and the fallbacks.

``kind = "table1"`` measures the paper's Table 1 (see :mod:`qpwash.runner.table1`):

.. code-block:: toml

    kind = "table1"
    scenario = "scenarios/random-ride.toml"
    repeats = 3
    min_time_s = 0.2                             # each product is repeated for at least this long
    [methods.condensed-dense]
    N = [250, 500, 1000, 2000]
    [methods.operator]
    N = [1000, 10000, 100000, 1000000]

Every error is a :class:`GridError` whose one-line message names the grid
file and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._util import did_you_mean
from ..errors import QpwashError
from ..solvers import get_backend, get_profile, resolve_form
from .gridscenario import ScenarioRef, read_scenario, scenario_at, sizes
from .gridvalues import GridError, check_keys, fail, integer, nonempty_list, positive, string
from .jobs import Job, MPCJob, SolveJob, Table1Job
from .plugins import load_plugins

__all__ = [
    "GRID_KINDS",
    "TABLE1_METHODS",
    "Exclusion",
    "Grid",
    "GridError",
    "ScenarioRef",
    "load_grid",
    "scenario_at",
]

GRID_KINDS = ("solvers", "table1", "mpc")
TABLE1_METHODS = ("condensed-dense", "operator")
"""Methods of Table 1: the paper's Sec. 3.1 (dense H) and Sec. 3.2 (FFT operators)."""

_LIMIT_KEYS = ("time_limit_s", "memory_limit_gb", "grace_s", "threads")
_RUN_KEYS = ("scenarios", "durations_s", "N", "solvers", "accuracy", "repeats", *_LIMIT_KEYS)
_MPC_KEYS = ("horizons_s", "every", "preview", "deadline_s", "relinearise")
_TOP_KEYS: dict[str, tuple[str, ...]] = {
    "solvers": ("kind", "name", "description", *_RUN_KEYS, "runs", "excluded"),
    "mpc": ("kind", "name", "description", *_RUN_KEYS, *_MPC_KEYS, "runs", "excluded"),
    "table1": ("kind", "name", "description", "scenario", "repeats", "min_time_s", "methods", *_LIMIT_KEYS),
}
_DEFAULTS: dict[str, Any] = {
    "accuracy": ["mid"],
    "repeats": 1,
    "time_limit_s": 600.0,
    "memory_limit_gb": 8.0,
    "grace_s": 10.0,
}


@dataclass(frozen=True)
class Exclusion:
    """Solver:form combinations left out of a grid on purpose, with the reason."""

    solvers: tuple[str, ...]
    reason: str


@dataclass(frozen=True)
class Grid:
    """A validated grid: its jobs and what the report needs to know about it.

    Parameters
    ----------
    path
        The grid file.
    name, description, kind
        As in the file (``kind`` is ``solvers`` or ``table1``).
    jobs
        Every run, in a stable order, each with a unique :attr:`~qpwash.runner.jobs.Job.key`.
    notes
        The ``note`` of each ``[[runs]]`` block.
    excluded
        The ``[[excluded]]`` entries.
    """

    path: str
    name: str
    description: str
    kind: str
    jobs: tuple[Job, ...]
    notes: tuple[str, ...] = ()
    excluded: tuple[Exclusion, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in GRID_KINDS:
            raise GridError(f"{self.path}: kind must be one of {', '.join(GRID_KINDS)}, got {self.kind!r}")
        keys = [job.key for job in self.jobs]
        if len(set(keys)) != len(keys):
            raise GridError(f"{self.path}: the grid lists the same run twice")

    def meta(self) -> dict[str, Any]:
        """JSON-ready description written beside the results (``grid.json``)."""
        return {
            "path": self.path,
            "name": self.name,
            "description": self.description,
            "kind": self.kind,
            "n_jobs": len(self.jobs),
            "notes": list(self.notes),
            "excluded": [{"solvers": list(e.solvers), "reason": e.reason} for e in self.excluded],
        }


# ----------------------------------------------------------------- pieces
def _solver_specs(value: Any, where: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for i, entry in enumerate(nonempty_list(value, f"{where}: solvers")):
        here = f"{where}: solvers[{i}]"
        text = string(entry, here)
        if text.count(":") != 1:
            raise fail(here, f"expected 'SOLVER:FORM' (e.g. 'piqp:lifted'), got {text!r}")
        name, form = (part.strip() for part in text.split(":"))
        try:
            kind = resolve_form(get_backend(name), form)
        except QpwashError as exc:
            raise fail(here, str(exc)) from None
        if (name, kind) in out:
            raise fail(here, f"{name}:{kind} is listed twice")
        out.append((name, kind))
    return out


def _accuracies(value: Any, where: str) -> list[str]:
    out = []
    for i, entry in enumerate(nonempty_list(value, f"{where}: accuracy", allow_scalar=True)):
        name = string(entry, f"{where}: accuracy[{i}]")
        try:
            get_profile(name)
        except QpwashError as exc:
            raise fail(f"{where}: accuracy[{i}]", str(exc)) from None
        out.append(name)
    return list(dict.fromkeys(out))


def _threads(block: Mapping[str, Any], where: str) -> int | None:
    value = block.get("threads")
    return None if value is None else integer(value, f"{where}: threads", 1)


def _limits(block: Mapping[str, Any], where: str) -> tuple[float, float, float]:
    return (
        positive(block["time_limit_s"], f"{where}: time_limit_s"),
        positive(block["memory_limit_gb"], f"{where}: memory_limit_gb"),
        positive(block["grace_s"], f"{where}: grace_s", allow_zero=True),
    )


# ----------------------------------------------------------------- kinds
def _mpc_settings(block: Mapping[str, Any], where: str) -> list[tuple[float, int, str, float | None, int]]:
    """``(horizon_s, every, preview, deadline_s, relinearise)`` of an mpc block, validated."""
    from ..mpc import MAX_RELINEARISE, PREVIEWS

    if "horizons_s" not in block:
        raise fail(where, "an mpc grid needs 'horizons_s' (window lengths in s)")
    horizons = [
        positive(v, f"{where}: horizons_s[{i}]")
        for i, v in enumerate(nonempty_list(block["horizons_s"], f"{where}: horizons_s"))
    ]
    every = integer(block.get("every", 1), f"{where}: every", 1)
    previews = []
    for i, v in enumerate(
        nonempty_list(block.get("preview", "perfect"), f"{where}: preview", allow_scalar=True)
    ):
        text = string(v, f"{where}: preview[{i}]")
        if text not in PREVIEWS:
            raise fail(f"{where}: preview[{i}]", f"expected one of {', '.join(PREVIEWS)}, got {text!r}")
        previews.append(text)
    deadline: float | None = None  # the control period
    if "deadline_s" in block:
        value = block["deadline_s"]
        if isinstance(value, str) and value.strip().lower() == "none":
            deadline = math.inf
        else:
            deadline = positive(value, f"{where}: deadline_s")
    relinearise = integer(block.get("relinearise", 0), f"{where}: relinearise", 0)
    if relinearise > MAX_RELINEARISE:
        raise fail(f"{where}: relinearise", f"expected an integer in 0..{MAX_RELINEARISE}, got {relinearise}")
    return [(h, every, p, deadline, relinearise) for h in horizons for p in previews]


def _solver_jobs(
    data: Mapping[str, Any], base: Path, where: str, mpc: bool = False
) -> tuple[list[Job], list[str], list[Exclusion]]:
    run_keys = (*_RUN_KEYS, *_MPC_KEYS) if mpc else _RUN_KEYS
    defaults = {**_DEFAULTS, **{k: v for k, v in data.items() if k in run_keys}}
    runs = data.get("runs")
    if runs is None:
        blocks = [(where, defaults)]
    else:
        if not isinstance(runs, list) or not runs or not all(isinstance(r, Mapping) for r in runs):
            raise fail(where, "[[runs]] must be a non-empty array of tables")
        blocks = []
        for i, run in enumerate(runs):
            here = f"{where}: runs[{i}]"
            check_keys(run, (*run_keys, "note"), here)
            merged = {**defaults, **run}
            if "N" in run:
                merged.pop("durations_s", None)
            if "durations_s" in run:
                merged.pop("N", None)
            blocks.append((here, merged))
    cache: dict[Path, ScenarioRef] = {}
    names: dict[str, str] = {}
    jobs: list[Job] = []
    seen: set[str] = set()
    notes: list[str] = []
    for here, block in blocks:
        for key in ("scenarios", "solvers"):
            if key not in block:
                raise fail(here, f"missing key {key!r}")
        if "note" in block:
            notes.append(string(block["note"], f"{here}: note"))
        refs = [
            read_scenario(entry, base, f"{here}: scenarios[{i}]", cache)
            for i, entry in enumerate(nonempty_list(block["scenarios"], f"{here}: scenarios"))
        ]
        for ref in refs:
            if names.setdefault(ref.name, ref.path) != ref.path:
                raise fail(
                    here, f"two scenario files share the name {ref.name!r} ({names[ref.name]}, {ref.path})"
                )
        specs = _solver_specs(block["solvers"], here)
        accuracies = _accuracies(block["accuracy"], here)
        repeats = integer(block["repeats"], f"{here}: repeats", 1)
        time_limit, memory_gb, grace = _limits(block, here)
        threads = _threads(block, here)
        settings = _mpc_settings(block, here) if mpc else [None]
        if mpc:
            from ..mpc import OPERATOR_WINDOWS

            for name, form in specs:
                if form == "operator" and name not in OPERATOR_WINDOWS:
                    raise fail(
                        here,
                        f"{name}:operator cannot solve a receding-horizon window (on the operator form only "
                        f"{', '.join(sorted(OPERATOR_WINDOWS))} do)",
                    )
        for ref in refs:
            for N in sizes(block, ref, here):
                combinations = [
                    (sf, st, a, r)
                    for sf in specs
                    for st in settings
                    for a in accuracies
                    for r in range(repeats)
                ]
                for (solver, form), setting, accuracy, repeat in combinations:
                    fields: dict[str, Any] = dict(
                        scenario=ref.name,
                        scenario_path=ref.path,
                        scenario_text=ref.text,
                        csv_N=ref.csv_N,
                        dt=ref.dt,
                        N=N,
                        solver=solver,
                        form=form,
                        accuracy=accuracy,
                        repeat=repeat,
                        time_limit_s=time_limit,
                        memory_limit_gb=memory_gb,
                        grace_s=grace,
                        threads=threads,
                    )
                    job: Job = (
                        MPCJob(
                            **fields,
                            horizon_s=setting[0],
                            every=setting[1],
                            preview=setting[2],
                            deadline_s=setting[3],
                            relinearise=setting[4],
                        )
                        if setting is not None
                        else SolveJob(**fields)
                    )
                    if job.key in seen:
                        raise fail(here, f"run {job.key} is listed by two [[runs]] blocks")
                    seen.add(job.key)
                    jobs.append(job)
    excluded = []
    raw = data.get("excluded", [])
    if not isinstance(raw, list) or not all(isinstance(e, Mapping) for e in raw):
        raise fail(where, "[[excluded]] must be an array of tables")
    for i, entry in enumerate(raw):
        here = f"{where}: excluded[{i}]"
        check_keys(entry, ("solvers", "reason"), here)
        if "solvers" not in entry or "reason" not in entry:
            raise fail(here, "needs 'solvers' and 'reason'")
        solvers = tuple(
            string(s, f"{here}: solvers[{j}]") for j, s in enumerate(nonempty_list(entry["solvers"], here))
        )
        excluded.append(Exclusion(solvers, string(entry["reason"], f"{here}: reason")))
    return jobs, notes, excluded


def _table1_jobs(data: Mapping[str, Any], base: Path, where: str) -> list[Job]:
    block = {**_DEFAULTS, **data}
    if "scenario" not in block:
        raise fail(where, "missing key 'scenario'")
    ref = read_scenario(block["scenario"], base, f"{where}: scenario", {})
    repeats = integer(block["repeats"], f"{where}: repeats", 1)
    min_time = positive(block.get("min_time_s", 0.2), f"{where}: min_time_s")
    time_limit, memory_gb, grace = _limits(block, where)
    threads = _threads(block, where)
    methods = block.get("methods")
    if not isinstance(methods, Mapping) or not methods:
        raise fail(where, f"[methods] must be a table with some of: {', '.join(TABLE1_METHODS)}")
    jobs: list[Job] = []
    for method, table in methods.items():
        here = f"{where}: methods.{method}"
        if method not in TABLE1_METHODS:
            raise fail(here, f"unknown method {method!r}{did_you_mean(method, TABLE1_METHODS)}")
        if not isinstance(table, Mapping):
            raise fail(here, "expected a table (with key 'N' or 'durations_s', or empty)")
        check_keys(table, ("N", "durations_s"), here)
        for N in sizes(table, ref, here):
            for repeat in range(repeats):
                jobs.append(
                    Table1Job(
                        scenario=ref.name,
                        scenario_path=ref.path,
                        scenario_text=ref.text,
                        csv_N=ref.csv_N,
                        dt=ref.dt,
                        N=N,
                        method=method,
                        repeat=repeat,
                        min_time_s=min_time,
                        time_limit_s=time_limit,
                        memory_limit_gb=memory_gb,
                        grace_s=grace,
                        threads=threads,
                    )
                )
    return jobs


def load_grid(path: str | Path) -> Grid:
    """Read and validate a grid file (see the module docstring for the format).

    Scenario paths are relative to the grid file. Every scenario is loaded and
    every solver and form checked against the registry before anything runs.

    Raises
    ------
    GridError
        With a one-line message naming the file and the key.
    """
    load_plugins()
    path = Path(path)
    where = str(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise GridError(f"{where}: grid file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GridError(f"{where}: cannot read grid file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GridError(f"{where}: malformed TOML: {exc}") from None
    kind = data.get("kind", "solvers")
    if kind not in GRID_KINDS:
        raise fail(where, f"kind must be one of {', '.join(GRID_KINDS)}{did_you_mean(str(kind), GRID_KINDS)}")
    check_keys(data, _TOP_KEYS[kind], where)
    name = string(data.get("name", path.stem), f"{where}: name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail(f"{where}: description", f"expected a string, got {description!r}")
    base = path.resolve().parent
    if kind == "table1":
        return Grid(str(path), name, description, kind, tuple(_table1_jobs(data, base, where)))
    jobs, notes, excluded = _solver_jobs(data, base, where, mpc=kind == "mpc")
    return Grid(str(path), name, description, kind, tuple(jobs), tuple(notes), tuple(excluded))
