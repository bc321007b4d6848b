"""The N = 1e5 sequential-QP trace with every trial pickled, and where each step between trials goes.

    python experiments/hexapod/hexapod_sqp_pickles.py run DIR
    python experiments/hexapod/hexapod_sqp_pickles.py steps DIR T0 T1 ...
    python experiments/hexapod/hexapod_sqp_pickles.py spots DIR SAMPLE ... -- T0 T1 ...

``run``: the trace of ``hexapod_sqp_trace.py`` on ``experiments/scenarios/hexapod-random6-sqp-1e5.toml``
(10 re-solves, fftcg, mid), each trial's problem and answer ``u`` pickled as ``DIR/trialT.pkl``
(about 140 MB each). ``steps``: for each pair of trials, the largest pose step (angles times the
joint radius) and its sample, how many samples step more than 1e-3 / 1e-4 / 1e-5 m, the worst exact
leg excess of the second and the leg margins at the step's sample. ``spots``: the largest step
within 30 samples of each given sample, for each pair of trials.
"""

from __future__ import annotations

import itertools
import pickle
import runpy
import sys
from pathlib import Path
from typing import Any

import numpy as np

import qpwash.sqp as sqp

TRACE = Path(__file__).resolve().parent / "hexapod_sqp_trace.py"
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hexapod-random6-sqp-1e5.toml"


def run(out: Path) -> None:
    """The trace, each trial pickled to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    inner = sqp.sequential_qp

    def pickled(problem: Any, outcome: Any, solve_once: Any, *, callback: Any = None) -> Any:
        def save(trial: sqp.Trial) -> None:
            u = None if trial.outcome.trajectory is None else trial.outcome.trajectory.u_s
            with open(out / f"trial{trial.number}.pkl", "wb") as f:
                pickle.dump({"problem": trial.problem, "u": u, "accepted": trial.accepted}, f)
            if callback is not None:
                callback(trial)

        return inner(problem, outcome, solve_once, callback=save)

    sqp.sequential_qp = pickled  # type: ignore[assignment]
    sys.argv = [str(TRACE), str(SCENARIO), "10", "trust", "fftcg", "time_limit=3600"]
    runpy.run_path(str(TRACE), run_name="__main__")


def _poses(folder: Path, trials: list[int]) -> tuple[Any, dict[int, np.ndarray]]:
    loaded = {t: pickle.load(open(folder / f"trial{t}.pkl", "rb")) for t in trials}
    problem = loaded[trials[0]]["problem"]
    return problem, {t: problem.pose(loaded[t]["u"]) for t in trials}


def _steps(problem: Any, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    r = problem.hexapod.platform_radius
    return np.max(np.abs(b - a) * np.array([1.0, 1.0, 1.0, r, r, r]), axis=1)


def steps(folder: Path, trials: list[int]) -> None:
    """Each pair's largest step, how widely it spreads, and the legs at its sample."""
    problem, poses = _poses(folder, trials)
    hexapod = problem.hexapod
    for a, b in itertools.pairwise(trials):
        s = _steps(problem, poses[a], poses[b])
        k = int(s.argmax())
        lengths = hexapod.leg_lengths(poses[b])
        over = np.maximum(np.maximum(lengths - hexapod.l_max, hexapod.l_min - lengths), 0.0).max(axis=1)
        counts = ", ".join(f">{x:g}: {int((s > x).sum())}" for x in (1e-3, 1e-4, 1e-5))
        print(f"{a} -> {b}: largest step {s[k]:.3g} m at sample {k}; samples stepping {counts}")
        print(f"   legs over at {b}: {over.max():.3g} m at sample {int(over.argmax())}")
        margins = f"l_max - l {np.round(hexapod.l_max - lengths[k], 5)}"
        print(f"   at {k}: {margins}, l - l_min {np.round(lengths[k] - hexapod.l_min, 5)}")


def spots(folder: Path, samples: list[int], trials: list[int]) -> None:
    """The largest step within 30 samples of each of ``samples``, per pair of trials."""
    problem, poses = _poses(folder, trials)
    for a, b in itertools.pairwise(trials):
        s = _steps(problem, poses[a], poses[b])
        near = ", ".join(f"{k}: {s[max(0, k - 30) : k + 30].max():.3g}" for k in samples)
        print(f"{a} -> {b}: {near}")


def main(argv: list[str]) -> int:
    """The command line (module docstring); 2 and the usage on a bad one."""
    command, args = (argv[0], argv[1:]) if argv else ("", [])
    if command == "run" and len(args) == 1:
        run(Path(args[0]))
        return 0
    if command == "steps" and len(args) >= 3:
        steps(Path(args[0]), [int(a) for a in args[1:]])
        return 0
    if command == "spots" and "--" in args[1:]:
        cut = args.index("--")
        spots(Path(args[0]), [int(a) for a in args[1:cut]], [int(a) for a in args[cut + 1 :]])
        return 0
    sys.stderr.write(__doc__ or "")
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
