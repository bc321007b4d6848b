"""One run of a grid, as a small serialisable record.

A job carries everything its child process needs (the scenario's TOML text
included, so that a Dask worker needs no copy of the grid), and a stable
:attr:`~Job.key` that identifies its row in the results: a rerun skips the
keys already recorded.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

from ..errors import InputError

__all__ = ["Job", "MPCJob", "SolveJob", "Table1Job", "job_from_dict"]


@dataclass(frozen=True)
class _JobBase:
    """Fields shared by every job.

    Parameters
    ----------
    scenario
        Scenario name (unique in its grid).
    scenario_path
        Path of the scenario file (for messages and CSV rides).
    scenario_text
        The scenario's TOML text.
    csv_N
        For a CSV ride, its N; else ``None``.
    dt
        Sample period [s].
    N
        Index of the last sample; the ride is rebuilt at this length.
    repeat
        Repeat index, from 0.
    time_limit_s
        Wall-clock limit of the run [s], passed to the backend and enforced by a kill.
    memory_limit_gb
        Address-space limit of the child above its import baseline [GB, 1e9 bytes].
    grace_s
        Extra wall time past ``time_limit_s`` before the child is killed [s].
    threads
        BLAS/OpenMP threads of the child (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``,
        ``MKL_NUM_THREADS``); ``None`` leaves the libraries' defaults.
    """

    scenario: str
    scenario_path: str
    scenario_text: str
    csv_N: int | None
    dt: float
    N: int
    repeat: int
    time_limit_s: float
    memory_limit_gb: float
    grace_s: float
    threads: int | None = None

    kind: ClassVar[str] = ""

    def __post_init__(self) -> None:
        if self.N < 2:
            raise InputError(f"N must be >= 2, got {self.N}")
        if self.repeat < 0:
            raise InputError(f"repeat must be >= 0, got {self.repeat}")
        for label in ("time_limit_s", "memory_limit_gb"):
            value = getattr(self, label)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{label} must be finite and > 0, got {value}")
        if not (math.isfinite(self.grace_s) and self.grace_s >= 0):
            raise InputError(f"grace_s must be finite and >= 0, got {self.grace_s}")
        if self.threads is not None and self.threads < 1:
            raise InputError(f"threads must be >= 1, got {self.threads}")

    @property
    def key(self) -> str:
        """Stable identity of the job's row(s) in the results."""
        raise NotImplementedError

    @property
    def kill_after_s(self) -> float:
        """Wall time after which the child is killed [s]."""
        return self.time_limit_s + self.grace_s

    @property
    def memory_limit_bytes(self) -> int:
        """``memory_limit_gb`` in bytes."""
        return int(self.memory_limit_gb * 1e9)

    def identity(self) -> dict[str, Any]:
        """The columns that identify the job's rows (no scenario text)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :func:`job_from_dict` inverts it."""
        return {"kind": self.kind, **dataclasses.asdict(self)}


@dataclass(frozen=True)
class SolveJob(_JobBase):
    """One solve: a scenario at length N by one backend in one form and profile.

    Parameters
    ----------
    solver
        Backend name.
    form
        Concrete form kind (``condensed-dense``, ``condensed-sparse``, ``lifted``, ``operator``).
    accuracy
        Profile name.
    """

    solver: str = ""
    form: str = ""
    accuracy: str = "mid"

    kind: ClassVar[str] = "solve"

    @property
    def key(self) -> str:
        """``scenario|N=..|solver|form|accuracy|repeat``."""
        return f"{self.scenario}|N={self.N}|{self.solver}|{self.form}|{self.accuracy}|{self.repeat}"

    def identity(self) -> dict[str, Any]:
        """``scenario, N, solver, form, accuracy, repeat``."""
        return {
            "scenario": self.scenario,
            "N": self.N,
            "solver": self.solver,
            "form": self.form,
            "accuracy": self.accuracy,
            "repeat": self.repeat,
        }


@dataclass(frozen=True)
class Table1Job(_JobBase):
    """One Table 1 measurement: every step of one method at length N.

    Parameters
    ----------
    method
        ``condensed-dense`` (Sec. 3.1) or ``operator`` (Sec. 3.2).
    min_time_s
        Each product is repeated until this much time is spent (at least 3 times) [s].
    """

    method: str = ""
    min_time_s: float = 0.2

    kind: ClassVar[str] = "table1"

    @property
    def key(self) -> str:
        """``table1|scenario|method|N=..|repeat``."""
        return f"table1|{self.scenario}|{self.method}|N={self.N}|{self.repeat}"

    def identity(self) -> dict[str, Any]:
        """``scenario, method, N, repeat``."""
        return {"scenario": self.scenario, "method": self.method, "N": self.N, "repeat": self.repeat}


@dataclass(frozen=True)
class MPCJob(SolveJob):
    """One receding-horizon run (:func:`qpwash.mpc.run_mpc`) of a scenario by one backend.

    Parameters
    ----------
    horizon_s
        Window length [s].
    every
        Control period in samples.
    preview
        ``perfect`` or ``hold``.
    deadline_s
        Deadline of a step [s] (:class:`qpwash.mpc.MPCSettings`): ``None``, the
        control period; ``inf``, none.
    relinearise
        On a hexapod, re-linearisations of the legs a step may make (:class:`qpwash.mpc.MPCSettings`).
    """

    horizon_s: float = 1.0
    every: int = 1
    preview: str = "perfect"
    deadline_s: float | None = None
    relinearise: int = 0

    kind: ClassVar[str] = "mpc"

    @property
    def key(self) -> str:
        """``mpc|scenario|N=..|solver|form|accuracy|H=..|K=..|preview|repeat``; ``|D=..`` with a deadline.

        ``|R=..`` after the preview with re-linearisations (:attr:`relinearise` > 0).
        """
        deadline = "" if self.deadline_s is None else f"|D={self.deadline_s:g}"
        relin = f"|R={self.relinearise}" if self.relinearise else ""
        return (
            f"mpc|{self.scenario}|N={self.N}|{self.solver}|{self.form}|{self.accuracy}"
            f"|H={self.horizon_s:g}|K={self.every}|{self.preview}{relin}{deadline}|{self.repeat}"
        )

    def identity(self) -> dict[str, Any]:
        """The solve identity plus ``horizon_s, every, preview`` (and ``deadline_set_s``)."""
        return {
            **super().identity(),
            "horizon_s": self.horizon_s,
            "every": self.every,
            "preview": self.preview,
            "deadline_set_s": self.deadline_s,
            "relinearise": self.relinearise,
        }


Job = SolveJob | Table1Job | MPCJob

_KINDS: dict[str, type[SolveJob] | type[Table1Job] | type[MPCJob]] = {
    "solve": SolveJob,
    "table1": Table1Job,
    "mpc": MPCJob,
}


def job_from_dict(data: dict[str, Any]) -> Job:
    """Rebuild a job from :meth:`~_JobBase.to_dict` output."""
    fields = dict(data)
    kind = fields.pop("kind", None)
    if kind not in _KINDS:
        raise InputError(f"unknown job kind {kind!r}; expected one of {', '.join(_KINDS)}")
    return _KINDS[kind](**fields)
