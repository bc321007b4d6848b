"""The SIMONA hexapod (a published machine) on the JSBSim c1722 ride: backends compared, then the whole ride.

    python experiments/hexapod/hexapod_simona.py OUT

Uses ``experiments/scenarios/hexapod-simona-c1722.toml`` (the ``simona``
preset's six legs, the sequential QP with its trust region). Writes into OUT:

* ``simona-c1722-20s.csv`` and ``.toml``: the first 20 s of the ride, solved
  (``qpwash solve``, mid) with fftcg (operator form), PIQP and Clarabel
  (lifted form), to compare J;
* ``simona-c1722.toml``: the whole ride (N = 19900), solved with fftcg, and
  its exact leg lengths against the strokes (``simona-c1722-legs.png``);
* ``simona-solves.csv``: status, J, certificate, exact leg excess, re-solves,
  trust region, time of each solve. Trajectory CSVs stay in OUT (git-ignored).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]  # experiments/
sys.path.insert(0, str(ROOT / "sixdof"))  # the six-DOF study's helpers
from sixdof_figures import legs_figure, solve, with_ride, write_table  # noqa: E402


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    template = (ROOT / "scenarios" / "hexapod-simona-c1722.toml").read_text()
    ride = pd.read_csv(ROOT / "rides" / "c1722.csv")
    ride.iloc[:2001].to_csv(out / "simona-c1722-20s.csv", index=False)
    short = with_ride(template, out / "simona-c1722-20s.csv", out / "simona-c1722-20s.toml")
    rows = [
        solve(short, solver, form, out / f"simona-c1722-20s-{solver}.csv")
        for solver, form in (("fftcg", "operator"), ("piqp", "lifted"), ("clarabel", "lifted"))
    ]
    whole = with_ride(template, ROOT / "rides" / "c1722.csv", out / "simona-c1722.toml")
    rows.append(solve(whole, "fftcg", "operator", out / "simona-c1722-fftcg.csv"))
    legs_figure(out / "simona-c1722-fftcg.csv", "simona", out / "simona-c1722-legs.png")
    write_table(rows, out / "simona-solves.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
