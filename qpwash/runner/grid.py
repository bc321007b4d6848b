"""Grid files: which runs an experiment is made of, validated once.

A grid is a TOML file in ``experiments/``. Two kinds exist.

``kind = "solvers"`` (the default) is the cartesian product
scenario x N x solver:form x accuracy x repeat:

.. code-block:: toml

    name = "main"                                # default: the file stem
    description = "one line for the report"
    scenarios = ["scenarios/pitch-surge.toml"]   # relative to the grid file
    durations_s = [4, 40, 400]                   # each gives N = duration/dt (or: N = [...])
    solvers = ["piqp:lifted", "daqp:condensed"]  # NAME:FORM, see ``qpwash solvers``
    accuracy = ["mid"]                           # low, mid, high (a string or a list)
    repeats = 3
    time_limit_s = 600                           # per run, passed to the backend and enforced
    memory_limit_gb = 8                          # per run, above the child's import baseline
    grace_s = 10                                 # wall time past time_limit_s before the kill

    [[runs]]                                     # optional blocks; their union is the grid
    note = "condensed forms only up to N = 1000"
    solvers = ["daqp:condensed"]
    N = [400, 1000]                              # any top-level key may be overridden

    [[excluded]]                                 # combinations left out on purpose (reported)
    solvers = ["highs:lifted"]
    reason = "hits the 60 s time limit at N = 400"

When ``[[runs]]`` is present the top-level keys are defaults for the blocks
and not a run of their own.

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
from ..errors import InputError, QpwashError
from ..ride import n_samples
from ..scenario import load_scenario, scenario_from_dict
from ..solvers import get_backend, get_profile, resolve_form
from .jobs import Job, SolveJob, Table1Job
from .plugins import load_plugins

__all__ = [
    "GRID_KINDS",
    "TABLE1_METHODS",
    "Exclusion",
    "Grid",
    "GridError",
    "ScenarioRef",
    "load_grid",
]

GRID_KINDS = ("solvers", "table1")
TABLE1_METHODS = ("condensed-dense", "operator")
"""Methods of Table 1: the paper's Sec. 3.1 (dense H) and Sec. 3.2 (FFT operators)."""

_LIMIT_KEYS = ("time_limit_s", "memory_limit_gb", "grace_s")
_RUN_KEYS = ("scenarios", "durations_s", "N", "solvers", "accuracy", "repeats", *_LIMIT_KEYS)
_TOP_KEYS: dict[str, tuple[str, ...]] = {
    "solvers": ("kind", "name", "description", *_RUN_KEYS, "runs", "excluded"),
    "table1": ("kind", "name", "description", "scenario", "repeats", "min_time_s", "methods", *_LIMIT_KEYS),
}
_DEFAULTS: dict[str, Any] = {
    "accuracy": ["mid"],
    "repeats": 1,
    "time_limit_s": 600.0,
    "memory_limit_gb": 8.0,
    "grace_s": 10.0,
}


class GridError(InputError):
    """Invalid grid file or grid value."""


@dataclass(frozen=True)
class ScenarioRef:
    """A scenario file of a grid, read once.

    Parameters
    ----------
    name
        The scenario's name (its ``name`` key, else the file stem); unique in a grid.
    path
        Resolved path of the file.
    text
        The TOML text, shipped to the child processes (and Dask workers).
    dt
        Sample period [s].
    csv_N
        For a CSV ride, the only N it can give; ``None`` for builtin and random rides.
    """

    name: str
    path: str
    text: str
    dt: float
    csv_N: int | None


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


# ----------------------------------------------------------------- value checks
def _fail(where: str, message: str) -> GridError:
    return GridError(f"{where}: {message}")


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise _fail(where, f"unknown key {key!r}{did_you_mean(key, allowed)}")


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(where, f"expected a non-empty string, got {value!r}")
    return value


def _list(value: Any, where: str, *, allow_scalar: bool = False) -> list[Any]:
    if allow_scalar and not isinstance(value, list):
        value = [value]
    if not isinstance(value, list) or not value:
        raise _fail(where, f"expected a non-empty list, got {value!r}")
    return value


