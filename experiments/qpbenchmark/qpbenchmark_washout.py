"""qpbenchmark test set of eight lifted washout QPs (issue 10).

    python experiments/qpbenchmark/qpbenchmark_washout.py                  # run all, then report
    python experiments/qpbenchmark/qpbenchmark_washout.py run --settings low_accuracy --author qpwash
    python experiments/qpbenchmark/qpbenchmark_washout.py list_problems    # any qpbenchmark subcommand
    python experiments/qpbenchmark/qpbenchmark_washout.py --probe-timeouts # ProxQP's known timeouts first

The problems are the lifted QPs of ``experiments/scenarios/pitch-surge.toml``
and ``random-ride.toml`` at N = 400, 1000, 4000 and 10000, with the ride
rebuilt at N exactly as ``qpwash run`` does (:func:`qpwash.runner.gridscenario.scenario_at`)
and the matrices passed exactly as ``solvers/qpsolvers_.py`` passes them to
qpsolvers (sparse CSC ``P`` and ``A``, ``lb``/``ub`` with infinite entries).
They are named ``<scenario>_N<N>``, e.g. ``pitch-surge_N400``.

Everything else is qpbenchmark 2.7.1's own: ``TestSet.define_tolerances``
(time limit 10 s in every settings group; ``primal = dual = gap`` = 1e-3,
1e-6, 1e-9 for ``low_accuracy``, ``mid_accuracy``, ``high_accuracy``) and
``TestSet.define_solver_settings`` (the options passed per solver are written
to the report); its fourth group, ``default`` (tolerance 1.0), is dropped.
The solvers are the seven qpwash and qpbenchmark both run on the sparse
lifted form. With no arguments, :func:`main` runs the three
profiles through qpbenchmark's API (:func:`qpbenchmark.run`, then
:class:`qpbenchmark.Report`) into ``results/qpbenchmark/qpbenchmark_results.csv``
(and ``qpbenchmark_washout.md``); with arguments it is qpbenchmark's own CLI.

ProxQP has no time-limit option in qpbenchmark's settings, and a run of it is
not interrupted by qpbenchmark. Runs known to exceed the time limit are listed
in ``KNOWN_TIMEOUTS_FILE`` (a JSON list of ``[problem, solver, settings,
seconds]``, measured with ``--probe-timeouts``: each run in a child process,
killed past the limit); qpbenchmark's known-timeout mechanism then records them
as not found, charged the time limit, without calling the solver.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import qpbenchmark
from qpbenchmark import Problem

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ("scenarios/pitch-surge.toml", "scenarios/random-ride.toml")
SIZES = (400, 1000, 4000, 10000)
SOLVERS = frozenset({"clarabel", "highs", "osqp", "piqp", "proxqp", "qpalm", "scs"})
SETTINGS = ("low_accuracy", "mid_accuracy", "high_accuracy")
RESULTS_DIR = ROOT / "results" / "qpbenchmark"
RESULTS_PATH = RESULTS_DIR / "qpbenchmark_results.csv"
KNOWN_TIMEOUTS_FILE = RESULTS_DIR / "qpbenchmark_known_timeouts.json"
PROBE_SOLVERS = ("proxqp",)
"""Solvers without a time limit in qpbenchmark's settings: probed before the run."""


def washout_problem(scenario: str, N: int) -> Problem:
    """The lifted washout QP of ``scenario`` (relative to ``experiments/``) at length ``N``.

    Built as ``qpwash run`` builds it (grid scenario reference, ride rebuilt
    at ``N``, :func:`qpwash.problem.build_problem`, lifted form) and passed as
    ``solvers/qpsolvers_.py`` passes it (``_problem(solver, form, dense=False)``).
    """
    from qpwash.solvers.qpsolvers_ import _problem

    from qpwash.forms import build_form
    from qpwash.problem import build_problem
    from qpwash.runner.gridscenario import read_scenario, scenario_at

    ref = read_scenario(scenario, ROOT / "experiments", "qpbenchmark_washout", {})
    form = build_form(build_problem(scenario_at(ref, N)), "lifted")
    qp = _problem("piqp", form, dense=False)
    return Problem.from_qpsolvers(qp, name=f"{ref.name}_N{N}")


