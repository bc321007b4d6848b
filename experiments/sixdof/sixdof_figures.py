"""Six-DOF solves of the JSBSim rides and a hexapod ride, with figures in the style of Figs. 3-5.

    python experiments/sixdof/sixdof_figures.py results/sixdof

For each JSBSim ride (``experiments/scenarios/jsbsim6-*.toml``) it runs
``qpwash solve SCENARIO --solver fftcg --form operator -o OUT/NAME-fftcg.csv`` (the
backends' comparison on the same rides is the grid ``experiments/sixdof/sixdof.toml``) and draws
``OUT/NAME.png``: per pair (pitch-surge, roll-sway, yaw-heave) the sensed rate and
specific force of the real motion and of the simulator, and the platform
displacement against its limit. For the hexapod scenario
(``experiments/scenarios/hexapod-c1722.toml`` cut to its first 20 s, written to
``OUT/hexapod-c1722-20s.toml``) it runs PIQP and Clarabel on the lifted form and
draws the exact leg lengths against the strokes (``OUT/hexapod-legs.png``).
``OUT/solves.csv`` collects every solve's status, cost, certificate and time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from qpwash.hexapod import hexapod_preset

ROOT = Path(__file__).resolve().parents[1]
RIDES = ("c1723", "b737-runway", "c1722", "rudder-kick")
PAIRS = (
    ("pitch-surge", "q_hat", "a_hat", "d_s", "x"),
    ("roll-sway", "p_hat", "f_y_hat", "y_s", "y"),
    ("yaw-heave", "r_hat", "f_z_hat", "z_s", "z"),
)


def run(args: list[str]) -> None:
    done = subprocess.run([sys.executable, "-m", "qpwash.cli", *args], capture_output=True, text=True)
    if done.returncode not in (0, 1):  # 1: not optimal, files written
        raise SystemExit(f"qpwash {' '.join(args)} failed: {done.stderr.strip()}")


def solve(scenario: Path, solver: str, form: str, out: Path) -> dict[str, object]:
    args = ["solve", str(scenario), "--solver", solver, "--form", form, "-o", str(out)]
    run(args)
    summary = json.loads(out.with_suffix(".json").read_text())
    cert = summary["certificate"] or {}
    legs = summary.get("legs") or {}
    return {
        "scenario": scenario.stem,
        "solver": solver,
        "form": form,
        "N": summary["N"],
        "status": summary["status"],
        "backend_status": summary["backend_status"],
        "cost": summary["cost"],
        "max_violation_rel": summary["max_violation_rel"],
        "stationarity_rel": cert.get("stationarity_rel"),
        "bound_gap_rel": cert.get("bound_gap_rel"),
        "lower_bound": cert.get("lower_bound"),
        "leg_excess_m": legs.get("worst"),
        "sqp_iterations": summary.get("sqp_iterations"),
        "sqp_rejected": summary.get("sqp_rejected"),
        "trust_active": summary.get("trust_active"),
        "solve_time_s": summary["solve_time_s"],
        "command": "qpwash " + " ".join(args),
    }


def write_table(rows: list[dict[str, object]], csv: Path) -> None:
    """The solves' table as CSV, and printed without the commands."""
    table = pd.DataFrame(rows)
    table.to_csv(csv, index=False)
    print(table.drop(columns=["command"]).to_string())


def with_ride(template: str, ride: Path, scenario: Path) -> Path:
    """Write ``template`` (an experiments/scenarios file reading ``../rides/c1722.csv``) to
    ``scenario`` with its ride ``ride``, as a path relative to the scenario file."""
    relative = os.path.relpath(ride.resolve(), scenario.parent.resolve())
    scenario.write_text(template.replace('csv = "../rides/c1722.csv"', f'csv = "{relative}"'))
    return scenario