def _positive(value: Any, where: str, *, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, f"expected a number, got {type(value).__name__} {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise _fail(where, f"expected a finite number {bound}, got {value!r}")
    return number


def _integer(value: Any, where: str, minimum: int) -> int:
    if isinstance(value, float) and value.is_integer() and math.isfinite(value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(where, f"expected an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise _fail(where, f"expected an integer >= {minimum}, got {value}")
    return value


# ----------------------------------------------------------------- pieces
def _scenario(entry: Any, base: Path, where: str, cache: dict[Path, ScenarioRef]) -> ScenarioRef:
    path = Path(_string(entry, where))
    path = (path if path.is_absolute() else base / path).resolve()
    if path in cache:
        return cache[path]
    try:
        scenario = load_scenario(path)
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except QpwashError as exc:
        raise _fail(where, str(exc)) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:  # pragma: no cover - raced
        raise _fail(where, f"cannot read {path}: {exc}") from None
    csv_N = scenario.N if "csv" in data.get("trajectory", {}) else None
    ref = ScenarioRef(name=scenario.name, path=str(path), text=text, dt=scenario.dt, csv_N=csv_N)
    cache[path] = ref
    return ref


def scenario_at(ref: ScenarioRef, N: int) -> Any:
    """The scenario of ``ref`` with its ride rebuilt at length ``N``.

    Builtin rides are the same builtin over ``N dt`` seconds, random rides keep
    their seed and options; a CSV ride only gives its own N.

    Raises
    ------
    GridError
        If a CSV ride is asked for another N.
    """
    if ref.csv_N is not None:
        if N != ref.csv_N:
            raise GridError(f"{ref.path}: a CSV ride gives only N = {ref.csv_N}, the grid asks N = {N}")
        return load_scenario(ref.path)
    data = tomllib.loads(ref.text)
    data["trajectory"]["duration"] = N * ref.dt
    source = Path(ref.path)
    return scenario_from_dict(data, base_dir=source.parent, source=ref.path, default_name=source.stem)


def _sizes(block: Mapping[str, Any], ref: ScenarioRef, where: str) -> list[int]:
    has_d, has_n = "durations_s" in block, "N" in block
    if has_d == has_n:
        raise _fail(where, "needs exactly one of 'durations_s' or 'N'")
    if has_n:
        sizes = [_integer(v, f"{where}: N[{i}]", 2) for i, v in enumerate(_list(block["N"], f"{where}: N"))]
    else:
        sizes = []
        for i, v in enumerate(_list(block["durations_s"], f"{where}: durations_s")):
            duration = _positive(v, f"{where}: durations_s[{i}]")
            try:
                sizes.append(n_samples(duration, ref.dt))
            except InputError as exc:
                raise _fail(f"{where}: durations_s[{i}]", str(exc)) from None
    if ref.csv_N is not None:
        for N in sizes:
            if N != ref.csv_N:
                raise _fail(
                    where,
                    f"scenario {ref.name!r} has a CSV ride with N = {ref.csv_N}; it cannot give N = {N}",
                )
    return sorted(set(sizes))


def _solver_specs(value: Any, where: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for i, entry in enumerate(_list(value, f"{where}: solvers")):
        here = f"{where}: solvers[{i}]"
        text = _string(entry, here)
        if text.count(":") != 1:
            raise _fail(here, f"expected 'SOLVER:FORM' (e.g. 'piqp:lifted'), got {text!r}")
        name, form = (part.strip() for part in text.split(":"))
        try:
            kind = resolve_form(get_backend(name), form)
        except QpwashError as exc:
            raise _fail(here, str(exc)) from None
        if (name, kind) in out:
            raise _fail(here, f"{name}:{kind} is listed twice")
        out.append((name, kind))
    return out


def _accuracies(value: Any, where: str) -> list[str]:
    out = []
    for i, entry in enumerate(_list(value, f"{where}: accuracy", allow_scalar=True)):
        name = _string(entry, f"{where}: accuracy[{i}]")
        try:
            get_profile(name)
        except QpwashError as exc:
            raise _fail(f"{where}: accuracy[{i}]", str(exc)) from None
        out.append(name)
    return list(dict.fromkeys(out))


def _limits(block: Mapping[str, Any], where: str) -> tuple[float, float, float]:
    return (
        _positive(block["time_limit_s"], f"{where}: time_limit_s"),
        _positive(block["memory_limit_gb"], f"{where}: memory_limit_gb"),
        _positive(block["grace_s"], f"{where}: grace_s", allow_zero=True),
    )


# ----------------------------------------------------------------- kinds
def _solver_jobs(
    data: Mapping[str, Any], base: Path, where: str
) -> tuple[list[Job], list[str], list[Exclusion]]:
    defaults = {**_DEFAULTS, **{k: v for k, v in data.items() if k in _RUN_KEYS}}
    runs = data.get("runs")
    if runs is None:
        blocks = [(where, defaults)]
    else:
        if not isinstance(runs, list) or not runs or not all(isinstance(r, Mapping) for r in runs):
            raise _fail(where, "[[runs]] must be a non-empty array of tables")
        blocks = []
        for i, run in enumerate(runs):
            here = f"{where}: runs[{i}]"
            _check_keys(run, (*_RUN_KEYS, "note"), here)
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
                raise _fail(here, f"missing key {key!r}")
        if "note" in block:
            notes.append(_string(block["note"], f"{here}: note"))
        refs = [
            _scenario(entry, base, f"{here}: scenarios[{i}]", cache)
            for i, entry in enumerate(_list(block["scenarios"], f"{here}: scenarios"))
        ]
        for ref in refs:
            if names.setdefault(ref.name, ref.path) != ref.path:
                raise _fail(
                    here, f"two scenario files share the name {ref.name!r} ({names[ref.name]}, {ref.path})"
                )
        specs = _solver_specs(block["solvers"], here)
        accuracies = _accuracies(block["accuracy"], here)
        repeats = _integer(block["repeats"], f"{here}: repeats", 1)
        time_limit, memory_gb, grace = _limits(block, here)
        for ref in refs:
            for N in _sizes(block, ref, here):
                for solver, form in specs:
                    for accuracy in accuracies:
                        for repeat in range(repeats):
                            job = SolveJob(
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
                            )
                            if job.key in seen:
                                raise _fail(here, f"run {job.key} is listed by two [[runs]] blocks")
                            seen.add(job.key)
                            jobs.append(job)
    excluded = []
    raw = data.get("excluded", [])
    if not isinstance(raw, list) or not all(isinstance(e, Mapping) for e in raw):
        raise _fail(where, "[[excluded]] must be an array of tables")
    for i, entry in enumerate(raw):
        here = f"{where}: excluded[{i}]"
        _check_keys(entry, ("solvers", "reason"), here)
        if "solvers" not in entry or "reason" not in entry:
            raise _fail(here, "needs 'solvers' and 'reason'")
        solvers = tuple(
            _string(s, f"{here}: solvers[{j}]") for j, s in enumerate(_list(entry["solvers"], here))
        )
        excluded.append(Exclusion(solvers, _string(entry["reason"], f"{here}: reason")))
    return jobs, notes, excluded


def _table1_jobs(data: Mapping[str, Any], base: Path, where: str) -> list[Job]:
    block = {**_DEFAULTS, **data}
    if "scenario" not in block:
        raise _fail(where, "missing key 'scenario'")
    ref = _scenario(block["scenario"], base, f"{where}: scenario", {})
    repeats = _integer(block["repeats"], f"{where}: repeats", 1)
    min_time = _positive(block.get("min_time_s", 0.2), f"{where}: min_time_s")
    time_limit, memory_gb, grace = _limits(block, where)
    methods = block.get("methods")
    if not isinstance(methods, Mapping) or not methods:
        raise _fail(where, f"[methods] must be a table with some of: {', '.join(TABLE1_METHODS)}")
    jobs: list[Job] = []
    for method, table in methods.items():
        here = f"{where}: methods.{method}"
        if method not in TABLE1_METHODS:
            raise _fail(here, f"unknown method {method!r}{did_you_mean(method, TABLE1_METHODS)}")
        if not isinstance(table, Mapping):
            raise _fail(here, "expected a table with key 'N' or 'durations_s'")
        _check_keys(table, ("N", "durations_s"), here)
        for N in _sizes(table, ref, here):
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
        raise _fail(
            where, f"kind must be one of {', '.join(GRID_KINDS)}{did_you_mean(str(kind), GRID_KINDS)}"
        )
    _check_keys(data, _TOP_KEYS[kind], where)
    name = _string(data.get("name", path.stem), f"{where}: name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(f"{where}: description", f"expected a string, got {description!r}")
    base = path.resolve().parent
    if kind == "table1":
        return Grid(str(path), name, description, kind, tuple(_table1_jobs(data, base, where)))
    jobs, notes, excluded = _solver_jobs(data, base, where)
    return Grid(str(path), name, description, kind, tuple(jobs), tuple(notes), tuple(excluded))