class QpbenchmarkWashout(qpbenchmark.TestSet):
    """Lifted washout QPs (Cho et al., 2008) of two rides at four lengths."""

    @property
    def description(self) -> str:
        """Description of the test set."""
        return (
            "Lifted (sparse, stage-ordered) QP of the optimal washout of Cho et al. (2008) "
            "for the pitch-surge and seeded random rides of qpwash at N = 400, 1000, 4000 and 10000."
        )

    @property
    def title(self) -> str:
        """Report title."""
        return "qpwash washout test set"

    @property
    def sparse_only(self) -> bool:
        """The lifted form is sparse."""
        return True

    def __init__(self) -> None:
        super().__init__()
        self.solvers = set(self.solvers) & SOLVERS
        self._problems: list[Problem] | None = None
        if KNOWN_TIMEOUTS_FILE.exists():
            for problem, solver, settings, seconds in json.loads(KNOWN_TIMEOUTS_FILE.read_text()):
                self.known_solver_timeouts[(problem, solver, settings)] = float(seconds)

    def define_solver_settings(self) -> None:
        """qpbenchmark's own settings and tolerances, less the ``default`` group (not compared).

        qpbenchmark's report needs results in every group the test set defines,
        and qpwash has no counterpart of ``default`` (tolerance 1.0).
        """
        super().define_solver_settings()
        del self.solver_settings["default"]
        del self.tolerances["default"]

    def __iter__(self) -> Iterator[Problem]:
        """Yield the eight problems (built once, then kept)."""
        if self._problems is None:
            self._problems = [washout_problem(s, N) for s in SCENARIOS for N in SIZES]
        yield from self._problems


def _probe_child(problem: Problem, solver: str, kwargs: dict[str, Any], queue: Any) -> None:
    from qpbenchmark.utils import time_solve_problem

    _solution, runtime = time_solve_problem(problem, solver, **kwargs)
    queue.put(runtime)


def probe_timeouts(test_set: QpbenchmarkWashout, solvers: tuple[str, ...] = PROBE_SOLVERS) -> list[list[Any]]:
    """Measure which runs of ``solvers`` exceed the time limit (each in a child killed past it).

    Returns ``[problem, solver, settings, seconds]`` for every run that did not
    return within 1.05 times the limit (``seconds`` is the wall time it was
    given before the kill, a lower bound on its runtime). Smaller N first; once a
    (solver, settings) pair times out at some N of a scenario, larger N of that
    scenario are recorded as timeouts without a call.
    """
    ctx = mp.get_context("fork")
    out: list[list[Any]] = []
    for solver in solvers:
        for settings in SETTINGS:
            limit = test_set.tolerances[settings].runtime
            kwargs = test_set.solver_settings[settings][solver]
            timed_out: set[str] = set()
            for problem in test_set:
                scenario = problem.name.rsplit("_N", 1)[0]
                if scenario in timed_out:
                    out.append([problem.name, solver, settings, 1.05 * limit])
                    continue
                queue = ctx.Queue()
                child = ctx.Process(target=_probe_child, args=(problem, solver, kwargs, queue))
                t0 = time.perf_counter()
                child.start()
                child.join(1.05 * limit)
                waited = time.perf_counter() - t0
                if child.is_alive():
                    child.kill()
                    child.join()
                    timed_out.add(scenario)
                    out.append([problem.name, solver, settings, round(waited, 3)])
                    print(
                        f"probe: {problem.name} {solver} {settings}: killed after {waited:.1f} s", flush=True
                    )
                else:
                    print(
                        f"probe: {problem.name} {solver} {settings}: returned in {waited:.1f} s", flush=True
                    )
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the test set with qpbenchmark (its API with no arguments, else its CLI)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    argv = sys.argv[1:] if argv is None else argv
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    if argv == ["--probe-timeouts"]:
        timeouts = probe_timeouts(QpbenchmarkWashout())
        KNOWN_TIMEOUTS_FILE.write_text(json.dumps(timeouts, indent=1) + "\n")
        return 0
    if argv:
        from qpbenchmark.benchmark import main as qpbenchmark_main

        sys.argv = [sys.argv[0], *argv]
        qpbenchmark_main(test_set_path=Path(__file__).resolve(), results_path=RESULTS_PATH)
        return 0
    test_set = QpbenchmarkWashout()
    results = qpbenchmark.Results(RESULTS_PATH, test_set)
    for settings in SETTINGS:
        qpbenchmark.run(test_set, results, only_settings=settings)
    qpbenchmark.Report("qpwash", results).write(str(RESULTS_DIR / "qpbenchmark_washout.md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