def ride_figure(csv: Path, limits: dict[str, float], title: str, png: Path) -> None:
    frame = pd.read_csv(csv)
    fig, axes = plt.subplots(3, 3, figsize=(13, 8), sharex=True)
    t = frame["t"].to_numpy()
    for col, (pair, rate, force, disp, limit) in enumerate(PAIRS):
        if f"{rate}_s" not in frame:
            for ax in axes[:, col]:
                ax.set_visible(False)
            continue
        ax = axes[0, col]
        ax.plot(t, frame[f"{rate}_a"], label="real", color="0.4")
        ax.plot(t, frame[f"{rate}_s"], label="simulator (QP)", color="C0")
        ax.set_title(pair)
        ax.set_ylabel(f"sensed {rate} [rad/s]")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1, col]
        ax.plot(t, frame[f"{force}_a"], color="0.4")
        ax.plot(t, frame[f"{force}_s"], color="C0")
        ax.set_ylabel(f"sensed {force} [m/s^2]")
        ax = axes[2, col]
        ax.plot(t, frame[disp], color="C1")
        bound = limits[f"{limit}_max"]
        ax.axhline(bound, color="k", lw=0.8, ls="--")
        ax.axhline(-bound, color="k", lw=0.8, ls="--")
        ax.set_ylabel(f"{limit} [m] (limit dashed)")
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=80)
    plt.close(fig)


def legs_figure(csv: Path, preset: str, png: Path) -> None:
    frame = pd.read_csv(csv)
    pose = np.column_stack([frame[c] for c in ("d_s", "y_s", "z_s", "phi_s", "theta_s", "psi_s")])
    geometry = hexapod_preset(preset)
    lengths = geometry.leg_lengths(pose)
    fig, ax = plt.subplots(figsize=(10, 4))
    for i in range(6):
        ax.plot(frame["t"], lengths[:, i] * 1e3, lw=0.9, label=f"leg {i + 1}")
    for bound in (geometry.l_min, geometry.l_max):
        ax.axhline(bound * 1e3, color="k", ls="--", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("exact leg length [mm] (stroke dashed)")
    ax.set_title(f"hexapod '{preset}': exact leg lengths of the QP solution (sequential QP)")
    ax.legend(ncol=6, fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(png, dpi=80)
    plt.close(fig)


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    from qpwash.simulator6 import LIMITS6_PRESETS

    limits = LIMITS6_PRESETS["eclipse-ii"].as_dict()
    for ride in RIDES:
        scenario = ROOT / "scenarios" / f"jsbsim6-{ride}.toml"
        rows.append(solve(scenario, "fftcg", "operator", out / f"{ride}-fftcg.csv"))
        ride_figure(
            out / f"{ride}-fftcg.csv",
            limits,
            f"{ride}: six-DOF QP (fftcg), Eclipse-II limits",
            out / f"{ride}.png",
        )
    # The hexapod on the first 20 s of the c1722 ride (the roll): a scenario file written beside the output.
    ride = pd.read_csv(ROOT / "rides" / "c1722.csv")
    short = out / "hexapod-c1722-20s.csv"
    ride[ride["t"] <= 20.0 + 1e-9].to_csv(short, index=False, float_format="%.9g")
    scenario = out / "hexapod-c1722-20s.toml"
    lines = ["dof = 6", "dt = 0.01", "", "[trajectory]", f'csv = "{short.name}"', "", "[vestibular]"]
    lines += ['preset = "reid-nahon"', "", "[simulator]", 'preset = "eclipse-ii"', "", "[simulator.hexapod]"]
    lines += [
        'preset = "generic"',
        "relinearise = 6",
        "",
        "[simulator.cylinder]",
        "radius = 0.0372",
        "sides = 16",
    ]
    scenario.write_text("\n".join(lines) + "\n")
    for solver in ("piqp", "clarabel"):
        rows.append(solve(scenario, solver, "lifted", out / f"hexapod-c1722-20s-{solver}.csv"))
    legs_figure(out / "hexapod-c1722-20s-piqp.csv", "generic", out / "hexapod-legs.png")
    ride_figure(
        out / "hexapod-c1722-20s-piqp.csv",
        limits,
        "c1722 (20 s) with the hexapod and cylinder (PIQP)",
        out / "hexapod-c1722-20s.png",
    )
    write_table(rows, out / "solves.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
