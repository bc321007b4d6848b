"""fftcg with the hexapod on the JSBSim c1722 ride: the 20 s cut against PIQP/Clarabel, then the whole ride.

    python experiments/hexapod/hexapod_c1722_fftcg.py OUT

Needs ``OUT/hexapod-c1722-20s.toml`` and its ride (written by
``python experiments/sixdof/sixdof_figures.py OUT``, which solves it with PIQP and
Clarabel: ``results/sixdof``). Solves (``qpwash solve``, operator form, mid)
with ``fftcg`` (one interior point over the coupled pairs, a sequential QP
re-linearising the legs about each solution):

* the first 20 s of c1722 with the generic hexapod and the cylinder
  (``relinearise = 6``, as the PIQP and Clarabel solves), to compare J;
* the whole ride (``experiments/scenarios/hexapod-c1722.toml``, N = 19900)
  with up to 30 re-solves (its ``relinearise = 30``; the trust region of
  :mod:`qpwash.sqp` takes 18), written as ``OUT/hexapod-c1722-sqp.toml``,
  and draws its exact leg lengths against the strokes
  (``OUT/hexapod-c1722-legs.png``).

Writes ``OUT/hexapod-fftcg-solves.csv`` (status, J, certificate, exact leg excess,
re-linearisations, time of each solve). Trajectory CSVs are left in OUT
(git-ignored: megabytes).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # experiments/
sys.path.insert(0, str(ROOT / "sixdof"))  # the six-DOF study's helpers
from sixdof_figures import legs_figure, solve, with_ride, write_table  # noqa: E402


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[0])
    short = out / "hexapod-c1722-20s.toml"
    if not short.exists():
        hint = f"run python experiments/sixdof/sixdof_figures.py {out} first"
        print(f"{short} is missing: {hint}", file=sys.stderr)
        return 2
    rows = [solve(short, "fftcg", "operator", out / "hexapod-c1722-20s-fftcg.csv")]
    template = (ROOT / "scenarios" / "hexapod-c1722.toml").read_text()
    scenario = with_ride(template, ROOT / "rides" / "c1722.csv", out / "hexapod-c1722-sqp.toml")
    rows.append(solve(scenario, "fftcg", "operator", out / "hexapod-c1722-sqp-fftcg.csv"))
    legs_figure(out / "hexapod-c1722-sqp-fftcg.csv", "generic", out / "hexapod-c1722-legs.png")
    write_table(rows, out / "hexapod-fftcg-solves.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
