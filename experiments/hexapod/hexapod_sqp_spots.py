"""Where the hexapod's sequential QP fails at N = 1e5: per-sample arrays of its re-solves.

    python experiments/hexapod/hexapod_sqp_spots.py run DIR K [so]
    python experiments/hexapod/hexapod_sqp_spots.py show DIR T0 T1 ...
    python experiments/hexapod/hexapod_sqp_spots.py spot DIR SAMPLE T0 T1 ...

``run``: the sequential QP of ``experiments/scenarios/hexapod-random6-sqp-1e5.toml`` (fftcg,
mid) with at most K re-solves (``so``, the recorded runs' flag for the second-order acceptance, is
accepted and ignored: that acceptance is no longer in the code), each trial's pose, exact leg lengths, leg
multipliers and pose weight saved as ``DIR/trialT.npz`` (trial 0: the first solve). ``show``: for
each pair of consecutive trials, the samples where the step and the exact legs' excess are large,
in runs, and the pose weight's eigenvalues. ``spot``: one sample's pose, leg margins, multipliers
and weight eigenvalues per trial. (The diagnosis of ``results/hexapod/sqp3/README.md``; about 5
minutes for K = 3 on a quiet machine.)
"""

from __future__ import annotations

import dataclasses
import itertools
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import qpwash.sqp as sqp
from qpwash.pipeline import _solve_once, reduce
from qpwash.scenario import load_scenario
from qpwash.sixdof import SixDofProblem

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "hexapod-random6-sqp-1e5.toml"


def _first() -> SixDofProblem:
    problem = reduce(load_scenario(SCENARIO))
    assert isinstance(problem, SixDofProblem) and problem.hexapod is not None
    return problem


def run(out: Path, budget: int) -> None:
    """The sequential QP with ``budget`` re-solves, every trial saved."""
    first = _first()
    assert first.workspace is not None and first.hexapod is not None
    hexapod = first.hexapod
    first = dataclasses.replace(first, workspace=dataclasses.replace(first.workspace, relinearise=budget))
    out.mkdir(parents=True, exist_ok=True)
    clock = [time.perf_counter()]

    def once(problem: SixDofProblem) -> Any:
        clock[0] = time.perf_counter()
        return _solve_once(problem, "fftcg", "operator", "mid", time_limit_s=3600)

    def save(number: int, problem: SixDofProblem, outcome: Any) -> None:
        arrays: dict[str, Any] = {}
        if outcome.trajectory is not None:
            pose = first.pose(outcome.trajectory.u_s)
            arrays.update(pose=pose, lengths=hexapod.leg_lengths(pose))
        if outcome.coupling_lam is not None and problem.coupling is not None:
            arrays.update(lam=np.asarray(outcome.coupling_lam), labels=np.array(problem.coupling.labels))
        if problem.pose_weight is not None:
            arrays.update(W=problem.pose_weight.W)
        np.savez(out / f"trial{number}.npz", **arrays)

    def show(trial: sqp.Trial) -> None:
        cost = trial.outcome.trajectory.cost if trial.outcome.trajectory is not None else None
        seconds = time.perf_counter() - clock[0]
        print(
            trial.number,
            trial.outcome.status,
            cost,
            f"legs {trial.legs_m:.3g} m",
            f"step {trial.step_m:.3g} m",
            "accepted" if trial.accepted else "rejected",
            f"{seconds:.1f} s",
            flush=True,
        )
        save(trial.number, trial.problem, trial.outcome)

    start = once(first)
    save(0, first, start)
    print(0, start.status, start.trajectory.cost if start.trajectory is not None else None, flush=True)
    result = sqp.sequential_qp(first, start, once, callback=show)
    print(result.extras["sqp_stop"], "-", result.extras["sqp_stop_detail"])


def _excess(first: SixDofProblem, lengths: np.ndarray) -> np.ndarray:
    assert first.hexapod is not None
    hx = first.hexapod
    return np.maximum(np.maximum(lengths - hx.l_max, hx.l_min - lengths), 0.0).max(axis=1)


def _units(first: SixDofProblem) -> np.ndarray:
    assert first.hexapod is not None
    r = first.hexapod.platform_radius
    return np.array([1.0, 1.0, 1.0, r, r, r])


def _legs(trial: Any) -> np.ndarray:
    labels = list(trial["labels"])
    return np.asarray(trial["lam"])[:, [i for i, label in enumerate(labels) if label.startswith("leg ")]]


def show(out: Path, numbers: list[int]) -> None:
    """Steps and excesses between consecutive trials, in runs of samples."""
    first = _first()
    trials = {k: np.load(out / f"trial{k}.npz") for k in numbers}
    scale = _units(first)
    for a, b in itertools.pairwise(numbers):
        steps = (np.abs(trials[b]["pose"] - trials[a]["pose"]) * scale).max(axis=1)
        excess = _excess(first, trials[b]["lengths"])
        print(
            f"trial {b} from {a}: step {steps.max():.3e} m at sample {steps.argmax()}, "
            f"exact legs {excess.max():.3e} m at {excess.argmax()}"
        )
        for level in (1e-3, 1e-4, 1e-5):
            idx = np.flatnonzero(excess > level)
            runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []
            print(
                f"  excess > {level:g} m: {idx.size} samples in {len(runs)} runs, first runs",
                [(int(r[0]), int(r[-1])) for r in runs[:6]],
            )
        if "W" in trials[b]:
            values = np.linalg.eigvalsh(trials[b]["W"] / scale[None, :, None] / scale[None, None, :])
            print(
                f"  pose weight (joint-radius units): smallest eigenvalue {values[:, 0].min():.3e}, "
                f"largest {values.max():.3e}"
            )


def spot(out: Path, sample: int, numbers: list[int]) -> None:
    """One sample across the trials."""
    first = _first()
    assert first.hexapod is not None
    hx = first.hexapod
    scale = _units(first)
    np.set_printoptions(precision=4, linewidth=150)
    for k in numbers:
        trial = np.load(out / f"trial{k}.npz")
        lengths = trial["lengths"][sample]
        print(f"trial {k}: pose {trial['pose'][sample]}")
        print(f"  l - l_min {lengths - hx.l_min}\n  l_max - l {hx.l_max - lengths}")
        if "lam" in trial:
            print(f"  leg multipliers {_legs(trial)[sample]}")
        if "W" in trial:
            values = np.linalg.eigvalsh(trial["W"][sample] / scale[:, None] / scale[None, :])
            print(f"  weight eigenvalues {values}")


def main(argv: list[str]) -> int:
    if len(argv) >= 3 and argv[0] == "run":
        run(Path(argv[1]), int(argv[2]))  # a trailing "so" (the recorded runs' flag) is ignored
    elif len(argv) >= 3 and argv[0] == "show":
        show(Path(argv[1]), [int(a) for a in argv[2:]])
    elif len(argv) >= 4 and argv[0] == "spot":
        spot(Path(argv[1]), int(argv[2]), [int(a) for a in argv[3:]])
    else:
        print(__doc__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
